# Figure 4a-b (step-based baselines): hopper jump with the step-based reward of appendix D.3, PPO / TRPL / SAC
# Hyperparameters: the presets of appendix F (table 4) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 10,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 60 trials x 10,000,000 = 600,000,000 env steps.
# Cost: 1,607.9 CPU-hours at 5 CPUs per trial; 14h 24m wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: hopper_jump ppo 33m 35s, hopper_jump trpl 1h 06m, hopper_jump sac 14h 24m
# Run: mp3rl sweep sweeps/hopper_jump_step_reward.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/hopper_jump_step_reward.yaml)
name: hopper-jump-step-reward
description: 'Figure 4a-b (step-based baselines): hopper jump with the step-based reward of appendix D.3, PPO /
  TRPL / SAC'
tasks:
- mp3rl/HopperJumpStepReward-v0
algorithms:
- algorithm: ppo
- algorithm: trpl
- algorithm: sac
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
  total_env_steps: 600000000
  cpu_hours: 1607.9
