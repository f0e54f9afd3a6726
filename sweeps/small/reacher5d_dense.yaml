# Figure 3a (dense 5D reacher) at laptop scale: MP3-BB, PPO, TRPL; SAC in reacher5d_dense_sac.yaml (own budget).
# Budget: 1,000,000 env steps per trial (MP3-BB 79 iterations of 64 episodes x 200 steps; PPO/TRPL 63 of 16,000).
# Total: 9 trials x 1,000,000 = 9,000,000 env steps; estimated ~50 min wall on 2 cores. Measured (2026-12-17/18,
# across two sessions, beside the test suite, benchmarks and peer runs): ~4,600 s (77 min) timed; two trials' earlier
# progress was not timed. Re-timed 2026-12-21 on a quiet machine with that day's code (process reuse on), one
# uninterrupted run: 966 s (16 min) wall; final eval/return means MP3-BB -26.5, PPO -24.4, TRPL -47.0 (the results
# page's run: -29.0, -28.0, -48.2; two of its trials were resumed from checkpoints, which restart the envs with new
# seeds, and it ran on older code; same ordering).
# Laptop scale (issue 13): appendix F presets as in the full file; only the budget and seeds are smaller.
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only reacher5d-dense-small   (or mp3rl sweep sweeps/small/FILE; rerunning continues it)
name: reacher5d-dense-small
description: 'Figure 3a at laptop scale: MP3-BB, PPO, TRPL on dense Reacher5d, 3 seeds'
tasks: [mp3rl/Reacher5d-v0]
algorithms:
  - {algorithm: mp3-bb, label: MP3-BB}
  - {algorithm: ppo, label: PPO}
  - {algorithm: trpl, label: TRPL}
seeds: 3
budget: {env_steps: 1000000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 9000000, cpu_hours: 1.7}
