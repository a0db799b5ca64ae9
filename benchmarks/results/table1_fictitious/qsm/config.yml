game: mpe_adversary
algo: qsm
n_iterations: 8
br_timesteps: 10000
env_kwargs:
  action_mode: xy
  reward: shaped
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  policy_kwargs: dict(net_arch=[64, 64])
weighting: fictitious
update: simultaneous
eval_episodes: 50
n_envs: 1
warm_start: false
keep_replay_buffer: false
deterministic_members: false
seeds:
- 0
- 1
- 2
policy: MlpPolicy
