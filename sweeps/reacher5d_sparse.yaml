# Figure 3b: 5D reacher, sparse reward, all methods of table 1, 20 seeds
# Hyperparameters: the presets of appendix F (table 1) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 10,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 160 trials x 10,000,000 = 1,600,000,000 env steps.
# Cost: 2,420.3 CPU-hours at 5 CPUs per trial; 21h 41m wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: reacher5d ppo 16m 45s, reacher5d ndp 42m 17s, reacher5d trpl 1h 06m, reacher5d sac 21h 41m, reacher5d cmore 3m 50s, reacher5d es 3m 28s, reacher5d mp3-bb-ppo 6m 26s, reacher5d mp3-bb 9m 56s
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
  cpu_hours: 2420.3
