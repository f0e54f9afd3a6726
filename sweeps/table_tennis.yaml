# Figure 4d: table tennis (static), the methods of table 6, 20 seeds
# Hyperparameters: the presets of appendix F (table 6) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 20,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 100 trials x 20,000,000 = 2,000,000,000 env steps.
# Cost: 414.6 CPU-hours at 5 CPUs per trial; 2h 01m wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: table_tennis ppo 1h 23m, table_tennis trpl 2h 01m, table_tennis mp3 22m 37s, table_tennis BBRL-PPO 9m 13s, table_tennis BBRL-TRPL 11m 56s
# Run: mp3rl sweep sweeps/table_tennis.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/table_tennis.yaml)
name: table-tennis
description: 'Figure 4d: table tennis (static), the methods of table 6, 20 seeds'
tasks:
- mp3rl/TableTennis-v0
algorithms:
- algorithm: ppo
- algorithm: trpl
- algorithm: mp3
- algorithm: mp3-bb-ppo
  label: BBRL-PPO
- algorithm: mp3-bb
  label: BBRL-TRPL
seeds: 20
budget:
  env_steps: 20000000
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
  total_env_steps: 2000000000
  cpu_hours: 414.6
