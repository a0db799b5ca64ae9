# Table 1's setup (zoo_configs/fp/table1/, benchmarks/studies/6_mpe_adversary.md) moved toward the protocol of the
# paper's public code one factor at a time; step 3 of 5, each step keeping the ones before it:
#   and the good agents as one shared policy acting from each agent's own observation (team: shared; §6: one
#   team policy on the joint observation).
# Everything else as §6: 8 iterations of 10k steps per best response, nash over pure members, alternating updates,
# 2 x 64 networks, gamma 0.95, 50 evaluation episodes per pair of members.
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/authors/factors/3_shared/*.yml \
#       --out benchmarks/logs/table1_factors/3_shared
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped, max_cycles: 100, n_landmarks: 3, team: shared}
algo: sac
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
