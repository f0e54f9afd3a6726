# Figure 3c (dense box pushing) at laptop scale: MP3, MP3-BB, PPO (table 2 presets).
# Budget: 800,000 env steps per trial (MP3 50 iterations of 160 segments x 100 steps; MP3-BB 200 of 40 episodes;
# PPO 50 of 16,000). The paper's curves run to ~5e7 steps: expect the start of learning only.
# Total: 9 trials x 800,000 = 7,200,000 env steps. Measured 2026-12-18: 109 min wall on 2 cores, beside other work
# the whole time (load 4.5-6): MP3 / MP3-BB trials ~68k env steps/min each, PPO's ~23k (its 3 trials took 61 of
# the 109 min). Re-timed 2026-12-21 on a quiet machine with that day's code (process reuse on), one uninterrupted
# run: 1,565 s (26 min) wall; trials 242-256 s (MP3), 312-324 s (MP3-BB), 364-388 s (PPO). Final eval/return means:
# MP3-BB -210.49106906664716, identical to the results page's run, MP3 -189.150167834804 (page -189.150167834735,
# equal to 4e-13 relative); PPO -592.7 (page: -572.7).
# Laptop scale (issue 13): appendix F presets as in the full file; only the budget and seeds are smaller.
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only box-pushing-dense-small   (or mp3rl sweep sweeps/small/FILE; rerunning continues it)
name: box-pushing-dense-small
description: 'Figure 3c at laptop scale: MP3, MP3-BB, PPO on dense box pushing, 3 seeds'
tasks: [mp3rl/BoxPushingDense-v0]
algorithms:
  - {algorithm: mp3, label: MP3}
  - {algorithm: mp3-bb, label: MP3-BB}
  - {algorithm: ppo, label: PPO}
seeds: 3
budget: {env_steps: 800000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 7200000, cpu_hours: 1.8}
