# Figure 3d at laptop scale: MP3, MP3-BB and PPO on temporal-sparse box pushing (the reward only at the episode's
# end; table 2 presets), 3 seeds.
# Budget: 800,000 env steps per trial (MP3 200 iterations of 160 segments x 25 steps; MP3-BB 200 of 40 episodes;
# PPO 50 of 16,000). The paper's curves run to ~5e7 steps: expect the start of learning only.
# Total: 9 trials x 800,000 = 7,200,000 env steps.
# Cost: 0.678 CPU-hours at 1 CPUs per trial; 23m 18s wall on 2 CPUs
# Cost per trial: box_pushing MP3 3m 48s, box_pushing MP3-BB 3m 13s, box_pushing PPO 6m 29s
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only box-pushing-temporal-sparse-small   (or mp3rl sweep sweeps/small/FILE)
name: box-pushing-temporal-sparse-small
description: 'Figure 3d at laptop scale: MP3, MP3-BB, PPO on temporal-sparse box pushing, 3 seeds'
tasks: [mp3rl/BoxPushingTemporalSparse-v0]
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
estimate: {total_env_steps: 7200000, cpu_hours: 0.678}
