# Fictitious play on MPE simple_tag with sac best responses, sized for 2 CPU cores (2 x 64 networks): three pursuers
# sharing one policy (each acts from its own observation; the team's learner takes three transitions per game step)
# against one evader. The game is general-sum (the evader's boundary penalty goes to nobody); the weights are
# fictitious play's own (nash, prd and cce solve its meta-game too). A tournament counts a pursuers' win when they tag the
# evader at least once in the 25 steps.
#
#   sb3-difffp fp zoo_configs/fp/simple_tag_sac.yml --out runs/simple_tag_sac
#   sb3-difffp exploitability runs/simple_tag_sac
#   sb3-difffp plot runs/simple_tag_sac
game: simple_tag
env_kwargs: {n_pursuers: 3, n_obstacles: 2, max_cycles: 25, action_mode: xy}
algo: sac
hyperparams:
  learning_starts: 500
  batch_size: 256
  gamma: 0.95
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[64, 64])"
n_iterations: 8
br_timesteps: 5000
weighting: fictitious
eval_episodes: 50
seeds: [0, 1, 2]
