"""
The table of the two-player games, by name: how to build each, whether it renders, and its players.

The layers above (experiment configs, the single-agent Gymnasium ids) name a game by its key here. Each factory
imports its game's module when called, so that reading the table needs none of the games' optional dependencies
(the ``games`` extra).
"""

from collections.abc import Callable
from typing import Any, NamedTuple

from pettingzoo import ParallelEnv


def _hide_and_seek(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.one_shot import hide_and_seek

    return hide_and_seek(**kwargs)


def _saddle(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.one_shot import saddle_game

    return saddle_game(**kwargs)


def _sum_game_2d(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.one_shot import sum_game_2d

    return sum_game_2d(**kwargs)


def _mpe_adversary(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs import mpe_adversary_v0

    return mpe_adversary_v0.parallel_env(**kwargs)


def _racing(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs import racing_v0

    return racing_v0.parallel_env(**kwargs)


class Game(NamedTuple):
    """
    A two-player game: how to build it, whether it renders (the one-shot games do not), and its players, the
    ``possible_agents`` of the environments it builds, in their order (known without building one, which for the
    benchmarks needs their optional dependencies).
    """

    make: Callable[..., ParallelEnv]
    renders: bool
    players: tuple[str, str]


GAMES: dict[str, Game] = {
    "hide_and_seek": Game(_hide_and_seek, renders=False, players=("player_0", "player_1")),
    "saddle": Game(_saddle, renders=False, players=("player_0", "player_1")),
    "sum_game_2d": Game(_sum_game_2d, renders=False, players=("player_0", "player_1")),
    "mpe_adversary": Game(_mpe_adversary, renders=True, players=("ego", "adversary")),
    "racing": Game(_racing, renders=True, players=("attacker", "defender")),
}
"""The games, by name."""
