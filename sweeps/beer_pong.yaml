# Figure 4c: beer pong, the methods of table 5 (BBRL-PPO = mp3-bb-ppo, BBRL-TRPL = mp3-bb), 20 seeds
# Hyperparameters: the presets of appendix F (table 5) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 20,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 80 trials x 20,000,000 = 1,600,000,000 env steps.
# Cost: 164.7 CPU-hours at 5 CPUs per trial; 54m 31s wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: beer_pong ppo 54m 24s, beer_pong cmore 17m 05s, beer_pong BBRL-PPO 14m 15s, beer_pong BBRL-TRPL 12m 34s
# Run: mp3rl sweep sweeps/beer_pong.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/beer_pong.yaml)
name: beer-pong
description: 'Figure 4c: beer pong, the methods of table 5 (BBRL-PPO = mp3-bb-ppo, BBRL-TRPL = mp3-bb), 20 seeds'
tasks:
- mp3rl/BeerPong-v0
algorithms:
- algorithm: ppo
- algorithm: cmore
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
  total_env_steps: 1600000000
  cpu_hours: 164.7
