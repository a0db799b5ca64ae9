# rl-zoo3 hyperparameters of TD3, the baseline, on the environments of sb3-difffp, keyed by environment id.
#
#   python -m sb3_difffp.zoo train --algo td3 --env sb3_difffp/Saddle-v0
#
# `python -m sb3_difffp.zoo train --algo td3` reads this file for the ids it lists; for any other id it reads
# rl-zoo3's own hyperparams/td3.yml, as rl-zoo3 does. The game ids (sb3_difffp/...) are one player against a
# uniform-random opponent, see sb3_difffp.registration.

# Default hyperparameters for environments not listed (with --conf-file): TD3's own defaults
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

# TD3's defaults with 2 x 256 networks, the baseline of benchmarks/RESULTS.md: about -140 mean return at 20k
# steps (5 seeds). No action noise, as there; rl-zoo3's own entry adds N(0, 0.1) and starts learning at 10k steps.
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 1000000
  learning_starts: 100
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[256, 256])"

# One-shot games: one step per episode, a constant observation. TD3's policy is deterministic: the exploration
# comes from the action noise. Not tuned.
sb3_difffp/HideAndSeek-v0: &one-shot
  n_timesteps: 2000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 2000
  learning_starts: 100
  batch_size: 256
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[64, 64])"

sb3_difffp/Saddle-v0:
  <<: *one-shot

# MPE-adversary: 25-step episodes. Not tuned.
sb3_difffp/MPEAdversaryEgo-v0: &mpe
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.95
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"

sb3_difffp/MPEAdversaryAdversary-v0:
  <<: *mpe

# Racing: episodes of up to 300 steps (one minute). Not tuned.
sb3_difffp/RacingAttacker-v0: &racing
  n_timesteps: 50000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"

sb3_difffp/RacingDefender-v0:
  <<: *racing
