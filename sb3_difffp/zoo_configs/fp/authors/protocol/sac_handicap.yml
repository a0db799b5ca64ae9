# Table 1 under the protocol of the paper's public code, as far as this package's options play it
# (benchmarks/RESULTS.md §6, "The authors' protocol"):
# - their world: 2 good agents, 3 landmarks, 100-step episodes, the good agents sharing one policy from their own
#   observations (team: shared);
# - their loop: 100 iterations of 1,024 game steps per player and best response, one continuing learner per player
#   (warm_start with keep_replay_buffer) whose buffer is filled once with uniform-random steps (33,334 game steps:
#   their 100k random transitions split over the three agents), the opponent's member drawn again at every step,
#   linear averaging, one gradient step per game step;
# - what differs, and why: our learners' settings for 2 CPU cores (2 x 64 networks, batch 256; theirs 3 x 256 Mish and
#   batch 1,024); linear averaging without their untrained initial snapshot's weight (2 / ((k + 1)(k + 2)) after k
#   iterations, under 0.1 % from k = 45); alternating updates with the ego first (theirs: the adversary first); one
#   member for the whole opposing team per step (theirs: one per agent); our zero-sum shaped reward with its outcome
#   bonus; each seat filled from the other player's pool (theirs fill it from the learner's own pool, an apparent slip);
#   terminal transitions stored (theirs drop them); Eq. 3 scored by games of the profile (evaluation: episodes).
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/authors/protocol/*.yml \
#       --out benchmarks/logs/table1_protocol --workers 1
# The paper code's SAC emulated: its target multiplies by the discount twice (0.99^2) and its entropy coefficient
# is fixed at 0.1.
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped, N: 2, n_landmarks: 3, max_cycles: 100, team: shared}
algo: sac
hyperparams:
  learning_starts: 0
  batch_size: 256
  gamma: 0.9801
  ent_coef: 0.1
  buffer_size: 1000000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 100
br_timesteps: 1024
random_prefill: 33334
warm_start: true
keep_replay_buffer: true
weighting: linear
update: alternating
opponent_sampling: step
evaluation: episodes
eval_episodes: 10
seeds: [0, 1, 2]
