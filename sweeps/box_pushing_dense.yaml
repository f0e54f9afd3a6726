# Figure 3c: box pushing, dense reward, all methods of table 2, 20 seeds
# Hyperparameters: the presets of appendix F (table 2) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 50,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 160 trials x 50,000,000 = 8,000,000,000 env steps.
# Cost: 27,921.7 CPU-hours at 5 CPUs per trial; 10d 08h wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: box_pushing ppo 5h 52m, box_pushing ndp 6h 33m, box_pushing trpl 8h 34m, box_pushing sac 10d 08h, box_pushing es 1h 50m, box_pushing mp3 2h 28m, box_pushing mp3-bb-ppo 2h 42m, box_pushing mp3-bb 2h 36m
# Run: mp3rl sweep sweeps/box_pushing_dense.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/box_pushing_dense.yaml)
name: box-pushing-dense
description: 'Figure 3c: box pushing, dense reward, all methods of table 2, 20 seeds'
tasks:
- mp3rl/BoxPushingDense-v0
algorithms:
- algorithm: ppo
- algorithm: ndp
- algorithm: trpl
- algorithm: sac
- algorithm: es
- algorithm: mp3
- algorithm: mp3-bb-ppo
- algorithm: mp3-bb
seeds: 20
budget:
  env_steps: 50000000
evaluation:
  every: 1
  episodes: 10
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
  total_env_steps: 8000000000
  cpu_hours: 27921.7
