# expect-field: algorithms[1].overrides.replan_on_obs_change
name: bad
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, overrides: {replan_every: 50, replan_on_obs_change: goal}}
  - {algorithm: mp3-bb, overrides: {replan_on_obs_change: goal}}
seeds: 2
budget: {env_steps: 400}
