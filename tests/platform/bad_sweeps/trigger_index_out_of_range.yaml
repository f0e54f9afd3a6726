# expect-field: algorithms[0].overrides.replan_on_obs_change
name: bad
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, overrides: {replan_on_obs_change: [4, 6]}}
seeds: 2
budget: {env_steps: 400}
