"""Fictitious play (Algorithm 1): best responses, the average strategies and their meta-solvers, Eq. 3.

The run folder behind it (pools on disk, policy files, history, resume checks) is :mod:`sb3_difffp.store`.
"""

from sb3_difffp.fictitious_play.evaluation import expected_return, play_episodes
from sb3_difffp.fictitious_play.exact import ExactGame
from sb3_difffp.fictitious_play.exploitability import Exploitability, PlayerImprovement
from sb3_difffp.fictitious_play.matrix_games import matrix_fictitious_play, nash_equilibrium, solve_zero_sum
from sb3_difffp.fictitious_play.meta_solvers import WEIGHTING_RULES, WEIGHTINGS, fp_weights, mixing_rate, resolve_weighting
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.settings import FPSettings, SettingError
from sb3_difffp.fictitious_play.sharing import SharedPolicyVecEnv
from sb3_difffp.fictitious_play.trainer import FictitiousPlay
from sb3_difffp.fictitious_play.wrapper import FPOpponentVecEnv, FPOpponentWrapper

__all__ = [
    "WEIGHTINGS",
    "WEIGHTING_RULES",
    "CheckpointPool",
    "ExactGame",
    "Exploitability",
    "FPOpponentVecEnv",
    "FPOpponentWrapper",
    "FPSettings",
    "FictitiousPlay",
    "MixturePolicy",
    "PayoffTable",
    "PlayerImprovement",
    "SettingError",
    "SharedPolicyVecEnv",
    "expected_return",
    "fp_weights",
    "matrix_fictitious_play",
    "mixing_rate",
    "nash_equilibrium",
    "play_episodes",
    "resolve_weighting",
    "solve_zero_sum",
]
