# Figure 8a/b (Q2) at laptop scale: MP3 replanning with ProDMPs against MP3 replanning with ProMPs, dense box
# pushing (table 2 presets; ProMP by the tables' "MP type" row, mp_type: promp). Judged on the episode's control
# cost (eval/episode_energy: the sum of the squared torques), which the plan boundaries drive whatever the budget;
# success and return are reported beside it.
# Budget: 400,000 env steps per trial (100 iterations of 160 segments x 25 steps).
# Total: 6 trials x 400,000 = 2,400,000 env steps.
# Cost: 0.165 CPU-hours at 1 CPUs per trial; 5m 01s wall on 2 CPUs
# Cost per trial: box_pushing MP3 ProDMP 1m 41s, box_pushing MP3 ProMP 1m 33s
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only box-pushing-promp-replanning-small   (or mp3rl sweep sweeps/small/FILE)
name: box-pushing-promp-replanning-small
description: 'Figure 8a/b at laptop scale: MP3 with ProDMPs against MP3 with ProMPs on dense box pushing, 3 seeds'
tasks: [mp3rl/BoxPushingDense-v0]
algorithms:
  - {algorithm: mp3, label: MP3 ProDMP}
  - {algorithm: mp3, label: MP3 ProMP, overrides: {mp_type: promp}}
seeds: 3
budget: {env_steps: 400000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 2400000, cpu_hours: 0.165}
