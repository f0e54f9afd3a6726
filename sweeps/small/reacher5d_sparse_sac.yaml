# SAC on the sparse 5D reacher at laptop scale, reported beside reacher5d_sparse.yaml. SAC updates once per env step
# (table 1: 1000 updates per 1000 samples), so its wall time per env step is ~20x the on-policy methods': it gets
# its own, smaller budget, which the report shows as a shorter curve.
# Budget: 100,000 env steps per trial (100 iterations of 1000 steps + 1000 updates); evaluation every 5 iterations.
# Total: 3 trials x 100,000 = 300,000 env steps.
# Cost: 0.895 CPU-hours at 1 CPUs per trial; 35m 54s wall on 2 CPUs (an upper bound, see docs/estimates.md)
# Cost per trial: reacher5d SAC 17m 53s
# Laptop scale: appendix F presets as in the full file; only the budget and seeds are smaller.
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only reacher5d-sparse-small   (or mp3rl sweep sweeps/small/FILE; rerunning continues it)
name: reacher5d-sparse-sac-small
description: 'SAC on sparse Reacher5d at laptop scale (its own budget: one update per env step), 3 seeds'
tasks: [mp3rl/Reacher5dSparse-v0]
algorithms:
  - {algorithm: sac, label: SAC}
seeds: 3
budget: {env_steps: 100000}
evaluation: {every: 5, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 300000, cpu_hours: 0.895}
