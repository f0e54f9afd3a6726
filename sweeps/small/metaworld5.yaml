# Figure 5's direction (MP3-BB vs PPO, table 3 presets) on 5 of the 50 Meta-World tasks.
# Why these 5: reach, button-press, drawer-close, door-open and window-open are single-object tasks whose success
# needs one smooth reaching/pushing motion, so a small budget can show success at all; they span
# free-space reaching, pressing, closing and pulling/opening against a joint. The hard, multi-stage tasks
# (assembly, pick-place, disassemble, ...) would show 0 for both methods at this budget and tell nothing apart.
# Budget: 64,000 env steps per trial (MP3-BB 8 iterations of 16 episodes x 500 steps; PPO 4 of 16,000), about an hour
# on 2 cores: PPO's trials advance ~2.9x slower per env step than the MP methods', and a Meta-World step costs ~2.9x
# a box-pushing step, so 300,000 per trial would take ~6 h. Expect the first iterations only.
# Total: 30 trials x 64,000 = 1,920,000 env steps.
# Cost: 0.471 CPU-hours at 1 CPUs per trial; 14m 09s wall on 2 CPUs
# Cost per trial: metaworld MP3-BB 58s, metaworld PPO 53s
# Laptop scale: appendix F presets as in the full file; only the budget and seeds are smaller.
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only metaworld5-small   (or mp3rl sweep sweeps/small/FILE; rerunning continues it)
name: metaworld5-small
description: 'Figure 5 direction on 5 Meta-World tasks: MP3-BB vs PPO, 3 seeds'
tasks: [mp3rl/MetaWorld-reach-v3, mp3rl/MetaWorld-button-press-v3, mp3rl/MetaWorld-drawer-close-v3, mp3rl/MetaWorld-door-open-v3, mp3rl/MetaWorld-window-open-v3]
algorithms:
  - {algorithm: mp3-bb, label: MP3-BB}
  - {algorithm: ppo, label: PPO}
seeds: 3
budget: {env_steps: 64000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 1920000, cpu_hours: 0.471}
