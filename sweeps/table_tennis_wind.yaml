# Figure 6c: table tennis with a random constant wind on the ball, MP3 vs MP3-BB, 20 seeds
# Hyperparameters: the presets of appendix F (table 6) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 20,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 40 trials x 20,000,000 = 800,000,000 env steps.
# Cost: 67.0 CPU-hours at 5 CPUs per trial; 24m 53s wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: table_tennis mp3 24m 47s, table_tennis mp3-bb 15m 12s
# Run: mp3rl sweep sweeps/table_tennis_wind.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/table_tennis_wind.yaml)
name: table-tennis-wind
description: 'Figure 6c: table tennis with a random constant wind on the ball, MP3 vs MP3-BB, 20 seeds'
tasks:
- mp3rl/TableTennisWind-v0
algorithms:
- algorithm: mp3
- algorithm: mp3-bb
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
  total_env_steps: 800000000
  cpu_hours: 67.0
