"""
What the two-player games on mpe2's worlds share (MPE-adversary, simple_tag): the action modes and their conversion
to mpe2's layout, the checks of their common arguments, and :class:`MPETwoPlayerEnv`, the PettingZoo-parallel plumbing
that maps each player to its mpe2 agents (spaces, reset, step, rendering), so that a game adds only its world, its
rewards and its outcome.
"""

import importlib
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_difffp.envs.common import BoxSpacesParallelEnv, StepResult, as_env_action

ACTION_MODES = ("xy", "raw")
RENDER_MODES = ("rgb_array",)

# mpe2's continuous action per agent: [no-op, left, right, down, up] in [0, 1]; the force is (right - left, up - down).
RAW_ACTION_DIM = 5

Verdict = tuple[dict[str, float], bool, bool, dict[str, dict[str, Any]]]
"""A game's verdict on a step: the players' rewards, whether the episode terminated, was truncated, and the infos."""

# An outcome seen from the other player's side.
OPPOSITE_OUTCOME = {"win": "loss", "loss": "win", "draw": "draw"}


def raw_actions(actions: np.ndarray) -> np.ndarray:
    """Force intents along x and y in [-1, 1], one row per agent, in mpe2's 5-value layout [no-op, -x, +x, -y, +y]."""
    x, y = actions[:, 0], actions[:, 1]
    zeros = np.zeros_like(x)
    return np.stack([zeros, np.maximum(-x, 0), np.maximum(x, 0), np.maximum(-y, 0), np.maximum(y, 0)], axis=1)


def mpe_metadata(name: str) -> dict[str, Any]:
    """A game's PettingZoo ``metadata``: its name, the render modes, mpe2's frame rate."""
    return {"name": name, "render_modes": list(RENDER_MODES), "render_fps": 10, "is_parallelizable": True}


def check_choice(name: str, value: Any, allowed: Sequence[str]) -> None:
    """Refuse ``value`` unless it is one of ``allowed``, naming the argument ``name`` and the choices."""
    if value not in allowed:
        raise ValueError(f"Unknown {name} {value!r}: choose one of {', '.join(map(repr, allowed))}.")


def check_render_mode(render_mode: Any) -> None:
    """Refuse a render mode other than None and those of :data:`RENDER_MODES`."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"Unknown render_mode {render_mode!r}: choose None or {', '.join(map(repr, RENDER_MODES))}.")


def import_scenario(owner: str, *modules: str) -> ModuleType:
    """
    The first of mpe2's environment modules ``modules`` that imports (older mpe2 releases name some by an older
    version), or an ImportError naming ``owner`` and the extra that installs mpe2 (an optional dependency).
    """
    error: ImportError | None = None
    for module in modules:
        try:
            # The package first, as ``from mpe2 import ...`` does: its own imports must succeed too.
            importlib.import_module("mpe2")
            return importlib.import_module(f"mpe2.{module}")
        except ImportError as failure:
            error = failure
    raise ImportError(f"{owner} needs mpe2: pip install 'sb3-difffp[games]'.") from error


class MPETwoPlayerEnv(BoxSpacesParallelEnv):
    """
    Two players on an mpe2 world (continuous actions), each player one or more of mpe2's agents.

    A player of one agent observes and acts as that agent. A team of ``n`` agents either shares one policy (a key of
    ``parameter_sharing``): it observes a Box of shape ``(n, d)`` and acts in one of shape ``(n, a)``, row i its i-th
    agent's; or it is one policy on the team's joint observation and action: the concatenations, ``(n d,)`` and
    ``(n a,)``. With ``action_mode="xy"`` an agent acts with 2 values in [-1, 1], the force along x and y; with
    ``"raw"``, with mpe2's 5 values in [0, 1] (``RAW_ACTION_DIM``). Actions outside the box are clipped.

    mpe2's own episode is one step longer than ``max_cycles``, so that the end of every episode is decided by the game:
    a subclass builds the mpe2 environment, passes it to this constructor, and implements ``_judge``.

    :param env: the mpe2 parallel environment, built with ``continuous_actions=True``
    :param players: each player's mpe2 agents, in order; the first player is ``possible_agents[0]``
    :param observation_dims: the size of one agent's observation, by player
    :param max_cycles: the steps of an episode (>= 1, checked by the subclass)
    :param action_mode: ``"xy"`` or ``"raw"`` (checked by the subclass)
    :param render_mode: ``None`` or ``"rgb_array"`` (checked by the subclass)
    :param parameter_sharing: the teams that share one policy, player -> its number of agents
    """

    def __init__(
        self,
        env: ParallelEnv,
        players: dict[str, list[str]],
        observation_dims: dict[str, int],
        max_cycles: int,
        action_mode: str,
        render_mode: str | None,
        parameter_sharing: dict[str, int],
    ):
        self.max_cycles = int(max_cycles)
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.parameter_sharing = parameter_sharing
        self._env = env
        self._scenario = env.unwrapped.scenario
        self._world = env.unwrapped.world
        self._mpe_agents = players
        self.possible_agents = list(players)
        self.agents: list[str] = []
        self._per_agent_action = 2 if action_mode == "xy" else RAW_ACTION_DIM
        low = -1.0 if action_mode == "xy" else 0.0
        # One space object per agent, returned as is by the space methods: PettingZoo requires the same object.
        self.observation_spaces = {
            player: spaces.Box(-np.inf, np.inf, shape=self._shape(player, observation_dims[player]), dtype=np.float32)
            for player in players
        }
        self.action_spaces = {
            player: spaces.Box(low, 1.0, shape=self._shape(player, self._per_agent_action), dtype=np.float32)
            for player in players
        }
        self._steps = 0

    def _shape(self, player: str, per_agent: int) -> tuple[int, ...]:
        """The shape of a player's observation or action, from one agent's size: rows for a sharing team, else flat."""
        n_agents = len(self._mpe_agents[player])
        return (n_agents, per_agent) if player in self.parameter_sharing else (n_agents * per_agent,)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        # mpe2 truncates at its own max_cycles: one step more than ours, so that the episode's end is decided here (set
        # at every reset, as PettingZoo's API test changes max_cycles on the environment).
        self._env.unwrapped.max_cycles = self.max_cycles + 1
        observations, _ = self._env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._new_episode()
        return self._observations(observations), {player: {} for player in self.possible_agents}

    def _new_episode(self) -> None:
        """Reset what the game counts over an episode (called by :meth:`reset`)."""

    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        if not self.agents:
            raise RuntimeError("The episode is over: call reset() before step().")
        if set(actions) != set(self.possible_agents):
            raise ValueError(f"step() needs one action for each of {self.possible_agents}, got actions for {sorted(actions)}.")
        mpe_actions: dict[str, np.ndarray] = {}
        for player, agents in self._mpe_agents.items():
            mpe_actions.update(zip(agents, self._raw(self._check_action(actions[player], player))))
        observations, mpe_rewards, _, _, _ = self._env.step(mpe_actions)
        self._steps += 1
        rewards, terminated, truncated, infos = self._judge(mpe_rewards)
        if terminated or truncated:
            self.agents = []
        return (
            self._observations(observations),
            rewards,
            dict.fromkeys(self.possible_agents, terminated),
            dict.fromkeys(self.possible_agents, truncated),
            infos,
        )

    def _judge(self, mpe_rewards: dict[str, float]) -> Verdict:
        """
        The game's verdict on the step just taken (``self._steps`` counts it): the players' rewards, whether the
        episode terminated, whether it was truncated, and the players' infos.

        :param mpe_rewards: mpe2's rewards of the step, by mpe2 agent
        """
        raise NotImplementedError

    def _team_reward(self, mpe_rewards: dict[str, float], player: str) -> float:
        """A player's reward from mpe2's: mpe2 gives every agent of a team the same reward, so the team counts it once."""
        return float(mpe_rewards[self._mpe_agents[player][0]])

    def _outcome_infos(self, outcome: str, reason: str, **extra: Any) -> dict[str, dict[str, Any]]:
        """The final infos: the first player's ``outcome``, the other's its opposite, both with ``reason`` and ``extra``."""
        first, second = self.possible_agents
        return {
            first: {"outcome": outcome, "reason": reason, **extra},
            second: {"outcome": OPPOSITE_OUTCOME[outcome], "reason": reason, **extra},
        }

    def _observations(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Each player's observation: its agents' mpe2 observations, in order, shaped to its space."""
        shaped = {}
        for player, agents in self._mpe_agents.items():
            rows = np.stack([observations[agent] for agent in agents]).astype(np.float32)
            shaped[player] = rows.reshape(self.observation_spaces[player].shape)
        return shaped

    def _check_action(self, action: Any, agent: str) -> np.ndarray:
        """A player's action, checked and clipped to its box, one row per mpe2 agent."""
        space = self.action_spaces[agent]
        size = int(np.prod(space.shape))
        expected = f"{size} values (action_mode={self.action_mode!r}, action space {space})"
        flat = as_env_action(action, agent, size, expected, space.low.reshape(-1), space.high.reshape(-1), dtype=np.float32)
        return flat.reshape(-1, self._per_agent_action)

    def _raw(self, actions: np.ndarray) -> np.ndarray:
        """Rows of agents' actions in mpe2's 5-value layout."""
        return actions if self.action_mode == "raw" else raw_actions(actions).astype(np.float32)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self._env.render()

    def close(self) -> None:
        self._env.close()
