# Figure 6a: box pushing with the goal switched after 20% of the episode, dense and temporally sparse; MP3 vs MP3-BB, PPO, TRPL
# Hyperparameters: the presets of appendix F (table 2) as resolved by mp3rl.algorithms.registry; only the budget is ours.
# Budget: 50,000,000 env steps per trial (the paper's text states no budget; chosen to cover its learning curves).
# Total: 160 trials x 50,000,000 = 8,000,000,000 env steps.
# Cost: 3,781.7 CPU-hours at 5 CPUs per trial; 10h 43m wall on 640 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: box_pushing mp3 3h 20m, box_pushing mp3-bb 1h 46m, box_pushing ppo 4h 50m, box_pushing trpl 8h 56m
# Run: mp3rl sweep sweeps/box_pushing_goal_switching.yaml   (on a cluster: RAY_ADDRESS=... mp3rl sweep sweeps/box_pushing_goal_switching.yaml)
name: box-pushing-goal-switching
description: 'Figure 6a: box pushing with the goal switched after 20% of the episode, dense and temporally sparse;
  MP3 vs MP3-BB, PPO, TRPL'
tasks:
- mp3rl/BoxPushingGoalSwitch-v0
- mp3rl/BoxPushingGoalSwitchSparse-v0
algorithms:
- algorithm: mp3
- algorithm: mp3-bb
- algorithm: ppo
- algorithm: trpl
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
  cpu_hours: 3781.7
