# Figure 8c (Q3) at laptop scale: MP3 (trust-region projection layers) against MP3-PPO (the same replanning policy
# updated with PPO's ratio clip instead), dense box pushing, 3 seeds. Appendix F gives MP3-PPO no column: it takes
# MP3's table-2 settings wherever the two methods share a field (network, activation, epochs, samples, GAE lambda,
# MP basis, k = 25), and PPO's ratio clip of 0.2 in place of the trust regions.
# Budget: 400,000 env steps per trial (100 iterations of 160 segments x 25 steps).
# Total: 6 trials x 400,000 = 2,400,000 env steps.
# Cost: 0.175 CPU-hours at 1 CPUs per trial; 5m 15s wall on 2 CPUs
# Cost per trial: box_pushing MP3 1m 44s, box_pushing MP3-PPO 1m 42s
# Layout: as the demo, one rollout actor with 8 envs (0.5 CPU) + learner (0.5 CPU): two trials at a time on 2 cores.
# Run: mp3rl results --only box-pushing-mp3-ppo-small   (or mp3rl sweep sweeps/small/FILE)
name: box-pushing-mp3-ppo-small
description: 'Figure 8c at laptop scale: MP3 against MP3-PPO on dense box pushing, 3 seeds'
tasks: [mp3rl/BoxPushingDense-v0]
algorithms:
  - {algorithm: mp3, label: MP3}
  - algorithm: mp3-ppo
    label: MP3-PPO
    overrides: {num_samples: 160, hidden_layers: [128, 128], activation: relu, epochs: 20, gae_lambda: 1.0,
                num_basis: 4, num_basis_zero_start: 0, use_critic: true, max_grad_norm: null, critic_clip: null}
seeds: 3
budget: {env_steps: 400000}
evaluation: {every: 1, episodes: 10, deterministic: true}
resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 0.5, learner_cpus: 0.5}
checkpoint: {every: 5, keep: 2}
failure: {max_failures: 2}
estimate: {total_env_steps: 2400000, cpu_hours: 0.175}
