# Table 1's fictitious play on MPE-adversary with td3 best responses (benchmarks/studies/6_mpe_adversary.md): 8 iterations of
# 10k steps per best response, the Nash meta-solver over pure members with alternating updates (DiffusionQL's and
# TD3's fastest rule on the one-shot games, §3), 2 x 64 networks sized for 2 CPU cores.
#
#   python benchmarks/fp_study.py run --configs zoo_configs/fp/table1/*.yml --out benchmarks/logs/table1
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: td3
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 50
seeds: [0, 1, 2]
