# Table 1's setup (zoo_configs/fp/table1/, benchmarks/studies/6_mpe_adversary.md) with the baseline SAC of the paper's public code
# emulated in SB3's SAC: its critic target multiplies by the discount twice (r + gamma * gamma * Q, so an effective
# gamma of 0.99^2 = 0.9801) and its entropy coefficient is fixed at 0.1 instead of learned.
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/authors/{sac,td3}.yml \
#       --out benchmarks/logs/table1_authors --workers 1
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: sac
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.9801
  ent_coef: 0.1
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 50
seeds: [0, 1, 2]
