# Table 1's DiffusionQL config (zoo_configs/fp/table1/diffusion_ql.yml) with the learner's cheapest step that keeps
# Pendulum's returns (benchmarks/studies/1_learners.md, "The critic target from the replay buffer"): one refinement
# step at twice the rate and the critic target's action read from the replay buffer, 0.96x SAC's wall per step on
# Pendulum. In a Table 1 seed it saves less, 0.79-0.87 of the default's time (benchmarks/studies/1_learners.md, "A Table 1
# seed at the cheapest step"). Everything else as Table 1: 8 iterations of 10k steps per best response, nash over pure
# members, alternating updates, 2 x 64 networks.
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/table1_fast/diffusion_ql.yml \
#       --seeds 0 --workers 1 --out benchmarks/logs/table1_fast
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: diffusion_ql
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  action_gradient_steps: 1
  action_lr: 0.06
  target_action_source: replay
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 50
seeds: [0, 1, 2]
