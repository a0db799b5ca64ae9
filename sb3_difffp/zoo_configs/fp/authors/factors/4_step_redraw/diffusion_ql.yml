# Table 1's setup (zoo_configs/fp/table1/, benchmarks/studies/6_mpe_adversary.md) moved toward the protocol of the
# paper's public code one factor at a time; step 4 of 5, each step keeping the ones before it:
#   and the opponent's member drawn again at every step (opponent_sampling: step; §6: once per episode).
# Everything else as §6: 8 iterations of 10k steps per best response, nash over pure members, alternating updates,
# 2 x 64 networks, gamma 0.95, 50 evaluation episodes per pair of members.
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/authors/factors/4_step_redraw/*.yml \
#       --out benchmarks/logs/table1_factors/4_step_redraw
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped, max_cycles: 100, n_landmarks: 3, team: shared}
algo: diffusion_ql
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
opponent_sampling: step
eval_episodes: 50
seeds: [0, 1, 2]
