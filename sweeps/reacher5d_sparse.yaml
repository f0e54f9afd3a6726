# Figure 3b: 5D reacher, sparse reward, all methods of table 1, 20 seeds
# Hyperparameters: the presets of appendix F (table 1) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 10,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 160 trials x 10,000,000 = 1,600,000,000 env steps.
# Cost (measured by `mp3rl estimate`; machine and date in docs/estimates.md): 19,886.0 CPU-hours at 5 CPUs per trial; 7d 09h wall on 640 CPUs (an upper bound: measured on a machine with fewer free CPUs than the trials reserve)
# Cost per trial (measured by `mp3rl estimate`): reacher5d ppo 4h 44m, reacher5d ndp 3h 16m, reacher5d trpl 6h 14m, reacher5d sac 7d 09h, reacher5d cmore 1h 01m, reacher5d es 45m 07s, reacher5d mp3-bb-ppo 1h 48m, reacher5d mp3-bb 3h 25m
# Run: mp3rl sweep sweeps/reacher5d_sparse.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/reacher5d_sparse.yaml)
name: reacher5d-sparse
description: 'Figure 3b: 5D reacher, sparse reward, all methods of table 1, 20 seeds'
tasks:
- mp3rl/Reacher5dSparse-v0
algorithms:
- algorithm: ppo
- algorithm: ndp
- algorithm: trpl
- algorithm: sac
- algorithm: cmore
- algorithm: es
- algorithm: mp3-bb-ppo
- algorithm: mp3-bb
seeds: 20
budget:
  env_steps: 10000000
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
  total_env_steps: 1600000000
  cpu_hours: 19886.0
