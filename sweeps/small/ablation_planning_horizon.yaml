# Figure 7 (Q1), a slice at laptop scale: MP3 on dense box pushing, planning horizon k in {5, 25, 100} x number of
# basis functions N in {2, 4}, 3 seeds (the paper: k in {1, ..., 100} x N in {0, ..., 6}, 10 seeds). Table 2's
# MP3 preset; only k, N, the budget and the evaluation's spacing are ours.
# Budget: 400,000 env steps per trial (an iteration samples 160 segments of k steps: 500 iterations of 800 env
# steps at k = 5, 100 of 4,000 at k = 25, 25 of 16,000 at k = 100). Evaluated every 5th iteration and at the end.
# Total: 18 trials x 400,000 = 7,200,000 env steps.
# Cost: 1.23 CPU-hours at 1 CPUs per trial; 37m 46s wall on 2 CPUs
# Cost per trial: box_pushing MP3 replan_every=5,num_basis=2 7m 20s, box_pushing MP3 replan_every=5,num_basis=4 8m 24s, box_pushing MP3 replan_every=25,num_basis=2 2m 39s, box_pushing MP3 replan_every=25,num_basis=4 3m 09s, box_pushing MP3 replan_every=100,num_basis=2 1m 27s, box_pushing MP3 replan_every=100,num_basis=4 1m 29s
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only ablation-planning-horizon-small   (or mp3rl sweep sweeps/small/FILE)
name: ablation-planning-horizon-small
description: 'Figure 7, a slice at laptop scale: MP3 on dense box pushing, k in {5, 25, 100} x N in {2, 4}, 3 seeds'
tasks: [mp3rl/BoxPushingDense-v0]
algorithms:
  - algorithm: mp3
    label: MP3
    grid: {replan_every: [5, 25, 100], num_basis: [2, 4]}
seeds: 3
budget: {env_steps: 400000}
evaluation: {every: 5, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 10, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 7200000, cpu_hours: 1.23}
