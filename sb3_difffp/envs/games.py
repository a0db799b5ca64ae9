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
    A two-player game: how to build it, whether it renders (the one-shot games do not), its players, the
    ``possible_agents`` of the environments it builds, in their order (known without building one, which for the
    benchmarks needs their optional dependencies), and its public factories as ``"module:function"``, where they are
    defined and where users import them from (what a run made from Python with one records, read back as this game:
    :func:`game_named_by`).
    """

    make: Callable[..., ParallelEnv]
    renders: bool
    players: tuple[str, str]
    factories: tuple[str, ...] = ()


GAMES: dict[str, Game] = {
    "hide_and_seek": Game(_hide_and_seek, False, ("player_0", "player_1"), ("sb3_difffp.envs.one_shot:hide_and_seek",)),
    "saddle": Game(_saddle, False, ("player_0", "player_1"), ("sb3_difffp.envs.one_shot:saddle_game",)),
    "sum_game_2d": Game(_sum_game_2d, False, ("player_0", "player_1"), ("sb3_difffp.envs.one_shot:sum_game_2d",)),
    "mpe_adversary": Game(
        _mpe_adversary,
        True,
        ("ego", "adversary"),
        ("sb3_difffp.envs.mpe_adversary:parallel_env", "sb3_difffp.envs.mpe_adversary_v0:parallel_env"),
    ),
    "racing": Game(
        _racing,
        True,
        ("attacker", "defender"),
        ("sb3_difffp.envs.racing.env:parallel_env", "sb3_difffp.envs.racing_v0:parallel_env"),
    ),
}
"""The games, by name."""


def game_named_by(path: str) -> str | None:
    """
    The name of the game of :data:`GAMES` whose factory ``path`` (``"module:function"``) names, its public one or the
    table's own; None for any other path.
    """
    for name, game in GAMES.items():
        if path in (*game.factories, f"{game.make.__module__}:{game.make.__qualname__}"):
            return name
    return None
