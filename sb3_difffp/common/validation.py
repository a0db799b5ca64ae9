"""
The checks every argument of the package shares: what counts as a number and as an integer, a weight vector, a Box
with finite bounds.

Python and NumPy scalars both count (a value read from an array is a NumPy scalar); a bool never does, though
Python's ``bool`` is an ``int``: ``n_iterations=True`` is a mistake, not 1.
"""

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_difffp.common.io import quote

MAX_ITERATIONS = 10_000
"""
The most fictitious-play iterations of a run: far beyond any run's (each iteration trains a best response per player
and plays every new pair of members), so that a typo of many digits is refused rather than taken as a run of years.
The bounds below are chosen the same way: a value past one would fail inside numpy or torch (an allocation of
terabytes), or run for years.
"""


MAX_TIMESTEPS = 10**9
"""The most environment steps of one best response, or of a prefill (``br_timesteps``, ``random_prefill``)."""
MAX_EPISODES = 10**6
"""The most evaluation games per pair of members (``eval_episodes``)."""
MAX_ENVS = 1024
"""The most copies of the game one best response steps at once (``n_envs``)."""
MAX_BUFFER_SIZE = 10**8
"""The most transitions of a replay buffer (``buffer_size``): SB3 allocates them all when it builds the learner."""
MAX_BATCH_SIZE = 2**20
"""The most transitions of one gradient step's batch (``batch_size``)."""


BUILD_ERRORS = (TypeError, ValueError, AssertionError, KeyError, RuntimeError, MemoryError, OverflowError)
"""What building a learner or a policy from a sender's arguments may raise, short of a bug: each becomes one line that
names the arguments (a buffer of more memory than the machine has, a width past what an index holds)."""


class SettingError(ValueError):
    """A setting's value is refused: :attr:`name` (the setting) and :attr:`reason` (what is wrong, what is allowed)."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"{name} {reason}")
        self.name, self.reason = name, reason


Check = Callable[[str, Any], Any]
"""A setting's check: ``check(name, value)`` returns the value (an int for a numpy integer) or raises SettingError."""


def integer_setting(low: int, high: int) -> Check:
    """The check of an integer setting from ``low`` to ``high``."""

    def check(name: str, value: Any) -> int:
        if not is_int(value, low) or value > high:
            raise SettingError(name, f"must be an integer >= {low} and <= {high}, got {quote(value)}.")
        return int(value)

    return check


def steps_setting(optional: bool = False) -> Check:
    """A number of environment steps, or a function of the iteration (called, and checked, where it is used)."""

    def check(name: str, value: Any) -> Any:
        if (optional and value is None) or callable(value):
            return value
        if not is_int(value, 1) or value > MAX_TIMESTEPS:
            raise SettingError(
                name, f"must be an integer >= 1 and <= {MAX_TIMESTEPS} or a function of the iteration, got {quote(value)}."
            )
        return int(value)

    return check


def choice_setting(choices: tuple[str, ...]) -> Check:
    """The check of a setting that is one of ``choices``."""

    def check(name: str, value: Any) -> str:
        if not isinstance(value, str) or value not in choices:
            raise SettingError(name, f"is {quote(value)}: choose one of {', '.join(choices)}.")
        return value

    return check


def flag_setting(name: str, value: Any) -> bool:
    """The check of a setting that is true or false (not 1 or "yes")."""
    if not isinstance(value, bool):
        raise SettingError(name, f"must be true or false, got {quote(value)}.")
    return value


def kwargs_setting(name: str, value: Any) -> dict[str, Any]:
    """The check of a setting of keyword arguments: a dict, or None for none."""
    if value is not None and not isinstance(value, dict):
        raise SettingError(name, f"must be a dict of keyword arguments, got {quote(value)}.")
    return dict(value or {})


def is_number(value: Any) -> bool:
    """A real number (Python or NumPy), not a bool: what the numeric arguments accept."""
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)


def is_finite_number(value: Any) -> bool:
    """
    A finite real number (Python or NumPy), not a bool, within a float's range: what the games' numeric arguments
    accept. An integer beyond that range (``10**400``, which JSON and YAML read as an int) is not one: no float
    arithmetic can take it.
    """
    if not is_number(value):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # math.isfinite converts an int to a float first
        return False


def is_int(value: Any, minimum: int | None = None) -> bool:
    """An integer (Python or NumPy), not a bool, and at least ``minimum`` if given."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
        return False
    return minimum is None or value >= minimum


def is_count(value: Any) -> bool:
    """An integer >= 0 (Python or NumPy), not a bool: what the step-count arguments accept."""
    return is_int(value, 0)


def validate_weights(weights: Any, name: str = "weights") -> np.ndarray:
    """
    Check a vector of mixture weights and return it as a float64 array (not normalised).

    A weight vector is invalid only if an entry is negative, NaN or infinite, or if all entries are zero: a
    member of weight 0 is allowed, it is never drawn. This is what the FP update produces for the initial member
    once the first best response joins (``alpha_0 = 1``).

    :param weights: a one-dimensional sequence of numbers
    :param name: what the weights are, for the error message
    :return: the weights, as a new float64 array
    :raises ValueError: with the vector shown, if the weights are invalid
    """
    try:
        vector = np.array(weights, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a one-dimensional sequence of numbers, got {weights!r}.") from error
    if vector.ndim != 1 or vector.size == 0:
        raise ValueError(f"{name} must be a non-empty one-dimensional sequence of numbers, got {weights!r}.")
    if np.isnan(vector).any():
        problem = "contain NaN"
    elif np.isinf(vector).any():
        problem = "contain an infinite entry"
    elif (vector < 0).any():
        problem = "contain a negative entry"
    elif not (vector > 0).any():
        problem = "are all zero"
    else:
        return vector
    raise ValueError(
        f"Invalid {name} {np.array2string(vector, separator=', ')}: they {problem}. "
        "Weights must be finite and >= 0 with at least one > 0 (single zero entries are fine)."
    )


def is_bounded(space: spaces.Box) -> bool:
    """Whether every bound of a Box is finite."""
    return bool(np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)))


def check_box(action_space: Any, what: str) -> spaces.Box:
    """Refuse anything but a Box with finite bounds: a uniform distribution needs both."""
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"{what} needs a gymnasium.spaces.Box action space, got {action_space!r}.")
    if not is_bounded(action_space):
        raise ValueError(
            f"{what} needs a Box with finite bounds (it samples uniformly between them), "
            f"got low={action_space.low}, high={action_space.high}. "
            "Wrap the environment with gymnasium.wrappers.RescaleAction or ClipAction."
        )
    return action_space
