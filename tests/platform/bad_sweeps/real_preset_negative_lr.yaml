# expect-field: algorithms[0].grid.lr
name: bad
tasks: [mp3rl/PointReach-v0]
algorithms:
  - algorithm: mp3-bb
    grid: {lr: [0.001, -0.001]}
seeds: 1
budget: {env_steps: 4096}
