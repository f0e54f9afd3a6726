# The replanning claim (section 5, Figure 4) on the 2-DoF point mass whose goal jumps after 40% of the episode:
# MP3 (replans every k steps and sees the new goal) vs MP3-BB (one plan per episode from the first goal).
# Presets: the 'test' table of algorithms/presets.py (PointReach is not a paper task).
# Budget: 400,000 env steps per trial (MP3 50 iterations of 160 segments; MP3-BB 125 of 64 episodes x 50 steps).
# Total: 6 trials x 400,000 = 2,400,000 env steps.
# Cost: 0.0667 CPU-hours at 1 CPUs per trial; 2m 01s wall on 2 CPUs
# Cost per trial: test MP3 40s, test MP3-BB 36s
# Laptop scale: appendix F presets as in the full file; only the budget and seeds are smaller.
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only point-reach-goal-switch-small   (or mp3rl sweep sweeps/small/FILE; rerunning continues it)
name: point-reach-goal-switch-small
description: 'The replanning claim on the point-mass goal switch: MP3 vs MP3-BB, 3 seeds'
tasks: [mp3rl/PointReachGoalSwitch-v0]
algorithms:
  - {algorithm: mp3, label: MP3}
  - {algorithm: mp3-bb, label: MP3-BB}
seeds: 3
budget: {env_steps: 400000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 2400000, cpu_hours: 0.0667}
