# Fictitious play on hide-and-seek (a one-shot game with a known equilibrium: the hider puts half its mass at each
# end) with DiffusionQL best responses and the rule the benchmarks recommend: the Nash meta-solver over pure members,
# alternating updates (benchmarks/RESULTS.md: exact NashConv 0.000 after 10 iterations on 3 seeds of 3).
#
#   sb3-difffp fp zoo_configs/fp/hide_and_seek.yml --seeds 0    # one seed: 3 to 6 min on 2 loaded CPU cores
game: hide_and_seek
algo: diffusion_ql
hyperparams:
  learning_starts: 100
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 10
br_timesteps: 800
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 100
seeds: [0, 1, 2]
