game: racing
algo: td3
n_iterations: 6
br_timesteps: 20000
env_kwargs:
  track: racetrack
  max_steps: 300
  zero_sum: true
hyperparams:
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  buffer_size: 100000
  policy_kwargs: dict(net_arch=[64, 64])
weighting: nash
update: alternating
eval_episodes: 20
n_envs: 1
warm_start: false
keep_replay_buffer: false
deterministic_members: true
seeds:
- 0
- 1
- 2
policy: MlpPolicy
