# Figure 3b (sparse 5D reacher) at laptop scale: MP3-BB, PPO (table 1's and SB3's forms), TRPL; SAC in reacher5d_sparse_sac.yaml (own budget).
# Budget: 1,000,000 env steps per trial (MP3-BB 79 iterations of 64 episodes x 200 steps; PPO/TRPL 63 of 16,000).
# Total: 12 trials x 1,000,000 = 12,000,000 env steps.
# Cost: 0.645 CPU-hours at 1 CPUs per trial; 19m 38s wall on 2 CPUs
# Cost per trial: reacher5d MP3-BB 1m 52s, reacher5d PPO 2m 49s, reacher5d TRPL 6m 23s, reacher5d PPO (SB3 forms) 1m 40s
# Laptop scale: appendix F presets as in the full file; only the budget and seeds are smaller.
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only reacher5d-sparse-small   (or mp3rl sweep sweeps/small/FILE; rerunning continues it)
name: reacher5d-sparse-small
description: 'Figure 3b at laptop scale: MP3-BB, PPO, TRPL on sparse Reacher5d, 3 seeds'
tasks: [mp3rl/Reacher5dSparse-v0]
algorithms:
  - {algorithm: mp3-bb, label: MP3-BB}
  - {algorithm: ppo, label: PPO}
  - {algorithm: trpl, label: TRPL}
  # the baseline at its strongest: PPO with Stable-Baselines3's forms (value clipping, advantage scope, Adam eps,
  # joint update) beside table 1's, which are the authors' (docs/peers.md)
  - algorithm: ppo
    label: PPO (SB3 forms)
    overrides: {critic_clip_form: clipped, advantage_scope: minibatch, adam_eps: 1.0e-5, update_form: joint}
seeds: 3
budget: {env_steps: 1000000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 12000000, cpu_hours: 0.645}
