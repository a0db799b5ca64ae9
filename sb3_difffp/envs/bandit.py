"""A one-step continuous bandit with two equal reward peaks: the smallest task a unimodal policy cannot represent."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# Layouts of the two peaks that the benchmarks and tests use: equal and apart, narrow, one near a bound, and one
# both narrower and in the smaller basin (the valley's lowest point at -0.26: 37% of uniform actions start there).
TWO_PEAK_LAYOUTS: dict[str, dict[str, Any]] = {
    "symmetric": dict(peaks=(-0.6, 0.6), widths=0.25),
    "narrow": dict(peaks=(-0.5, 0.5), widths=0.15),
    "uneven": dict(peaks=(-0.7, 0.4), widths=(0.2, 0.3)),
    "near_bound": dict(peaks=(-0.85, 0.3), widths=0.2),
}


class TwoPeakBandit(gym.Env):
    """
    One step per episode, a constant observation, and the reward
    ``r(a) = max_i exp(-(a - c_i)^2 / (2 w_i^2))`` for a scalar action ``a`` in [-1, 1], with two peaks
    ``c_0 < c_1`` of widths ``w_0, w_1``.

    Both peaks are worth 1, so the optimal policies are every mixture of the two. A Gaussian policy must
    pick one peak or put its mean between them; a diffusion policy can keep both. Peaks placed or shaped
    unevenly (one near a bound, one narrow) test that a learner keeps a mode that is harder to find.

    :param peaks: the two peaks' positions, in (-1, 1) (default: -0.6 and 0.6)
    :param widths: the peaks' widths ``w_i``, one number for both or one per peak (default 0.25)
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, peaks: tuple[float, float] = (-0.6, 0.6), widths: float | tuple[float, float] = 0.25):
        peaks_array = np.asarray(peaks, dtype=np.float64)
        widths_array = np.broadcast_to(np.asarray(widths, dtype=np.float64), (2,)).copy()
        if peaks_array.shape != (2,) or not np.all(np.abs(peaks_array) < 1) or not peaks_array[0] < peaks_array[1]:
            raise ValueError(f"peaks must be two increasing positions in (-1, 1) (reachable actions), got {peaks!r}.")
        if not np.all(widths_array > 0):
            raise ValueError(f"widths must be > 0 (one number, or one per peak), got {widths!r}.")
        self.peaks = peaks_array
        self.widths = widths_array
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._observation = np.zeros(1, dtype=np.float32)

    def reward(self, action: np.ndarray) -> np.ndarray:
        """The reward of each action (any shape), vectorised."""
        a = np.asarray(action, dtype=np.float64)[..., None]
        return np.exp(-((a - self.peaks) ** 2) / (2 * self.widths**2)).max(axis=-1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return self._observation.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(1), -1.0, 1.0)
        return self._observation.copy(), float(self.reward(action)[0]), True, False, {}
