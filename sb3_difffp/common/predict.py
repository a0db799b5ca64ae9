"""
Anything with SB3's ``predict``: the protocol, the observations it takes (one or a batch, arrays or dicts), and calls
of it under a seed that leave the global random streams as they were.
"""

import contextlib
import random
from collections.abc import Iterator
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import is_vectorized_observation

from sb3_difffp.common.validation import is_int

Observation = np.ndarray | dict[str, np.ndarray]


@runtime_checkable
class SupportsPredict(Protocol):
    """Anything with SB3's ``predict``: an algorithm, a policy, or a uniform-random policy."""

    def predict(
        self,
        observation: Observation,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]: ...


def is_vectorized(observation: Observation, observation_space: spaces.Space | None) -> bool:
    """
    Whether ``observation`` is a batch, by SB3's rule when the observation space is known.

    Without an observation space, an array with at least two dimensions (a dict: its first value) is a batch
    along its first axis and anything smaller is one observation: the rule for flat Box observations.
    """
    if observation_space is not None:
        return is_vectorized_observation(observation, observation_space)
    first = next(iter(observation.values())) if isinstance(observation, dict) else observation
    return np.ndim(first) >= 2


def n_rows(observation: Observation) -> int:
    first = next(iter(observation.values())) if isinstance(observation, dict) else observation
    return len(first)


def take_rows(observation: Observation, rows: np.ndarray) -> Observation:
    if isinstance(observation, dict):
        return {key: value[rows] for key, value in observation.items()}
    return observation[rows]


def add_batch_axis(observation: Observation) -> Observation:
    if isinstance(observation, dict):
        return {key: np.asarray(value)[np.newaxis] for key, value in observation.items()}
    return np.asarray(observation)[np.newaxis]


def as_observation(observation: Any) -> Observation:
    if isinstance(observation, dict):
        return {key: np.asarray(value) for key, value in observation.items()}
    if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
        raise ValueError(
            "predict() got a tuple (observation, info) instead of an observation: "
            "pass the observation of `obs, info = env.reset()`, not the tuple."
        )
    return np.asarray(observation)


def check_seed(seed: Any) -> int | None:
    if seed is not None and not is_int(seed, 0):
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}.")
    return None if seed is None else int(seed)


def fork_devices() -> list[int]:
    """The CUDA devices whose RNG state ``torch.random.fork_rng`` must save and restore."""
    # Only CUDA devices that are already in use have a state worth restoring; forking the others would start CUDA.
    return list(range(th.cuda.device_count())) if th.cuda.is_available() and th.cuda.is_initialized() else []


@contextlib.contextmanager
def global_rngs_preserved() -> Iterator[None]:
    """
    Restore Python's, numpy's and torch's global RNG states on exit: building a policy draws its initial weights
    from torch's RNG, and loading an opponent in the middle of an episode must not change the learner's streams.
    """
    python_state = random.getstate()
    numpy_state = np.random.get_state()
    try:
        with th.random.fork_rng(devices=fork_devices()):
            yield
    finally:
        random.setstate(python_state)
        np.random.set_state(numpy_state)


def seeded_predict(
    policy: SupportsPredict,
    observation: Observation,
    seed: int,
    deterministic: bool = False,
    state: Any = None,
    episode_start: np.ndarray | None = None,
) -> tuple[np.ndarray, Any]:
    """
    ``policy.predict`` with torch's RNG seeded to ``seed``, leaving torch's global RNG as it was.

    SB3 models (SAC, TD3, DiffusionQL sampling) draw their noise from torch's global generator, so an opponent
    that calls them plainly changes the learner's random stream and gives different actions on a replay:
    gymnasium's step-determinism check (run by SB3's ``check_env``) fails. Here the call runs inside
    ``torch.random.fork_rng`` after ``manual_seed(seed)``. A policy with its own generator (a ``reseed(seed)``
    method, such as :class:`~sb3_difffp.fictitious_play.mixture.UniformRandomPolicy`) is re-seeded with ``seed``
    instead, which changes only its own generator.

    :param policy: anything with SB3's ``predict``
    :param observation: its input
    :param seed: the seed of this call, in [0, 2**64)
    :param deterministic: passed to ``predict``
    :param state: passed to ``predict``
    :param episode_start: passed to ``predict``
    :return: what ``predict`` returns
    """
    reseed = getattr(policy, "reseed", None)
    if callable(reseed):
        reseed(seed)
    devices = fork_devices()
    with th.random.fork_rng(devices=devices):
        # th.manual_seed would also queue a seed for CUDA devices not yet started, which outlives the fork.
        th.default_generator.manual_seed(seed)
        for device in devices:
            th.cuda.default_generators[device].manual_seed(seed)
        return policy.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
