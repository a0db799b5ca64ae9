"""
Players whose agents share one policy: a team of K agents that acts from each agent's own observation, with one
set of parameters (parameter sharing, SuperSuit's way), inside the two-player protocol.

A game declares such a player in its ``parameter_sharing`` attribute, ``{player: K}``: that player's observation
space is a Box of shape ``(K, *d)``, one row per agent, and its action space a Box of shape ``(K, *a)``, row i acting
for agent i. Fictitious play then learns, stores and plays ONE policy of the rows' spaces (:func:`policy_spaces`):

- as a learner, each agent is a slot of the learner's vectorised environment (:class:`SharedPolicyVecEnv`): a game
  copy gives K transitions per step, each with the team's reward. A best response's ``br_timesteps`` (and
  ``random_prefill``) still count game steps, as for the other player: its learner takes K times as many transitions
  (SB3's own counters, ``learning_starts`` and ``train_freq``, count transitions);
- as an opponent or in an evaluation, the policy acts for the K rows of the player's observation in one batch, all
  K rows with the member of the episode (one member per team).

A player the attribute does not name is one agent, its spaces as they are (``shared_slots`` None).
"""

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


def _sharing(env: ParallelEnv) -> Any:
    return getattr(getattr(env, "unwrapped", env), "parameter_sharing", None) or {}


def shared_slots(env: ParallelEnv, agent: str) -> int | None:
    """The number of agents that ``agent``'s one policy acts for, or None for a player that is one agent."""
    sharing = _sharing(env)
    return int(sharing[agent]) if isinstance(sharing, dict) and agent in sharing else None


def check_parameter_sharing(env: ParallelEnv) -> None:
    """Refuse a ``parameter_sharing`` declaration that names no player of the game, or whose spaces have no rows."""
    sharing = _sharing(env)
    if not isinstance(sharing, dict):
        raise ValueError(f"The game's parameter_sharing must be a dict {{player: number of agents}}, got {sharing!r}.")
    for agent, slots in sharing.items():
        if agent not in env.possible_agents or not isinstance(slots, int) or isinstance(slots, bool) or slots < 1:
            raise ValueError(
                f"The game's parameter_sharing {sharing!r} must map players of {list(env.possible_agents)} to a number "
                "of agents >= 1."
            )
        for kind, space in (("observation", env.observation_space(agent)), ("action", env.action_space(agent))):
            if len(space.shape) < 2 or space.shape[0] != slots:
                raise ValueError(
                    f"Player {agent!r} shares one policy among {slots} agents, so its {kind} space needs one row per "
                    f"agent, shape ({slots}, ...), got {space.shape}."
                )


def row_space(space: spaces.Box) -> spaces.Box:
    """One row of a stacked Box: the space of one agent of a team."""
    return spaces.Box(space.low[0], space.high[0], dtype=space.dtype)  # type: ignore[arg-type]


def policy_spaces(env: ParallelEnv, agent: str) -> tuple[spaces.Box, spaces.Box]:
    """The observation and action spaces of ``agent``'s policy: one agent's rows where the team shares it."""
    observation_space, action_space = env.observation_space(agent), env.action_space(agent)
    if shared_slots(env, agent) is None:
        return observation_space, action_space  # type: ignore[return-value]
    return row_space(observation_space), row_space(action_space)  # type: ignore[arg-type]


def rows_per_observation(slots: int | None) -> int:
    """How many rows of its policy's batch one observation of the player makes: K for a team, 1 for one agent."""
    return 1 if slots is None else slots


def as_rows(observations: np.ndarray, slots: int | None) -> np.ndarray:
    """
    A batch of a player's observations, shape (n, *shape), as the batch its policy acts on: (n K, *d) for a team of
    K agents sharing it, unchanged for one agent.
    """
    return observations if slots is None else observations.reshape(len(observations) * slots, *observations.shape[2:])


def from_rows(actions: np.ndarray, n: int, slots: int | None) -> np.ndarray:
    """The policy's actions for :func:`as_rows`'s batch, back as one action of the player per observation."""
    return actions if slots is None else np.asarray(actions).reshape(n, slots, *np.shape(actions)[1:])


class SharedPolicyVecEnv(VecEnvWrapper):
    """
    The learner's view of n game copies whose learner player is a team of K agents sharing one policy: a vectorised
    environment of n K slots, slot ``i K + k`` being agent k of copy i. Every slot of a copy gets the team's reward,
    is done when the copy is, and keeps its own row of the terminal observation; Monitor's episode record is the team's.

    :param venv: n copies of the game for the learner, observations of shape (n, K, *d), actions (n, K, *a)
    :param slots: K, the agents of the learner's team
    """

    def __init__(self, venv: VecEnv, slots: int):
        self.slots = int(slots)
        super().__init__(venv, row_space(venv.observation_space), row_space(venv.action_space))  # type: ignore[arg-type]
        # One slot per agent: the wrapper is K times as wide as the copies it steps.
        VecEnv.__init__(self, venv.num_envs * self.slots, self.observation_space, self.action_space)

    def _games(self, indices: Any) -> list[int]:
        return sorted({i // self.slots for i in self._get_indices(indices)})

    def reset(self) -> np.ndarray:
        observations = self.venv.reset()
        self.reset_infos = [dict(info) for info in self.venv.reset_infos for _ in range(self.slots)]
        return self._slots(observations)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        self.venv.step_async(actions.reshape(self.venv.num_envs, self.slots, *actions.shape[1:]))

    def step_wait(self) -> Any:
        observations, rewards, dones, infos = self.venv.step_wait()
        slot_infos = []
        for info in infos:
            for k in range(self.slots):
                slot_info = dict(info)
                if "terminal_observation" in info:
                    slot_info["terminal_observation"] = info["terminal_observation"][k]
                slot_infos.append(slot_info)
        return self._slots(observations), np.repeat(rewards, self.slots), np.repeat(dones, self.slots), slot_infos

    def _slots(self, observations: np.ndarray) -> np.ndarray:
        return observations.reshape(self.num_envs, *observations.shape[2:])

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        values = self.venv.get_attr(attr_name, range(self.venv.num_envs))
        return [values[i // self.slots] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        self.venv.set_attr(attr_name, value, self._games(indices))

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        games = self._games(indices)
        results = dict(zip(games, self.venv.env_method(method_name, *method_args, indices=games, **method_kwargs)))
        return [results[i // self.slots] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        wrapped = self.venv.env_is_wrapped(wrapper_class, range(self.venv.num_envs))
        return [wrapped[i // self.slots] for i in self._get_indices(indices)]
