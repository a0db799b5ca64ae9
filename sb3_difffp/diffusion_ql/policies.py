from sb3_difffp.common.policies import DiffusionPolicy


class DiffusionQLPolicy(DiffusionPolicy):
    """
    Policy of :class:`~sb3_difffp.DiffusionQL`: a diffusion actor (DDPM over actions in [-1, 1]) with its EMA
    target, and twin critics with Polyak targets. The arguments are those of
    :class:`~sb3_difffp.common.policies.DiffusionPolicy`; ``n_diffusion_steps`` and ``beta_schedule`` are set by
    the algorithm.
    """


MlpPolicy = DiffusionQLPolicy
