# expect-field: algorithms[0].grid.tracking_error_threshold
name: bad
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3-bb-ppo, grid: {tracking_error_threshold: [null, 0.05]}}
seeds: 2
budget: {env_steps: 400}
