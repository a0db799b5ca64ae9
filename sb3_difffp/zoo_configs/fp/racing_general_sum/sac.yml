# The racing study on the paper's general-sum reward, sac best responses (beside the zero-sum study of
# benchmarks/studies/7_racing.md): highway-env's racetrack, 6 iterations of 20k steps per best response; each car is paid its
# relative progress and its own boundary and slow-driving penalties, which do not cancel. The Nash meta-solver solves
# the general-sum meta-game (both players' payoffs; of several equilibria, the one of most welfare), over pure members
# with alternating updates; the history's exploitability is a NashConv. The paper's rule: --weighting fictitious.
#
#   python benchmarks/fp_study.py run --configs zoo_configs/fp/racing_general_sum/*.yml --out benchmarks/logs/racing_general_sum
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
br_timesteps: 20000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 20
seeds: [0, 1, 2]
