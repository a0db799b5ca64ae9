"""
Environments: the two-peak bandit, the continuous one-shot zero-sum and general-sum games, and the paper's two
benchmarks.

The benchmarks follow PettingZoo's naming, ``mpe_adversary_v0.parallel_env(...)`` and
``racing_v0.parallel_env(...)``, and so does MPE simple_tag, three pursuers sharing one policy against an evader
(``simple_tag_v0.parallel_env(...)``); they need the ``games`` extra (``pip install 'sb3-difffp[games]'``), imported
only when an environment is built. Importing this package registers each game's single-agent views (one player
against a uniform-random opponent) as Gymnasium ids, ``gymnasium.make("sb3_difffp/MPEAdversaryEgo-v0")``.
"""

from sb3_difffp.envs import (
    mpe_adversary_v0,
    racing_v0,
    registration,  # noqa: F401 (importing it registers the sb3_difffp/... Gymnasium ids)
    simple_tag_v0,
)
from sb3_difffp.envs.bandit import TWO_PEAK_LAYOUTS, TwoPeakBandit
from sb3_difffp.envs.general_sum import OneShotGeneralSumGame
from sb3_difffp.envs.general_sum_games import CournotGame, battle_of_the_sexes, cournot
from sb3_difffp.envs.mpe_adversary import MPEAdversaryEnv
from sb3_difffp.envs.one_shot import OneShotZeroSumGame, hide_and_seek, saddle_game, sum_game_2d
from sb3_difffp.envs.racing import RacingEnv
from sb3_difffp.envs.simple_tag import SimpleTagEnv

__all__ = [
    "TWO_PEAK_LAYOUTS",
    "CournotGame",
    "MPEAdversaryEnv",
    "OneShotGeneralSumGame",
    "OneShotZeroSumGame",
    "RacingEnv",
    "SimpleTagEnv",
    "TwoPeakBandit",
    "battle_of_the_sexes",
    "cournot",
    "hide_and_seek",
    "mpe_adversary_v0",
    "racing_v0",
    "saddle_game",
    "simple_tag_v0",
    "sum_game_2d",
]
