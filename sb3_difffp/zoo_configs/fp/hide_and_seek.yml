# Fictitious play on hide-and-seek (a one-shot game with a known equilibrium: the hider puts half its mass at each
# end) with DiffusionQL best responses: the configuration of the one-shot benchmark (benchmarks/RESULTS.md).
#
#   sb3-difffp fp zoo_configs/fp/hide_and_seek.yml
game: hide_and_seek
algo: diffusion_ql
hyperparams:
  learning_starts: 100
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 10
br_timesteps: 800
weighting: fictitious
eval_episodes: 100
seeds: [0, 1, 2]
