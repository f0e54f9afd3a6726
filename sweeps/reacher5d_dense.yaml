# Figure 3a: 5D reacher, dense reward, all methods of table 1, 20 seeds
# Hyperparameters: the presets of appendix F (table 1) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 10,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 160 trials x 10,000,000 = 1,600,000,000 env steps.
# Cost: 1,581.8 CPU-hours at 5 CPUs per trial; 14h 44m wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: reacher5d ppo 8m 56s, reacher5d ndp 16m 40s, reacher5d trpl 24m 03s, reacher5d sac 14h 43m, reacher5d cmore 2m 19s, reacher5d es 2m 09s, reacher5d mp3-bb-ppo 4m 30s, reacher5d mp3-bb 5m 52s
# Run: mp3rl sweep sweeps/reacher5d_dense.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/reacher5d_dense.yaml)
name: reacher5d-dense
description: 'Figure 3a: 5D reacher, dense reward, all methods of table 1, 20 seeds'
tasks:
- mp3rl/Reacher5d-v0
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
  cpu_hours: 1581.8
