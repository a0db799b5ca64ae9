# mpe_adversary_diffusion_ql.yml with the Nash meta-solver: each pool is weighted by its player's equilibrium strategy
# of the meta-game among the pools' members (the game is zero-sum), sized for 2 CPU cores (2 x 64 networks).
#
#   sb3-difffp fp zoo_configs/fp/mpe_adversary_diffusion_ql_nash.yml --out runs/mpe_adversary_diffusion_ql_nash
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: diffusion_ql
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 5000
weighting: nash
eval_episodes: 50
seeds: [0, 1, 2]
