# zoo_configs/fp/table1_fast/diffusion_ql.yml with one more lever: the rows of a batch that the replay buffer holds no
# a' for (an episode's truncated last row, the newest row) take the EMA actor's 1-pass DDIM chain instead of its full
# chain. With small networks a chain costs about the same on 3 rows as on 256, so on MPE-adversary's short episodes
# the full chain ran at nearly every update even with the replay target. A seed then costs about SAC's (0.95-1.00x), but
# on Pendulum one seed of five fell to -524 at 10k with it (benchmarks/studies/1_learners.md, "A Table 1 seed at the
# cheapest step"): a benchmark config, not a recommendation.
#
#   OMP_NUM_THREADS=1 python benchmarks/fp_study.py run --configs zoo_configs/fp/table1_fast/diffusion_ql_short_target.yml \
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
  target_diffusion_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 10000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 50
seeds: [0, 1, 2]
