"""The uniform distribution over a Box action space as a policy: the initial member of every pool."""

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_difffp.common.predict import Observation, as_observation, check_seed, is_vectorized, n_rows
from sb3_difffp.common.validation import check_box


class UniformRandomPolicy:
    """
    The uniform distribution over a Box action space, with SB3's ``predict``: the initial member ``pi_0`` of both
    players' pools. An untrained network would be a different ``pi_0`` for every algorithm; this is
    the same for all of them, and it needs no file: a pool's manifest stores its seed and bounds.

    Actions come from the policy's own ``numpy.random.Generator``, started from ``seed``; :meth:`reseed` restarts
    it from another seed (a mixture does so before every call, see :func:`seeded_predict`) and leaves ``seed``, the
    policy's identity in a manifest, as it is. ``deterministic`` is ignored: the uniform distribution has no action
    that stands for it (its mean is a point it would almost never play), so it stays the uniform distribution also
    where the pools' members play their deterministic actions (``deterministic_members``), the mixed initial
    strategy of PSRO, and the start of the exact curves (``matrix_fictitious_play``). Where a learner trains against
    it, in the payoff table and in the exact NashConv it is the same distribution.

    :param action_space: a Box with finite bounds
    :param seed: seed of the generator (None: fresh entropy)
    :param observation_space: used only to tell a batch of observations from a single one (SB3's rule);
        without it an array of at least two dimensions is a batch
    """

    def __init__(self, action_space: spaces.Box, seed: int | None = None, observation_space: spaces.Space | None = None):
        self.action_space = check_box(action_space, "UniformRandomPolicy")
        self.observation_space = observation_space
        self.seed = check_seed(seed)
        self._rng = np.random.default_rng(self.seed)

    def reseed(self, seed: int | None) -> None:
        """Restart the generator from ``seed`` (None: fresh entropy)."""
        self._rng = np.random.default_rng(check_seed(seed))

    def sample(self, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """``n`` uniform actions, shape ``(n, *action_space.shape)``, from ``rng`` (default: the own generator)."""
        rng = self._rng if rng is None else rng
        low = self.action_space.low.astype(np.float64)
        high = self.action_space.high.astype(np.float64)
        return rng.uniform(low, high, size=(n, *self.action_space.shape)).astype(self.action_space.dtype)

    def predict(
        self,
        observation: Observation,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """
        One uniform action per observation; the observation's values and ``deterministic`` are ignored.

        :return: ``(actions, state)``: shape ``(n, *action_space.shape)`` for a batch of n observations, the
            action shape for a single one; ``state`` is passed through
        """
        observation = as_observation(observation)
        vectorized = is_vectorized(observation, self.observation_space)
        n = n_rows(observation) if vectorized else 1
        actions = self.sample(n)
        return (actions if vectorized else actions[0]), state

    def __repr__(self) -> str:
        return f"UniformRandomPolicy(low={self.action_space.low}, high={self.action_space.high}, seed={self.seed})"
