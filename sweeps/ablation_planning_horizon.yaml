# Figure 7: MP3 on box pushing dense and temporally sparse, planning horizon k x number of basis N, 10 seeds
# Evaluation: 20 contexts per seed (Figure 7 caption: "ten random seeds and 20 contexts per seed"), every iteration.
# Hyperparameters: the presets of appendix F (table 2, MP3 column) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 20,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 980 trials x 20,000,000 = 19,600,000,000 env steps,
#   counting the evaluation too: 20 x 100 = 2,000 env steps per 16,000-step MP3 iteration (+12.5%, outside the budget).
# Cost: 25,651.9 CPU-hours at 5 CPUs per trial; 2d 01h wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: box_pushing MP3 replan_every=1,num_basis=0 14h 03m, box_pushing MP3 replan_every=1,num_basis=1 17h 57m, box_pushing MP3 replan_every=1,num_basis=2 22h 44m, box_pushing MP3 replan_every=1,num_basis=3 21h 04m, box_pushing MP3 replan_every=1,num_basis=4 1d 07h, box_pushing MP3 replan_every=1,num_basis=5 14h 09m, box_pushing MP3 replan_every=1,num_basis=6 17h 11m, box_pushing MP3 replan_every=2,num_basis=0 6h 55m, box_pushing MP3 replan_every=2,num_basis=1 6h 43m, box_pushing MP3 replan_every=2,num_basis=2 7h 18m, box_pushing MP3 replan_every=2,num_basis=3 7h 21m, box_pushing MP3 replan_every=2,num_basis=4 7h 53m, box_pushing MP3 replan_every=2,num_basis=5 11h 02m, box_pushing MP3 replan_every=2,num_basis=6 9h 24m, box_pushing MP3 replan_every=5,num_basis=0 2h 48m, box_pushing MP3 replan_every=5,num_basis=1 3h 50m, box_pushing MP3 replan_every=5,num_basis=2 3h 16m, box_pushing MP3 replan_every=5,num_basis=3 4h 15m, box_pushing MP3 replan_every=5,num_basis=4 3h 36m, box_pushing MP3 replan_every=5,num_basis=5 3h 35m, box_pushing MP3 replan_every=5,num_basis=6 4h 51m, box_pushing MP3 replan_every=10,num_basis=0 1h 38m, box_pushing MP3 replan_every=10,num_basis=1 2h 11m, box_pushing MP3 replan_every=10,num_basis=2 2h 17m, box_pushing MP3 replan_every=10,num_basis=3 1h 51m, box_pushing MP3 replan_every=10,num_basis=4 3h 02m, box_pushing MP3 replan_every=10,num_basis=5 3h 24m, box_pushing MP3 replan_every=10,num_basis=6 3h 07m, box_pushing MP3 replan_every=25,num_basis=0 1h 09m, box_pushing MP3 replan_every=25,num_basis=1 1h 12m, box_pushing MP3 replan_every=25,num_basis=2 56m 36s, box_pushing MP3 replan_every=25,num_basis=3 1h 04m, box_pushing MP3 replan_every=25,num_basis=4 1h 03m, box_pushing MP3 replan_every=25,num_basis=5 1h 05m, box_pushing MP3 replan_every=25,num_basis=6 1h 20m, box_pushing MP3 replan_every=50,num_basis=0 41m 07s, box_pushing MP3 replan_every=50,num_basis=1 37m 53s, box_pushing MP3 replan_every=50,num_basis=2 35m 29s, box_pushing MP3 replan_every=50,num_basis=3 56m 58s, box_pushing MP3 replan_every=50,num_basis=4 50m 53s, box_pushing MP3 replan_every=50,num_basis=5 43m 59s, box_pushing MP3 replan_every=50,num_basis=6 53m 21s, box_pushing MP3 replan_every=100,num_basis=0 43m 01s, box_pushing MP3 replan_every=100,num_basis=1 41m 03s, box_pushing MP3 replan_every=100,num_basis=2 45m 51s, box_pushing MP3 replan_every=100,num_basis=3 28m 40s, box_pushing MP3 replan_every=100,num_basis=4 31m 46s, box_pushing MP3 replan_every=100,num_basis=5 38m 09s, box_pushing MP3 replan_every=100,num_basis=6 44m 42s
# Run: mp3rl sweep sweeps/ablation_planning_horizon.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/ablation_planning_horizon.yaml)
name: ablation-planning-horizon
description: 'Figure 7: MP3 on box pushing dense and temporally sparse, planning horizon k x number of basis N,
  10 seeds, 20 evaluation contexts per seed'
tasks:
- mp3rl/BoxPushingDense-v0
- mp3rl/BoxPushingTemporalSparse-v0
algorithms:
- algorithm: mp3
  label: MP3
  grid:
    replan_every:
    - 1
    - 2
    - 5
    - 10
    - 25
    - 50
    - 100
    num_basis:
    - 0
    - 1
    - 2
    - 3
    - 4
    - 5
    - 6
seeds: 10
budget:
  env_steps: 20000000
evaluation:
  every: 1
  episodes: 20
  deterministic: true
resources:
  rollout_actors: 4
  envs_per_actor: 8
  cpus_per_actor: 1.0
  learner_cpus: 1.0
checkpoint:
  every: 10
  keep: 2
failure:
  max_failures: 3
estimate:
  total_env_steps: 19600000000
  cpu_hours: 25651.9
