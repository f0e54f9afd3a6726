# expect-field: algorithms[0].grid.tracking_error_threshold
name: bad
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, grid: {tracking_error_threshold: [0.1, -0.1]}}
seeds: 2
budget: {env_steps: 400}
