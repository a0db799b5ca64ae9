"""A one-step continuous bandit with two equal reward peaks: the smallest task a unimodal policy cannot represent."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class TwoPeakBandit(gym.Env):
    """
    One step per episode, a constant observation, and the reward
    ``r(a) = max(exp(-(a - c)^2 / (2 w^2)), exp(-(a + c)^2 / (2 w^2)))`` for a scalar action ``a`` in [-1, 1].

    Both peaks (at ``-c`` and ``+c``) are worth 1 and the valley between them is worth ``exp(-c^2 / (2 w^2))``,
    so the optimal policies are every mixture of the two peaks. A Gaussian policy must pick one peak or
    put its mean in the valley; a diffusion policy can keep both.

    :param peak: the peaks' distance ``c`` from 0 (default 0.6)
    :param width: the peaks' width ``w`` (default 0.25)
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, peak: float = 0.6, width: float = 0.25):
        if not 0 < peak < 1:
            raise ValueError(f"peak must lie in (0, 1) so both peaks are reachable actions, got {peak!r}.")
        if not width > 0:
            raise ValueError(f"width must be > 0, got {width!r}.")
        self.peak = float(peak)
        self.width = float(width)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._observation = np.zeros(1, dtype=np.float32)

    def reward(self, action: np.ndarray) -> np.ndarray:
        """The reward of each action (any shape), vectorised."""
        a = np.asarray(action, dtype=np.float64)
        return np.maximum(
            np.exp(-((a - self.peak) ** 2) / (2 * self.width**2)), np.exp(-((a + self.peak) ** 2) / (2 * self.width**2))
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return self._observation.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(1), -1.0, 1.0)
        return self._observation.copy(), float(self.reward(action)[0]), True, False, {}
