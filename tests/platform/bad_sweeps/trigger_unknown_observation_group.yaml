# expect-field: algorithms[0].grid.replan_on_obs_change
name: bad
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, grid: {replan_on_obs_change: [goal, target]}}
seeds: 2
budget: {env_steps: 400}
