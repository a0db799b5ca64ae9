# rl-zoo3 hyperparameters of DiffusionQL (sb3_difffp.DiffusionQL), keyed by environment id.
#
#   python -m sb3_difffp.zoo train --algo diffusion_ql --env Pendulum-v1
#
# This file is the default of `python -m sb3_difffp.zoo train --algo diffusion_ql` (no --conf-file needed).
# The game ids (sb3_difffp/...) are one player against a uniform-random opponent, see sb3_difffp.registration.

# Default hyperparameters for environments not listed: the algorithm's own defaults
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# The defaults of DiffusionQL, spelled out (benchmarks/studies/1_learners.md: 5 seeds against SAC, TD3 and QSM)
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 100
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_improvement: 'action_gradient'
  n_diffusion_steps: 10
  beta_schedule: 'geometric'
  action_gradient_steps: 2
  action_lr: 0.03
  persist_refined_actions: True
  refinement_starts: 100
  persistence_starts: 1000
  exploration_noise_std: [0.6, 0.1]
  exploration_decay_steps: 5000
  policy_kwargs: "dict(net_arch=[256, 256])"


# MuJoCo: rl-zoo3's SAC settings of these tasks (learning_starts 10000) and a constant exploration noise of 0.1: the
# 10k uniform-random steps already explore broadly. The default anneal (0.6 to 0.1 over the first 5k environment
# steps) is spent inside that warm-up, but its noise on the random actions still cost return (3 seeds at 30k steps,
# HalfCheetah: 1518 with 0.1, 711 with the default, SAC 425; Hopper: 295 with 0.1, 236 with the default, SAC 269;
# benchmarks/RESULTS.md).
HalfCheetah-v5: &mujoco
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_starts: 10000
  exploration_noise_std: 0.1

Hopper-v5:
  <<: *mujoco

# One-shot games: one step per episode, a constant observation; the best response to the uniform opponent is a
# point (saddle) or the ends of the interval (hide and seek). Not tuned.
sb3_difffp/HideAndSeek-v0: &one-shot
  n_timesteps: 2000
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 2000
  learning_starts: 100
  batch_size: 256
  n_diffusion_steps: 5
  beta_schedule: 'vp'
  action_gradient_steps: 2
  action_lr: 0.03
  policy_kwargs: "dict(net_arch=[64, 64])"

sb3_difffp/Saddle-v0:
  <<: *one-shot

# MPE-adversary: 25-step episodes. Not tuned.
sb3_difffp/MPEAdversaryEgo-v0: &mpe
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.95
  n_diffusion_steps: 5
  beta_schedule: 'vp'
  action_gradient_steps: 2
  action_lr: 0.03
  policy_kwargs: "dict(net_arch=[256, 256])"

sb3_difffp/MPEAdversaryAdversary-v0:
  <<: *mpe

# Racing: episodes of up to 300 steps (one minute). Not tuned.
sb3_difffp/RacingAttacker-v0: &racing
  n_timesteps: 50000
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  n_diffusion_steps: 5
  beta_schedule: 'vp'
  action_gradient_steps: 2
  action_lr: 0.03
  policy_kwargs: "dict(net_arch=[256, 256])"

sb3_difffp/RacingDefender-v0:
  <<: *racing
