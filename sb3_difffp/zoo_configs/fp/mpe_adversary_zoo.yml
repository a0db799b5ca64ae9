# Fictitious play on MPE-adversary with each player's hyperparameters taken from its rl-zoo3 entry
# (zoo_configs/diffusion_ql.yml; n_timesteps there is ignored: a best response trains for br_timesteps).
#
#   sb3-difffp fp zoo_configs/fp/mpe_adversary_zoo.yml
game: mpe_adversary
algo: diffusion_ql
hyperparams:
  ego: {zoo: sb3_difffp/MPEAdversaryEgo-v0}
  adversary: {zoo: sb3_difffp/MPEAdversaryAdversary-v0}
n_iterations: 8
br_timesteps: 5000
eval_episodes: 50
seeds: [0]
