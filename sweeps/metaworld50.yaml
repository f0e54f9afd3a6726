# Figure 5: all 50 Meta-World tasks, every method of table 3, 20 seeds
# Hyperparameters: the presets of appendix F (table 3) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 10,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 8000 trials x 10,000,000 = 80,000,000,000 env steps.
# Cost: 215,562.6 CPU-hours at 5 CPUs per trial; 14d 18h wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: metaworld ppo 50m 54s, metaworld ndp 55m 55s, metaworld trpl 1h 11m, metaworld sac 1d 12h, metaworld es 34m 51s, metaworld mp3 1h 25m, metaworld mp3-bb-ppo 43m 55s, metaworld mp3-bb 48m 29s
# Run: mp3rl sweep sweeps/metaworld50.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/metaworld50.yaml)
name: metaworld50
description: 'Figure 5: all 50 Meta-World tasks, every method of table 3, 20 seeds'
tasks:
- metaworld50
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
  every: 20
  keep: 2
failure:
  max_failures: 3
estimate:
  total_env_steps: 80000000000
  cpu_hours: 215562.6
