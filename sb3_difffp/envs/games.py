"""
The table of the games, by name: how to build each, whether it renders, and its players.

The layers above (experiment configs, the single-agent Gymnasium ids) name a game by its key here. Each factory
imports its game's module when called, so that reading the table needs none of the games' optional dependencies
(the ``games`` extra).

A config names, without ``trust_code``, only a registered game (:func:`registered_factory`): a key of :data:`GAMES`,
one of their factories' ``"module:function"`` spellings, or a game an installed package declares as an entry point
of the group :data:`GAME_ENTRY_POINTS`.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

from pettingzoo import ParallelEnv

from sb3_difffp.common.imports import import_registered, registered_as, registered_entry_points
from sb3_difffp.common.io import quote


def _hide_and_seek(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.one_shot import hide_and_seek

    return hide_and_seek(**kwargs)


def _saddle(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.one_shot import saddle_game

    return saddle_game(**kwargs)


def _sum_game_2d(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.one_shot import sum_game_2d

    return sum_game_2d(**kwargs)


def _cournot(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.general_sum_games import cournot

    return cournot(**kwargs)


def _battle_of_the_sexes(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs.general_sum_games import battle_of_the_sexes

    return battle_of_the_sexes(**kwargs)


def _mpe_adversary(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs import mpe_adversary_v0

    return mpe_adversary_v0.parallel_env(**kwargs)


def _simple_tag(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs import simple_tag_v0

    return simple_tag_v0.parallel_env(**kwargs)


def _racing(**kwargs: Any) -> ParallelEnv:
    from sb3_difffp.envs import racing_v0

    return racing_v0.parallel_env(**kwargs)


class Game(NamedTuple):
    """
    A game: how to build it, whether it renders (the one-shot games do not), its players, the ``possible_agents`` of
    the environments it builds with its default arguments, in their order (known without building one, which for the
    benchmarks needs their optional dependencies), and its public factories as ``"module:function"``, where they are
    defined and where users import them from (what a run made from Python with one records, read back as this game:
    :func:`game_named_by`).
    """

    make: Callable[..., ParallelEnv]
    renders: bool
    players: tuple[str, ...]
    factories: tuple[str, ...] = ()


GAMES: dict[str, Game] = {
    "hide_and_seek": Game(_hide_and_seek, False, ("player_0", "player_1"), ("sb3_difffp.envs.one_shot:hide_and_seek",)),
    "saddle": Game(_saddle, False, ("player_0", "player_1"), ("sb3_difffp.envs.one_shot:saddle_game",)),
    "sum_game_2d": Game(_sum_game_2d, False, ("player_0", "player_1"), ("sb3_difffp.envs.one_shot:sum_game_2d",)),
    "cournot": Game(_cournot, False, ("player_0", "player_1"), ("sb3_difffp.envs.general_sum_games:cournot",)),
    "battle_of_the_sexes": Game(
        _battle_of_the_sexes, False, ("player_0", "player_1"), ("sb3_difffp.envs.general_sum_games:battle_of_the_sexes",)
    ),
    "mpe_adversary": Game(
        _mpe_adversary,
        True,
        ("ego", "adversary"),
        ("sb3_difffp.envs.mpe_adversary:parallel_env", "sb3_difffp.envs.mpe_adversary_v0:parallel_env"),
    ),
    "simple_tag": Game(
        _simple_tag,
        True,
        ("pursuers", "evader"),
        ("sb3_difffp.envs.simple_tag:parallel_env", "sb3_difffp.envs.simple_tag_v0:parallel_env"),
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


GAME_ENTRY_POINTS = "sb3_difffp.games"
"""The entry-point group through which an installed package registers its games: ``name = "module:factory"``."""


def entry_point_games() -> dict[str, str]:
    """
    The games installed packages register, name -> ``"module:factory"`` (read from their metadata, importing nothing);
    a name of :data:`GAMES` stays the shipped game's.
    """
    return {name: path for name, path in registered_entry_points(GAME_ENTRY_POINTS).items() if name not in GAMES}


def registered_factory(name: str) -> Callable[..., ParallelEnv] | None:
    """
    The factory of a registered game: a key of :data:`GAMES` or a spelling :func:`game_named_by` knows, or an entry
    point's name, its exact ``"module:factory"`` or the factory's own name, which a run made from Python records
    (:func:`~sb3_difffp.common.imports.registered_as`). The name is compared with the registries before anything is
    imported; for an entry point only its module is imported, and only its factory read. None for any other name.

    :raises ValueError: if a registered entry point does not import
    """
    shipped = name if name in GAMES else game_named_by(name)
    if shipped is not None:
        return GAMES[shipped].make
    installed = entry_point_games()
    path = installed.get(name, name if name in installed.values() else None) or registered_as(name, installed.values())
    if path is None:
        return None
    try:
        factory = import_registered(path, {path})
    except (ImportError, AttributeError) as error:
        raise ValueError(
            f"game {quote(name)} is registered as {path!r} by an installed package ({GAME_ENTRY_POINTS} entry points), "
            f"which does not import ({error}): reinstall that package."
        ) from error
    if not callable(factory):
        raise ValueError(f"game {quote(name)} is registered as {path!r}, which is not callable: it must build a ParallelEnv.")
    return factory
