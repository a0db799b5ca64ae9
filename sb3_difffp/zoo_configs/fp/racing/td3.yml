# The racing study's fictitious play with td3 best responses (benchmarks/studies/7_racing.md): highway-env's racetrack,
# 6 iterations of 20k steps per best response, the zero-sum reward (so that the Nash meta-solver applies and Eq. 3 is
# a NashConv), the Nash meta-solver over pure members with alternating updates, as on MPE-adversary; 2 x 64 networks.
#
#   python benchmarks/fp_study.py run --configs zoo_configs/fp/racing/*.yml --out benchmarks/logs/racing
game: racing
env_kwargs: {track: racetrack, max_steps: 300, zero_sum: true}
algo: td3
hyperparams:
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 6
br_timesteps: 20000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 20
seeds: [0, 1, 2]
