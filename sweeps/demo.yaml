# The demo (`make demo` = `mp3rl demo`): MP3-BB against PPO on the sparse-reward 5D reacher (Figure 3b's task),
# 3 seeds, on a 2-core laptop in a few minutes; then `mp3rl report demo` writes reports/demo/.
# Hyperparameters: appendix F table 1 presets (mp3rl.algorithms.registry); the budget is small on purpose, so the
# curves show the start of learning, not the paper's final numbers (sweeps/reacher5d_sparse.yaml is the full run).
# Budget: 128,000 env steps per trial: MP3-BB = 10 iterations of 64 episodes x 200 steps, PPO = 8 iterations of
# 16,000 steps (a multiple of both iterations, so that both methods end at the same env steps).
# Total: 6 trials x 128,000 = 768,000 env steps.
# Cost: 0.0383 CPU-hours at 1 CPUs per trial; 1m 09s wall on 2 CPUs
# Cost per trial: reacher5d MP3-BB 21s, reacher5d PPO 20s
# Layout: per trial one rollout actor with 8 envs (0.5 CPU) and the learner (0.5 CPU): two trials at a time on 2 cores.
name: demo
description: MP3-BB vs PPO on sparse Reacher5d (Figure 3b), 3 seeds, small budget
tasks: [mp3rl/Reacher5dSparse-v0]
algorithms:
  - {algorithm: mp3-bb, label: MP3-BB}
  - {algorithm: ppo, label: PPO}
seeds: 3
budget: {env_steps: 128000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 2, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 768000, cpu_hours: 0.0383}
