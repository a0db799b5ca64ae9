# Table 1's setup (zoo_configs/fp/table1/, benchmarks/studies/6_mpe_adversary.md) with the baseline TD3 of the paper's public code
# emulated in SB3's TD3: its distributional critic is handed the discount 0.99 as the "done" flag, so it bootstraps
# with (1 - 0.99) * 0.99 = 0.0099, a nearly myopic critic. Not emulated: its C51 critic with a support clamped to
# [0, 5] (SB3 has no distributional critic; SB3's TD3 regresses the mean return, unclamped).
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/authors/{sac,td3}.yml \
#       --out benchmarks/logs/table1_authors --workers 1
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: td3
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.0099
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 50
seeds: [0, 1, 2]
