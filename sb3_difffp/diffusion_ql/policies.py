from typing import Any

from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN

from sb3_difffp.diffusion.policies import DiffusionPolicy


class DiffusionQLPolicy(DiffusionPolicy):
    """
    Policy of :class:`~sb3_difffp.DiffusionQL`: a diffusion actor (DDPM over actions in [-1, 1]) with its EMA
    target, and twin critics with Polyak targets. The arguments are those of
    :class:`~sb3_difffp.diffusion.policies.DiffusionPolicy`; ``n_diffusion_steps`` and ``beta_schedule`` are set by
    the algorithm.
    """


MlpPolicy = DiffusionQLPolicy


class CnnPolicy(DiffusionQLPolicy):
    """:class:`DiffusionQLPolicy` for image observations: SB3's ``NatureCNN`` features, one extractor per network."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class MultiInputPolicy(DiffusionQLPolicy):
    """:class:`DiffusionQLPolicy` for Dict observations: SB3's ``CombinedExtractor`` features, one extractor per network."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
