# expect-field: algorithms[0].overrides.max_plans
name: bad
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, overrides: {replan_on_obs_change: goal, max_plans: 0}}
seeds: 2
budget: {env_steps: 400}
