"""Fictitious play: one player's average strategy as a pool of checkpoints, and as a mixture policy."""

from sb3_difffp.fictitious_play.mixture import MixturePolicy, UniformRandomPolicy, seeded_predict, validate_weights
from sb3_difffp.fictitious_play.pool import (
    WEIGHTING_RULES,
    CheckpointIntegrityError,
    CheckpointPool,
    ManifestError,
    PoolMember,
    fp_weights,
    mixing_rate,
    parameter_hash,
    resolve_weighting,
)

__all__ = [
    "WEIGHTING_RULES",
    "CheckpointIntegrityError",
    "CheckpointPool",
    "ManifestError",
    "MixturePolicy",
    "PoolMember",
    "UniformRandomPolicy",
    "fp_weights",
    "mixing_rate",
    "parameter_hash",
    "resolve_weighting",
    "seeded_predict",
    "validate_weights",
]
