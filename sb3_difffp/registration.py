"""
Single-agent views of the two-player games, registered as Gymnasium ids, for rl-zoo3 and ``gymnasium.make``.

Each id is one player of a game, the learner, against a uniform-random opponent inside
:class:`~sb3_difffp.fictitious_play.FPOpponentWrapper`: the first iteration of fictitious play, whose opponent
pool holds only its initial member ``pi_0``. Any single-agent tool then trains a best response to it::

    import gymnasium as gym
    import sb3_difffp.registration  # registers the ids (register_envs() is idempotent)

    env = gym.make("sb3_difffp/MPEAdversaryEgo-v0", N=2)

or ``python -m rl_zoo3.train --gym-packages sb3_difffp.envs.registration --env sb3_difffp/Saddle-v0 ...``
(``python -m sb3_difffp.zoo train`` registers them itself).

- ``sb3_difffp/HideAndSeek-v0``: hide and seek, learner ``player_0`` (the hider), one step;
- ``sb3_difffp/Saddle-v0``: the saddle game, learner ``player_0``, one step;
- ``sb3_difffp/MPEAdversaryEgo-v0``, ``sb3_difffp/MPEAdversaryAdversary-v0``: MPE-adversary, learner ``ego``
  (the ego team) or ``adversary``, 25 steps;
- ``sb3_difffp/RacingAttacker-v0``, ``sb3_difffp/RacingDefender-v0``: racing, learner ``attacker`` or
  ``defender``, 300 steps (``sb3_difffp.envs.racing_v0``, imported when the environment is built).

Keyword arguments of ``gymnasium.make`` (rl-zoo3's ``--env-kwargs``) go to the game's constructor. The games end
their episodes themselves; the registered ``max_episode_steps`` is their default horizon, so a longer game
(``max_cycles=50`` for MPE, ``max_steps=600`` for racing) also needs ``max_episode_steps=50`` (600), which
``gymnasium.make`` takes as its own argument (rl-zoo3: ``--env-kwargs max_cycles:50 max_episode_steps:50``).

The ids themselves, and their registration, are in :mod:`sb3_difffp.envs.registration`, with the string entry
point :func:`single_agent_env` of this module: the games' modules (and their optional dependencies, the ``games``
extra) are imported only when an environment is built, and subprocess vectorised environments rebuild them from
the spec.
"""

from typing import Any

from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.envs.games import GAMES
from sb3_difffp.envs.registration import ENV_IDS, NAMESPACE, EnvEntry, register_envs
from sb3_difffp.fictitious_play.wrapper import FPOpponentWrapper

__all__ = ["ENV_IDS", "NAMESPACE", "EnvEntry", "register_envs", "single_agent_env"]


def single_agent_env(
    game: str, learner: str, opponent: Any = "random", render_mode: str | None = None, **env_kwargs: Any
) -> FPOpponentWrapper:
    """
    The single-agent environment of ``learner`` in a two-player game, the other player played by ``opponent``.

    :param game: a name in :data:`~sb3_difffp.envs.games.GAMES`: ``"hide_and_seek"``, ``"saddle"``,
        ``"sum_game_2d"``, ``"mpe_adversary"`` or ``"racing"``
    :param learner: the learner's agent name in that game (e.g. ``"player_0"``, ``"ego"``, ``"attacker"``)
    :param opponent: ``"random"`` (uniform over the opponent's action box) or anything
        :class:`~sb3_difffp.fictitious_play.FPOpponentWrapper` takes: an SB3 model, a MixturePolicy, a
        CheckpointPool, any object with SB3's ``predict``
    :param render_mode: passed to the game (``gymnasium.make`` passes it); the one-shot games do not render
    :param env_kwargs: keyword arguments of the game's constructor
    :return: a Gymnasium environment with the learner's spaces, seeded through ``reset(seed=...)``
    """
    if game not in GAMES:
        raise ValueError(f"Unknown game {game!r}: choose one of {', '.join(map(repr, GAMES))}.")
    make, renders = GAMES[game].make, GAMES[game].renders
    if render_mode is not None:
        if not renders:
            raise ValueError(
                f"The {game!r} game does not render (render_mode={render_mode!r}): build it without a render_mode "
                "(with rl-zoo3's enjoy, pass --no-render)."
            )
        env_kwargs["render_mode"] = render_mode
    env = make(**env_kwargs)
    if isinstance(opponent, str):
        if opponent != "random":
            raise ValueError(f"Unknown opponent {opponent!r}: pass 'random' or an object with SB3's predict.")
        agents = list(env.possible_agents)
        opponent_agent = agents[1] if learner == agents[0] else agents[0]
        # The seed is only the policy's identity: the wrapper reseeds it from its own np_random at every call,
        # so the episodes depend only on reset(seed=...).
        opponent = UniformRandomPolicy(env.action_space(opponent_agent), seed=0)
    wrapper = FPOpponentWrapper(env, learner, opponent)
    # The wrapper's class metadata lists no render modes; this game's own are the ones that work through it.
    game_metadata = getattr(env, "metadata", {}) or {}
    wrapper.metadata = {
        **wrapper.metadata,
        "render_modes": list(game_metadata.get("render_modes", [])) if renders else [],
        **({"render_fps": game_metadata["render_fps"]} if "render_fps" in game_metadata else {}),
    }
    return wrapper
