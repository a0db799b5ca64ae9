"""Fictitious play: one player's average strategy as a pool of checkpoints, and as a mixture policy; Eq. 3."""

from sb3_difffp.fictitious_play.evaluation import expected_return, play_episodes
from sb3_difffp.fictitious_play.exploitability import ExactGame, Exploitability, PlayerImprovement
from sb3_difffp.fictitious_play.matrix_games import matrix_fictitious_play, nash_equilibrium, solve_zero_sum
from sb3_difffp.fictitious_play.mixture import MixturePolicy, UniformRandomPolicy, seeded_predict, validate_weights
from sb3_difffp.fictitious_play.payoffs import PayoffTable, PayoffTableError
from sb3_difffp.fictitious_play.pool import (
    CheckpointIntegrityError,
    CheckpointPool,
    ManifestError,
    PoolMember,
    StoredPolicy,
    UntrustedClassError,
    parameter_hash,
)
from sb3_difffp.fictitious_play.trainer import FictitiousPlay
from sb3_difffp.fictitious_play.weighting import WEIGHTING_RULES, WEIGHTINGS, fp_weights, mixing_rate, resolve_weighting
from sb3_difffp.fictitious_play.wrapper import FPOpponentVecEnv, FPOpponentWrapper

__all__ = [
    "WEIGHTINGS",
    "WEIGHTING_RULES",
    "CheckpointIntegrityError",
    "CheckpointPool",
    "ExactGame",
    "Exploitability",
    "FPOpponentVecEnv",
    "FPOpponentWrapper",
    "FictitiousPlay",
    "ManifestError",
    "MixturePolicy",
    "PayoffTable",
    "PayoffTableError",
    "PlayerImprovement",
    "PoolMember",
    "StoredPolicy",
    "UniformRandomPolicy",
    "UntrustedClassError",
    "expected_return",
    "fp_weights",
    "matrix_fictitious_play",
    "mixing_rate",
    "nash_equilibrium",
    "parameter_hash",
    "play_episodes",
    "resolve_weighting",
    "seeded_predict",
    "solve_zero_sum",
    "validate_weights",
]
