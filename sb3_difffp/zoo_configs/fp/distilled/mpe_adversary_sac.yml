# Fictitious play on MPE-adversary with SAC best responses, Table 1's setup (zoo_configs/fp/table1/sac.yml) at half
# its iterations and half their steps, each player's average strategy also distilled into one diffusion policy after
# every iteration (average: distilled, the fit's defaults): the distilled average against the mixture of the same run,
# head to head in both roles (benchmarks/studies/9_distilled_average.md).
#
#   sb3-difffp fp zoo_configs/fp/distilled/mpe_adversary_sac.yml --out benchmarks/logs/distilled_mpe
#   sb3-difffp tournament distilled=benchmarks/logs/distilled_mpe mixture=benchmarks/logs/distilled_mpe \
#       --average distilled mixture --games 200
game: mpe_adversary
env_kwargs: {action_mode: xy, reward: shaped}
algo: sac
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 4
br_timesteps: 5000
weighting: nash
update: alternating
deterministic_members: true
eval_episodes: 50
average: distilled
seeds: [0, 1, 2]
