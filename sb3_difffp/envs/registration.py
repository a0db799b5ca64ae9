"""
The Gymnasium ids of the games' single-agent views, registered on import: the module rl-zoo3 is given,
``--gym-packages sb3_difffp.envs.registration``, and that ``import sb3_difffp.envs`` runs.

An id is one player of a game against a uniform-random opponent, built by
:func:`sb3_difffp.registration.single_agent_env` (which documents the ids). That builder wraps the game in
fictitious play's opponent wrapper, which lives above the environments; this module names it by a string entry
point (``"module:function"``, which Gymnasium imports when an environment is made) and imports nothing above
``sb3_difffp.envs``, so that the environments stay free of the layers built on them while this long-standing
module name keeps working.
"""

from typing import Any, NamedTuple

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from sb3_difffp.envs.games import GAMES, Game

__all__ = ["ENTRY_POINT", "ENV_IDS", "GAMES", "NAMESPACE", "EnvEntry", "Game", "register_envs"]

NAMESPACE = "sb3_difffp"

ENTRY_POINT = "sb3_difffp.registration:single_agent_env"
"""What every id builds: one player of a game against an opponent (a uniform-random one by default)."""


class EnvEntry(NamedTuple):
    """One registered id: the game, the learner's agent name, and the game's default horizon."""

    game: str
    learner: str
    max_episode_steps: int


ENV_IDS: dict[str, EnvEntry] = {
    f"{NAMESPACE}/HideAndSeek-v0": EnvEntry("hide_and_seek", "player_0", 1),
    f"{NAMESPACE}/Saddle-v0": EnvEntry("saddle", "player_0", 1),
    f"{NAMESPACE}/MPEAdversaryEgo-v0": EnvEntry("mpe_adversary", "ego", 25),
    f"{NAMESPACE}/MPEAdversaryAdversary-v0": EnvEntry("mpe_adversary", "adversary", 25),
    f"{NAMESPACE}/RacingAttacker-v0": EnvEntry("racing", "attacker", 300),
    f"{NAMESPACE}/RacingDefender-v0": EnvEntry("racing", "defender", 300),
}
"""The ids :func:`register_envs` registers; each ``game`` is a key of :data:`~sb3_difffp.envs.games.GAMES`."""


def register_envs() -> list[str]:
    """
    Register the ids of :data:`ENV_IDS` with Gymnasium, each id once however often this is called.

    :return: the registered ids (all of them, whether registered now or before)
    """
    for env_id, entry in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=ENTRY_POINT,
            max_episode_steps=entry.max_episode_steps,
            kwargs={"game": entry.game, "learner": entry.learner},
        )
    return list(ENV_IDS)


def __getattr__(name: str) -> Any:
    # single_agent_env was defined here before it moved above the environments: an old
    # ``from sb3_difffp.envs.registration import single_agent_env`` gets it the way Gymnasium gets the ids' builder,
    # from the entry point string, when asked for (PEP 562), so that importing this module imports nothing above it.
    if name == "single_agent_env":
        return load_env_creator(ENTRY_POINT)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Importing the module registers the ids, the way Gymnasium's environment packages do: this is what
# rl-zoo3's --gym-packages sb3_difffp.envs.registration relies on.
register_envs()
