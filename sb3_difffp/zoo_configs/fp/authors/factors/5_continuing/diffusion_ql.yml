# Table 1's setup (zoo_configs/fp/table1/, benchmarks/studies/6_mpe_adversary.md) moved toward the protocol of the
# paper's public code one factor at a time; step 5 of 5, each step keeping the ones before it:
#   and one continuing learner per player (warm_start with keep_replay_buffer) whose buffer is filled once
#   with 33,334 uniform-random game steps (§6: a fresh learner per best response, 500 learning_starts).
# Everything else as §6: 8 iterations of 10k steps per best response, nash over pure members, alternating updates,
# 2 x 64 networks, gamma 0.95, 50 evaluation episodes per pair of members.
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/authors/factors/5_continuing/*.yml \
#       --out benchmarks/logs/table1_factors/5_continuing
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped, max_cycles: 100, n_landmarks: 3, team: shared}
algo: diffusion_ql
hyperparams:
  learning_starts: 0
  batch_size: 256
  gamma: 0.95
  buffer_size: 1000000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: nash
update: alternating
deterministic_members: true
opponent_sampling: step
random_prefill: 33334
warm_start: true
keep_replay_buffer: true
eval_episodes: 50
seeds: [0, 1, 2]
