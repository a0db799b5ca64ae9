"""
What the package's environments share: their PettingZoo base (the spaces per agent), the type of a parallel step,
the action check, and the argument checks of their constructors.
"""

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_difffp.common.validation import is_int

StepResult = tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]
"""What a PettingZoo ``ParallelEnv.step`` returns: observations, rewards, terminations, truncations and infos by agent."""


class BoxSpacesParallelEnv(ParallelEnv):
    """
    A PettingZoo ``ParallelEnv`` whose spaces are fixed at construction, in ``observation_spaces`` and
    ``action_spaces`` (agent -> ``Box``): the per-agent accessors read them (PettingZoo's own defaults do too, but warn
    that an environment should define them).
    """

    observation_spaces: dict[str, spaces.Box]
    action_spaces: dict[str, spaces.Box]

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]


def check_positive_int(name: str, value: Any, at_most: int | None = None) -> None:
    """Refuse ``value`` unless it is an integer >= 1 (not a bool) and at most ``at_most``, naming the argument ``name``."""
    if not is_int(value, 1) or (at_most is not None and value > at_most):
        bound = "" if at_most is None else f" and <= {at_most}"
        raise ValueError(f"{name} must be an integer >= 1{bound}, got {value!r}.")


def as_env_action(
    action: Any,
    agent: str,
    size: int,
    expected: str,
    low: float | np.ndarray = -1.0,
    high: float | np.ndarray = 1.0,
    dtype: type = np.float64,
) -> np.ndarray:
    """
    One agent's action as the environment applies it: a flat array of ``size`` finite values clipped to the action
    box. Actions outside the box are clipped rather than refused, as SB3's learners clip their own; a wrong size or a
    non-finite value is a bug in the caller, and is refused with the agent's name.

    :param action: the action, any shape holding ``size`` values
    :param agent: the agent's name, for the error messages
    :param size: the number of values the action must hold
    :param expected: what the action must hold, in words, for the error message: "must hold {expected}, got shape ..."
    :param low: the action box's lower bound (a number, or one per value)
    :param high: the action box's upper bound (a number, or one per value)
    :param dtype: the dtype the action is converted to
    """
    action = np.asarray(action, dtype=dtype)
    if action.size != size:
        raise ValueError(f"{agent}'s action must hold {expected}, got shape {action.shape}.")
    if not np.all(np.isfinite(action)):
        raise ValueError(f"{agent}'s action must be finite, got {action}.")
    return np.clip(action.reshape(size), low, high)
