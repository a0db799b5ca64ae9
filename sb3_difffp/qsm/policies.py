from typing import Any

from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN

from sb3_difffp.diffusion.policies import DiffusionPolicy


class QSMPolicy(DiffusionPolicy):
    """
    Policy of :class:`~sb3_difffp.QSM`: the diffusion actor and critics of
    :class:`~sb3_difffp.diffusion.policies.DiffusionPolicy`, with QSM's sampler, which clips the iterate
    ``a_t`` to [-1, 1] at each step (``sample_clip="xt"``, the official code's ``clip_sampler``).
    """

    def __init__(self, *args: Any, sample_clip: str = "xt", **kwargs: Any):
        super().__init__(*args, sample_clip=sample_clip, **kwargs)  # type: ignore[arg-type]


MlpPolicy = QSMPolicy


class CnnPolicy(QSMPolicy):
    """:class:`QSMPolicy` for image observations: SB3's ``NatureCNN`` features, one extractor per network."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class MultiInputPolicy(QSMPolicy):
    """:class:`QSMPolicy` for Dict observations: SB3's ``CombinedExtractor`` features, one extractor per network."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
