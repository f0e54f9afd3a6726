# Figure 4a-b: hopper jump, non-Markovian reward, the methods of table 4, 20 seeds
# Hyperparameters: the presets of appendix F (table 4) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 10,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 140 trials x 10,000,000 = 1,400,000,000 env steps.
# Cost: 1,730.6 CPU-hours at 5 CPUs per trial; 15h 28m wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: hopper_jump ppo 22m 46s, hopper_jump trpl 46m 36s, hopper_jump sac 15h 28m, hopper_jump cmore 8m 47s, hopper_jump es 8m 04s, hopper_jump mp3-bb-ppo 10m 36s, hopper_jump mp3-bb 12m 42s
# Run: mp3rl sweep sweeps/hopper_jump.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/hopper_jump.yaml)
name: hopper-jump
description: 'Figure 4a-b: hopper jump, non-Markovian reward, the methods of table 4, 20 seeds'
tasks:
- mp3rl/HopperJump-v0
algorithms:
- algorithm: ppo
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
  total_env_steps: 1400000000
  cpu_hours: 1730.6
