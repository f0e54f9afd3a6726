# expect-field: algorithms[0].overrides.hidden_layers[1]
name: bad
tasks: [mp3rl/PointReach-v0]
algorithms:
  - algorithm: ppo
    overrides: {hidden_layers: [64, "64"]}
seeds: 1
budget: {env_steps: 4096}
