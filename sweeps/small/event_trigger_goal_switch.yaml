# Beyond the paper: event-triggered replanning. The paper replans on a fixed clock (every k
# env steps) and names that as a limitation; here MP3 replans when the observed goal changes instead.
# Task: PointReach goal switch (mp3rl/PointReachGoalSwitch-v0, group "test": 2-DoF point mass, T = 50 steps, the
# goal jumps to a new random goal after step 20; dense reward -||p - g||; success: within 0.05 m at the end).
# Variants, all MP3 with the "test" presets (mp3rl.algorithms.registry), only the replanning rule differs:
#   MP3 k=10       fixed clock, the task's k: 5 plans per episode (one plan starts exactly at the switch, t = 20)
#   MP3 k=25       fixed clock, 2 plans per episode like the trigger, but the second one 5 steps after the switch
#   MP3 goal event k = T (one plan) plus replan_on_obs_change: goal: 2 plans, the second at the switch
# Equal budget: every trial trains on the same number of env steps (a decision of a longer segment costs more
# steps, so the event variant makes fewer updates: 160 segments of ~25 steps per iteration vs 160 of 10 steps).
# Report: success rate, return, and eval/plans_per_episode (the segment wrapper's episode metric).
# Budget: 300,000 env steps per trial (tests/algorithms/test_learning.py: MP3 k=10 ends ~0.3 m from the switched goal
# after 160,000): k=10 = 188 iterations of 160 segments x 10 steps, k=25 and the event = 75 iterations of 160 x ~25.
# Total: 9 trials x 300,000 = 2,700,000 env steps; results in docs/results.md.
# Cost: 0.0458 CPU-hours at 1 CPUs per trial; 1m 24s wall on 2 CPUs
# Cost per trial: test MP3 k=10 24s, test MP3 k=25 13s, test MP3 goal event 14s
# Run: mp3rl sweep sweeps/small/event_trigger_goal_switch.yaml && mp3rl report event-trigger-goal-switch --metric eval/return
name: event-trigger-goal-switch
description: 'MP3 with a fixed replanning clock (k=10, k=25) vs MP3 replanning when the observed goal changes,
  PointReach goal switch, equal env-step budget'
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, label: MP3 k=10, overrides: {replan_every: 10}}
  - {algorithm: mp3, label: MP3 k=25, overrides: {replan_every: 25}}
  - {algorithm: mp3, label: MP3 goal event, overrides: {replan_every: 50, replan_on_obs_change: goal}}
seeds: 3
budget: {env_steps: 300000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 2700000, cpu_hours: 0.0458}
