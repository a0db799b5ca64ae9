"""
Continuous one-shot two-player zero-sum games, with exact best responses on a fine action grid.

A one-shot game is the smallest setting in which fictitious play with learned best responses can be checked
against the truth: one step per episode, a constant observation, and a payoff ``u(a, b)`` to player_0 (player_1
gets ``-u(a, b)``). Because ``u`` is a known vectorised function, the best response to any sampled strategy and
the NashConv of any profile (Eq. 3 of the paper, summed over both players) come from a grid over the action box.
The grid game is a matrix game, :meth:`OneShotZeroSumGame.payoff_matrix`: its value and an equilibrium, and
fictitious play with exact best responses (the ideal curve that learned best responses are measured against),
come from :mod:`sb3_difffp.fictitious_play.matrix_games`.
"""

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_difffp.common.validation import is_int
from sb3_difffp.envs.common import BoxSpacesParallelEnv, StepResult, as_env_action, check_positive_int
from sb3_difffp.envs.grid_analysis import DEFAULT_GRID_SIZE, action_grid, as_distribution, check_grid_size, expected_payoffs

Payoff = Callable[[np.ndarray, np.ndarray], np.ndarray]

PLAYERS = ("player_0", "player_1")


class OneShotZeroSumGame(BoxSpacesParallelEnv):
    """
    A continuous two-player zero-sum game played once: player_0 picks ``a``, player_1 picks ``b``, both in
    ``[-1, 1]^d``, and player_0 receives ``u(a, b)``, player_1 ``-u(a, b)``.

    The environment is a PettingZoo ``ParallelEnv``: one step per episode (both players terminate, neither
    truncates, and ``agents`` empties), a constant observation of zeros, and actions clipped to ``[-1, 1]``.
    The game is deterministic: ``reset(seed=...)`` has nothing to seed.

    The exact analysis (:meth:`best_response_value`, :meth:`nash_conv`, :meth:`payoff_matrix`, ...) searches
    best responses over a grid of the action box: ``grid_size`` points in ``[-1, 1]`` per action dimension,
    for ``action_dim`` 1 or 2. A grid best response is a lower
    bound on the continuous one, short of it by the grid's resolution (on a smooth payoff, about
    ``|u''| h^2 / 8`` for grid spacing ``h``), so the NashConv of a profile that is not on the grid can come
    out slightly below 0.

    :param payoff: the payoff to player_0, vectorised over rows: ``payoff(a, b)`` with ``a`` and ``b`` of
        shape (n, action_dim) returns shape (n,). Checked on a small batch at construction.
    :param action_dim: the dimension ``d`` of each player's action (>= 1; the grid analysis needs 1 or 2)
    :param name: the game's name, in ``metadata["name"]``
    :param grid_size: grid points per action dimension for the exact analysis (>= 2); default 401 for
        ``action_dim`` 1 (spacing 0.005) and 41 for ``action_dim`` 2 (a 1681-point grid)
    """

    zero_sum = True  # the players' rewards sum to 0: one number per pair of the payoff table, Eq. 3 as it stands

    def __init__(self, payoff: Payoff, action_dim: int = 1, name: str = "one_shot_zero_sum", grid_size: int | None = None):
        check_positive_int("action_dim", action_dim)
        check_grid_size(grid_size)
        if not callable(payoff):
            raise TypeError(f"payoff must be a callable payoff(a, b) -> reward of player_0, got {type(payoff).__name__}.")
        self.payoff = payoff
        self.action_dim = int(action_dim)
        self.grid_size = int(grid_size) if grid_size is not None else DEFAULT_GRID_SIZE.get(self.action_dim)
        self._check_payoff()

        self.metadata = {"name": name, "render_modes": []}
        self.render_mode = None
        self.possible_agents = list(PLAYERS)
        self.agents: list[str] = []
        # One space object per agent, returned as is by the space methods: PettingZoo requires the same object,
        # so that seeding a space sticks.
        self.observation_spaces = {agent: spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32) for agent in PLAYERS}
        self.action_spaces = {agent: spaces.Box(-1.0, 1.0, shape=(self.action_dim,), dtype=np.float32) for agent in PLAYERS}

        self._grid: np.ndarray | None = None
        self._payoff_matrix: np.ndarray | None = None

    def _check_payoff(self) -> None:
        # Three distinct rows, so that a payoff which reduces over the batch (returns a scalar) or over the action
        # dimension in the wrong axis is caught here rather than deep inside an analysis.
        n = 3
        a = np.tile(np.linspace(-1.0, 1.0, n)[:, None], (1, self.action_dim))
        b = a[::-1].copy()
        try:
            values = np.asarray(self.payoff(a, b), dtype=np.float64)
        except Exception as error:
            raise TypeError(
                f"payoff(a, b) failed on a batch with a and b of shape ({n}, {self.action_dim}): it must be vectorised "
                f"over rows and return one reward of player_0 per row, e.g. lambda a, b: (a * b).sum(axis=1)."
            ) from error
        if values.shape != (n,):
            raise ValueError(
                f"payoff(a, b) must return shape (n,), one reward of player_0 per row: with a and b of shape "
                f"({n}, {self.action_dim}) it returned shape {values.shape}. Reduce over the action dimension, "
                f"e.g. lambda a, b: (a * b).sum(axis=1)."
            )
        if not np.all(np.isfinite(values)):
            raise ValueError(f"payoff(a, b) must be finite on [-1, 1]^{self.action_dim}, got {values} on a test batch.")

    # ------------------------------------------------------------------------------------------------------------
    # The PettingZoo ParallelEnv

    def _observations(self) -> dict[str, np.ndarray]:
        return {agent: np.zeros(1, dtype=np.float32) for agent in PLAYERS}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in PLAYERS}

    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        if not self.agents:
            raise RuntimeError("The episode is over (a one-shot game lasts one step): call reset() before step().")
        if set(actions) != set(PLAYERS):
            raise ValueError(f"step() needs one action for each of {list(PLAYERS)}, got actions for {sorted(actions)}.")
        expected = f"{self.action_dim} value(s) (action space shape ({self.action_dim},))"
        a, b = (as_env_action(actions[agent], agent, self.action_dim, expected) for agent in PLAYERS)
        u = float(np.asarray(self.payoff(a[None], b[None]), dtype=np.float64).reshape(-1)[0])
        # Zero-sum: player_1's reward is the negated payoff to player_0.
        rewards = {"player_0": u, "player_1": -u}
        self.agents = []
        return (
            self._observations(),
            rewards,
            dict.fromkeys(PLAYERS, True),
            dict.fromkeys(PLAYERS, False),
            {agent: {} for agent in PLAYERS},
        )

    # ------------------------------------------------------------------------------------------------------------
    # Exact analysis on the grid

    def grid(self) -> np.ndarray:
        """
        The grid of candidate actions, shape (G, d): ``grid_size`` evenly spaced points of ``[-1, 1]`` for
        ``d = 1``, their product (coordinate 0 varying slowest) for ``d = 2``. Read-only, cached.
        """
        if self._grid is None:
            self._grid = action_grid(self.grid_size, self.action_dim)
        return self._grid

    def payoff_matrix(self) -> np.ndarray:
        """The payoff to player_0 on the grid, ``M[i, j] = u(grid[i], grid[j])``, shape (G, G). Read-only, cached."""
        if self._payoff_matrix is None:
            grid = self.grid()
            matrix = expected_payoffs(self.payoff, [grid, grid], [None, None])
            matrix.setflags(write=False)
            self._payoff_matrix = matrix
        return self._payoff_matrix

    def best_response_value(
        self, player: str | int, opponent_actions: np.ndarray, opponent_weights: np.ndarray | None = None
    ) -> float:
        """
        The best expected payoff ``player`` can get on the grid against the empirical distribution of the opponent's
        actions: ``max_a E_b u(a, b)`` for player_0 and ``max_b E_a [-u(a, b)]`` for player_1, i.e.
        ``f_i(BR_i, pi^-i)`` of Eq. 3.

        :param player: "player_0" or "player_1" (or 0 or 1)
        :param opponent_actions: the opponent's action samples, shape (n, d) (or (n,) when d = 1), clipped to
            [-1, 1] as the environment does
        :param opponent_weights: non-negative weights of the samples, shape (n,), normalised to sum to 1
            (default: uniform)
        """
        return float(self._best_response(player, opponent_actions, opponent_weights)[1])

    def best_response(
        self, player: str | int, opponent_actions: np.ndarray, opponent_weights: np.ndarray | None = None
    ) -> np.ndarray:
        """
        A grid best response of ``player`` to the opponent's sampled strategy, shape (d,); the arguments are those
        of :meth:`best_response_value`. Ties go to the first grid point.
        """
        return self._best_response(player, opponent_actions, opponent_weights)[0]

    def _best_response(
        self,
        player: str | int,
        opponent_actions: np.ndarray,
        opponent_weights: np.ndarray | None,
        what: str = "opponent_actions",
    ) -> tuple[np.ndarray, float]:
        index = self._player_index(player)
        grid = self.grid()
        opponent, weights = self._as_distribution(opponent_actions, opponent_weights, what)
        if index == 0:
            values = self._expected_payoffs_of_rows(grid, opponent, weights)
        else:
            # player_1 maximises -u, so it minimises player_0's expected payoff.
            values = -self._expected_payoffs_of_columns(opponent, weights, grid)
        best = int(np.argmax(values))
        return grid[best].copy(), float(values[best])

    def expected_payoff(
        self,
        actions_0: np.ndarray,
        actions_1: np.ndarray,
        weights_0: np.ndarray | None = None,
        weights_1: np.ndarray | None = None,
    ) -> float:
        """
        The expected payoff to player_0, ``E u(a, b)`` with ``a`` and ``b`` drawn independently from the two
        players' empirical distributions (``f_0(pi^0, pi^1)``; player_1's is its negative). Arguments as in
        :meth:`nash_conv`.
        """
        a, w_a = self._as_distribution(actions_0, weights_0, "actions_0")
        b, w_b = self._as_distribution(actions_1, weights_1, "actions_1")
        return float(w_a @ self._expected_payoffs_of_rows(a, b, w_b))

    def nash_conv(
        self,
        actions_0: np.ndarray,
        actions_1: np.ndarray,
        weights_0: np.ndarray | None = None,
        weights_1: np.ndarray | None = None,
    ) -> float:
        """
        The NashConv of the profile of the two empirical distributions:
        ``max_a E_{b~pi_1} u(a, b) - min_b E_{a~pi_0} u(a, b)``, best responses searched over the grid.

        This is the total exploitability ``eps = eps_0 + eps_1`` of Eq. 3, with
        ``eps_i = f_i(BR_i, pi^-i) - f_i(pi^i, pi^-i)``: in a zero-sum game ``f_0(pi) + f_1(pi) = 0``, so the
        ``f_i(pi)`` terms cancel. OpenSpiel's ``nash_conv`` is this sum; its ``exploitability`` is NashConv / 2.

        :param actions_0: player_0's action samples, shape (n_0, d) (or (n_0,) when d = 1)
        :param actions_1: player_1's action samples, shape (n_1, d) (or (n_1,) when d = 1)
        :param weights_0: non-negative weights of player_0's samples, normalised (default: uniform)
        :param weights_1: non-negative weights of player_1's samples, normalised (default: uniform)
        """
        value_0 = self._best_response(0, actions_1, weights_1, "actions_1")[1]
        value_1 = self._best_response(1, actions_0, weights_0, "actions_0")[1]
        return value_0 + value_1

    # ------------------------------------------------------------------------------------------------------------
    # Helpers

    def _player_index(self, player: str | int) -> int:
        if isinstance(player, str) and player in PLAYERS:
            return PLAYERS.index(player)
        if is_int(player) and player in (0, 1):
            return int(player)
        raise ValueError(f"player must be 'player_0' or 'player_1' (or 0 or 1), got {player!r}.")

    def _as_distribution(self, actions: Any, weights: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
        """Clipped action samples (n, d) and their normalised weights (n,), repeated rows merged."""
        return as_distribution(actions, weights, self.action_dim, what)

    def _expected_payoffs_of_rows(self, a: np.ndarray, b: np.ndarray, w_b: np.ndarray) -> np.ndarray:
        """``E_{b~w_b} u(a_i, b)`` for each row ``a_i``, shape (len(a),)."""
        return expected_payoffs(self.payoff, [a, b], [None, w_b])

    def _expected_payoffs_of_columns(self, a: np.ndarray, w_a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``E_{a~w_a} u(a, b_j)`` for each row ``b_j``, shape (len(b),)."""
        return expected_payoffs(self.payoff, [a, b], [w_a, None])


# ----------------------------------------------------------------------------------------------------------------
# Shipped games


def _saddle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return -((a - 0.3) ** 2) + (b + 0.2) ** 2 + a * b


def saddle_game(grid_size: int | None = None) -> OneShotZeroSumGame:
    """
    The saddle game, ``u(a, b) = -(a - 0.3)^2 + (b + 0.2)^2 + a b`` on ``[-1, 1]``: strictly concave in player_0's
    ``a``, strictly convex in player_1's ``b``, so its equilibrium is unique and pure.

    Equilibrium: the stationary point, ``-2 (a - 0.3) + b = 0`` and ``2 (b + 0.2) + a = 0``, i.e.
    ``(a, b) = (0.16, -0.28)``. Value: ``-0.0196 + 0.0064 - 0.0448 = -0.058``.

    :param grid_size: grid points for the exact analysis (default 401)
    """
    return OneShotZeroSumGame(lambda a, b: _saddle(a[:, 0], b[:, 0]), action_dim=1, name="saddle_game", grid_size=grid_size)


def hide_and_seek(grid_size: int | None = None) -> OneShotZeroSumGame:
    """
    Hide and seek, ``u(a, b) = |a - b|`` on ``[-1, 1]``: player_0 hides (wants distance), player_1 seeks.

    Equilibrium: the hider puts mass 1/2 on each end, -1 and +1, which earns ``(1 - b) / 2 + (1 + b) / 2 = 1``
    against any ``b``; the seeker's pure ``b = 0`` holds every hiding place to ``|a| <= 1``. Value: 1. The hider's
    strategy is the unique equilibrium one; the seeker's is not: every seeker strategy with mean 0 is one. A unimodal
    policy cannot represent the hider's equilibrium.

    :param grid_size: grid points for the exact analysis (default 401)
    """
    return OneShotZeroSumGame(lambda a, b: np.abs(a[:, 0] - b[:, 0]), action_dim=1, name="hide_and_seek", grid_size=grid_size)


def sum_game_2d(grid_size: int | None = None) -> OneShotZeroSumGame:
    """
    A 2-D game, the sum of two independent 1-D games: the saddle game (:func:`saddle_game`) on coordinate 0 and
    hide and seek (:func:`hide_and_seek`) on coordinate 1,
    ``u(a, b) = -(a_0 - 0.3)^2 + (b_0 + 0.2)^2 + a_0 b_0 + |a_1 - b_1|``.

    The payoff is additive, so only each player's marginals matter and the product of the 1-D equilibria is one.
    Equilibrium: player_0 plays ``(0.16, -1)`` and ``(0.16, +1)`` with probability 1/2 each, player_1 plays
    ``(-0.28, 0)`` (or any ``(-0.28, b_1)`` distribution with mean ``b_1`` of 0). Value: ``-0.058 + 1 = 0.942``.
    On the default 41 x 41 grid (spacing 0.05, which misses 0.16 and -0.28) the grid game's value is 0.9425.

    :param grid_size: grid points per dimension for the exact analysis (default 41, a 1681-point grid)
    """

    def payoff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _saddle(a[:, 0], b[:, 0]) + np.abs(a[:, 1] - b[:, 1])

    return OneShotZeroSumGame(payoff, action_dim=2, name="sum_game_2d", grid_size=grid_size)
