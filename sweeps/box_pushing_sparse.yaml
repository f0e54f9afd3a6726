# Figure 3d: box pushing, temporally sparse reward, all methods of table 2, 20 seeds
# Hyperparameters: the presets of appendix F (table 2) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 50,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 160 trials x 50,000,000 = 8,000,000,000 env steps.
# Cost: 24,330.0 CPU-hours at 5 CPUs per trial; 8d 20h wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: box_pushing ppo 4h 56m, box_pushing ndp 6h 18m, box_pushing trpl 9h 39m, box_pushing sac 8d 20h, box_pushing es 1h 40m, box_pushing mp3 3h 31m, box_pushing mp3-bb-ppo 2h 23m, box_pushing mp3-bb 2h 47m
# Run: mp3rl sweep sweeps/box_pushing_sparse.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/box_pushing_sparse.yaml)
name: box-pushing-sparse
description: 'Figure 3d: box pushing, temporally sparse reward, all methods of table 2, 20 seeds'
tasks:
- mp3rl/BoxPushingTemporalSparse-v0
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
  cpu_hours: 24330.0
