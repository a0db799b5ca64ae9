# rl-zoo3 hyperparameters of QSM (sb3_difffp.QSM, Q-score matching), keyed by environment id.
#
#   python -m sb3_difffp.zoo train --algo qsm --env Pendulum-v1
#
# This file is the default of `python -m sb3_difffp.zoo train --algo qsm` (no --conf-file needed).
# The game ids (sb3_difffp/...) are one player against a uniform-random opponent, see sb3_difffp.registration.

# Default hyperparameters for environments not listed: the algorithm's own defaults
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# The defaults of QSM, spelled out: the scale-free target (benchmarks/studies/1_learners.md). The official settings
# are q_score_normalization: 'none', q_score_scale: 50.0, n_diffusion_steps: 5.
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
  n_diffusion_steps: 10
  beta_schedule: 'vp'
  q_score_scale: 3.0
  q_score_normalization: 'batch'
  target_policy_noise: 0.1
  target_noise_clip: 0.5
  exploration_noise_std: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"


# MuJoCo: rl-zoo3's SAC settings of these tasks (learning_starts 10000), the rest QSM's defaults. Not measured.
HalfCheetah-v5: &mujoco
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_starts: 10000

Hopper-v5:
  <<: *mujoco

# One-shot games: one step per episode, a constant observation. Not tuned.
sb3_difffp/HideAndSeek-v0: &one-shot
  n_timesteps: 2000
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 2000
  learning_starts: 100
  batch_size: 256
  n_diffusion_steps: 5
  q_score_scale: 50.0
  q_score_normalization: 'none'  # the official target, as these entries were measured (benchmarks/studies/6_mpe_adversary.md and 7_racing.md)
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
  q_score_scale: 50.0
  q_score_normalization: 'none'  # the official target, as these entries were measured (benchmarks/studies/6_mpe_adversary.md and 7_racing.md)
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
  q_score_scale: 50.0
  q_score_normalization: 'none'  # the official target, as these entries were measured (benchmarks/studies/6_mpe_adversary.md and 7_racing.md)
  policy_kwargs: "dict(net_arch=[256, 256])"

sb3_difffp/RacingDefender-v0:
  <<: *racing
