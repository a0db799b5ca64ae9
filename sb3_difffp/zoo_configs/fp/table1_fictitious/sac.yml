# Table 1's fictitious play on MPE-adversary with sac best responses, under the second rule of benchmarks/studies/6_mpe_adversary.md:
# the paper's Algorithm 1 (fictitious weighting, simultaneous updates, each member playing its own stochastic
# policy), beside table1/sac.yml's Nash meta-solver over pure members, to find which rule suits each learner.
#
#   python benchmarks/fp_study.py run --configs zoo_configs/fp/table1_fictitious/*.yml --out benchmarks/logs/table1_fictitious
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: sac
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: fictitious
update: simultaneous
deterministic_members: false
eval_episodes: 50
seeds: [0, 1, 2]
