# rl-zoo3 hyperparameters of SAC, the baseline, on the environments of sb3-difffp, keyed by environment id.
#
#   python -m sb3_difffp.zoo train --algo sac --env sb3_difffp/Saddle-v0
#
# `python -m sb3_difffp.zoo train --algo sac` reads this file for the ids it lists; for any other id it reads
# rl-zoo3's own hyperparams/sac.yml, as rl-zoo3 does. The game ids (sb3_difffp/...) are one player against a
# uniform-random opponent, see sb3_difffp.registration.

# Default hyperparameters for environments not listed (with --conf-file): SAC's own defaults
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# SAC's defaults, the baseline of benchmarks/RESULTS.md: about -140 mean return at 20k steps (5 seeds).
# rl-zoo3's own entry raises the learning rate to 1e-3.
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
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"


# MuJoCo: rl-zoo3's SAC settings of the -v4 ids (its files name no -v5), the baseline of benchmarks/RESULTS.md.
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
  policy_kwargs: "dict(net_arch=[256, 256])"

sb3_difffp/RacingDefender-v0:
  <<: *racing
