# Fictitious play in two-car racing on highway-env's racetrack with sac best responses, sized for 2 CPU cores.
#
#   sb3-difffp fp zoo_configs/fp/racing_sac.yml --out runs/racing_sac
#   sb3-difffp plot runs/racing_sac --trajectories 1 6
game: racing
env_kwargs: {track: racetrack, max_steps: 300}
algo: sac
hyperparams:
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 6
br_timesteps: 10000
weighting: fictitious
eval_episodes: 20
seeds: [0, 1]
