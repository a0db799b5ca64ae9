"""
Continuous one-shot general-sum games of ``n >= 2`` players, with exact best responses on a fine action grid.

The general-sum counterpart of :mod:`sb3_difffp.envs.one_shot`: one step per episode, a constant observation, and one
known vectorised payoff per player, ``u_i(x_0, ..., x_{n-1})``. Best responses are searched on a grid of the action
box, so the NashConv of a product profile of sampled actions (Eq. 3 of the paper generalised to ``n`` general-sum
players: ``sum_i [max_{x_i} u_i(x_i, pi^-i) - u_i(pi)]``) and the CCE gap of a joint distribution of sampled profiles
are exact up to the grid's resolution. The grid game is the payoff tensor of
:mod:`sb3_difffp.fictitious_play.meta_games`' convention, shape ``(n, G, ..., G)``, which that module's ``nash_conv``
and ``cce_gap`` take. Shipped games: :mod:`sb3_difffp.envs.general_sum_games`.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_difffp.common.validation import is_int
from sb3_difffp.envs.common import BoxSpacesParallelEnv, StepResult, as_env_action, check_positive_int
from sb3_difffp.envs.grid_analysis import DEFAULT_GRID_SIZE, Payoffs, action_grid, as_distribution, check_grid_size
from sb3_difffp.envs.grid_analysis import expected_payoffs as contract

MAX_TENSOR_ENTRIES = 1 << 24
"""The most entries :meth:`OneShotGeneralSumGame.payoff_tensor` builds (``n G^n``: 128 MiB of floats)."""

MAX_PAYOFF_EVALUATIONS = 1 << 30
"""The most payoff evaluations one analysis may take (a best response costs ``G prod_{j != i} S_j``)."""

Distribution = tuple[np.ndarray, np.ndarray]
"""One player's distinct actions (S, d) and their normalised weights (S,)."""


class OneShotGeneralSumGame(BoxSpacesParallelEnv):
    """
    A continuous general-sum game of ``n`` players played once: each player ``i`` picks ``x_i`` in ``[-1, 1]^d`` and
    receives ``u_i(x_0, ..., x_{n-1})``.

    The environment is a PettingZoo ``ParallelEnv`` with players ``player_0``, ..., ``player_{n-1}``: one step per
    episode, a constant observation of zeros, actions clipped to ``[-1, 1]``; deterministic. The exact analysis
    searches best responses on a grid of ``grid_size`` points per action dimension (``action_dim`` 1 or 2), a lower
    bound on the continuous best response short of it by the grid's resolution, so that a player's term of the
    NashConv of a profile off the grid can come out slightly below 0.

    Expectations over the others are contracted one player at a time
    (:func:`~sb3_difffp.envs.grid_analysis.expected_payoffs`): player ``i``'s best response to others holding ``S_j``
    distinct actions each costs ``G prod_{j != i} S_j`` payoff evaluations in bounded memory (``G`` grid points),
    refused beyond :data:`MAX_PAYOFF_EVALUATIONS`. Repeated samples are merged first, so a mixture of deterministic
    members costs its number of members.

    :param payoffs: one payoff per player, ``payoffs[i](x_0, ..., x_{n-1})`` with each ``x_j`` of shape (m, d)
        returning player ``i``'s rewards, shape (m,); at least two. Checked on a small batch at construction.
    :param action_dim: the dimension ``d`` of each player's action (>= 1; the grid analysis needs 1 or 2)
    :param name: the game's name, in ``metadata["name"]``
    :param grid_size: grid points per action dimension (>= 2); default 401 for ``action_dim`` 1, 41 for 2
    """

    zero_sum = False  # the rewards need not sum to a constant: the payoff table keeps both players' returns

    def __init__(
        self,
        payoffs: Sequence[Payoffs],
        action_dim: int = 1,
        name: str = "one_shot_general_sum",
        grid_size: int | None = None,
    ):
        check_positive_int("action_dim", action_dim)
        check_grid_size(grid_size)
        if isinstance(payoffs, (str, bytes)) or not isinstance(payoffs, Sequence) or len(payoffs) < 2:
            raise ValueError(
                f"payoffs must be a sequence of one payoff function per player, at least 2 (n_players >= 2), got {payoffs!r}."
            )
        for i, payoff in enumerate(payoffs):
            if not callable(payoff):
                raise TypeError(f"payoffs[{i}] must be a callable payoff(x_0, ..., x_n-1) -> rewards of player_{i}.")
        self.payoffs = list(payoffs)
        self.n_players = len(self.payoffs)
        self.action_dim = int(action_dim)
        self.grid_size = int(grid_size) if grid_size is not None else DEFAULT_GRID_SIZE.get(self.action_dim)
        self._check_payoffs()

        self.metadata = {"name": name, "render_modes": []}
        self.render_mode = None
        self.possible_agents = [f"player_{i}" for i in range(self.n_players)]
        self.agents: list[str] = []
        # One space object per agent, returned as is: PettingZoo requires the same object, so that seeding sticks.
        agents = self.possible_agents
        self.observation_spaces = {agent: spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32) for agent in agents}
        self.action_spaces = {agent: spaces.Box(-1.0, 1.0, shape=(self.action_dim,), dtype=np.float32) for agent in agents}
        self._grid: np.ndarray | None = None
        self._payoff_tensor: np.ndarray | None = None

    def _check_payoffs(self) -> None:
        # Three distinct rows per player (each player's rotated), so that a payoff that reduces over the batch or over
        # the wrong axis is caught here rather than deep inside an analysis.
        m, d, n = 3, self.action_dim, self.n_players
        rows = np.linspace(-1.0, 1.0, m)
        batch = [np.tile(np.roll(rows, j)[:, None], (1, d)) for j in range(n)]
        for i, payoff in enumerate(self.payoffs):
            try:
                values = np.asarray(payoff(*batch), dtype=np.float64)
            except Exception as error:
                raise TypeError(
                    f"payoffs[{i}](x_0, ..., x_{n - 1}) failed on a batch of {n} arrays of shape ({m}, {d}): it must be "
                    f"vectorised over rows and return one reward of player_{i} per row, e.g. lambda *x: x[{i}].sum(axis=1)."
                ) from error
            if values.shape != (m,):
                raise ValueError(
                    f"payoffs[{i}] must return shape (m,), one reward of player_{i} per row: with {n} arrays of shape "
                    f"({m}, {d}) it returned shape {values.shape}. Reduce over the action dimension."
                )
            if not np.all(np.isfinite(values)):
                raise ValueError(f"payoffs[{i}] must be finite on [-1, 1]^{d}, got {values} on a test batch.")

    def _payoff(self, player: int) -> Payoffs:
        """Player ``player``'s payoff as float64, refusing a NaN or infinite reward wherever one comes out."""
        payoff = self.payoffs[player]

        def checked(*actions: np.ndarray) -> np.ndarray:
            values = np.asarray(payoff(*actions), dtype=np.float64)
            if not np.all(np.isfinite(values)):
                bad = int(np.argmin(np.isfinite(values)))
                profile = [actions[j][bad].tolist() for j in range(self.n_players)]
                raise ValueError(f"payoffs[{player}] returned {values[bad]} at actions {profile}: payoffs must be finite.")
            return values

        return checked

    # ------------------------------------------------------------------------------------------------------------
    # The PettingZoo ParallelEnv

    def _observations(self) -> dict[str, np.ndarray]:
        return {agent: np.zeros(1, dtype=np.float32) for agent in self.possible_agents}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in self.possible_agents}

    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        if not self.agents:
            raise RuntimeError("The episode is over (a one-shot game lasts one step): call reset() before step().")
        agents = self.possible_agents
        if set(actions) != set(agents):
            raise ValueError(f"step() needs one action for each of {agents}, got actions for {sorted(actions)}.")
        expected = f"{self.action_dim} value(s) (action space shape ({self.action_dim},))"
        profile = [as_env_action(actions[agent], agent, self.action_dim, expected)[None] for agent in agents]
        rewards = {agent: float(self._payoff(i)(*profile)[0]) for i, agent in enumerate(agents)}
        self.agents = []
        return (
            self._observations(),
            rewards,
            dict.fromkeys(agents, True),
            dict.fromkeys(agents, False),
            {agent: {} for agent in agents},
        )

    # ------------------------------------------------------------------------------------------------------------
    # Exact analysis on the grid

    def grid(self) -> np.ndarray:
        """The grid of candidate actions, shape (G, d) (:func:`~sb3_difffp.envs.grid_analysis.action_grid`). Cached."""
        if self._grid is None:
            self._grid = action_grid(self.grid_size, self.action_dim)
        return self._grid

    def payoff_tensor(self) -> np.ndarray:
        """
        The grid game, ``T[i, k_0, ..., k_{n-1}] = u_i(grid[k_0], ..., grid[k_{n-1}])``, shape ``(n, G, ..., G)``:
        the payoff tensor of :mod:`sb3_difffp.fictitious_play.meta_games`. Read-only, cached; at most
        :data:`MAX_TENSOR_ENTRIES` entries.
        """
        if self._payoff_tensor is None:
            n, g = self.n_players, len(self.grid())
            if n * float(g) ** n > MAX_TENSOR_ENTRIES:
                largest = int((MAX_TENSOR_ENTRIES / n) ** (1 / (n * self.action_dim)) + 1e-9)
                raise ValueError(
                    f"The payoff tensor of this {n}-player game on its grid of {g} points would hold {n} x {g}^{n} "
                    f"entries, more than {MAX_TENSOR_ENTRIES}: build the game with grid_size <= {largest}. Best responses "
                    "and NashConv of sampled actions need no tensor."
                )
            grid = self.grid()
            tensor = np.stack([contract(self._payoff(i), [grid] * n, [None] * n) for i in range(n)])
            tensor.setflags(write=False)
            self._payoff_tensor = tensor
        return self._payoff_tensor

    def best_response_value(
        self, player: str | int, others_actions: Sequence[Any], others_weights: Sequence[Any] | None = None
    ) -> float:
        """
        The best expected payoff ``player`` gets on the grid against the product of the others' weighted empirical
        distributions, ``max_{x_i} E u_i(x_i, pi^-i)`` (``f_i(BR_i, pi^-i)`` of Eq. 3).

        :param player: ``"player_i"`` or ``i``
        :param others_actions: the other players' action samples, in player order (``n - 1`` arrays of shape (S_j, d),
            or (S_j,) when d = 1), clipped to [-1, 1] as the environment does
        :param others_weights: their non-negative weights (``n - 1`` arrays, each normalised), or None for uniform
        """
        return self._best_response(self._player_index(player), self._others(player, others_actions, others_weights))[1]

    def best_response(
        self, player: str | int, others_actions: Sequence[Any], others_weights: Sequence[Any] | None = None
    ) -> np.ndarray:
        """A grid best response of ``player``, shape (d,), arguments as :meth:`best_response_value`; ties to the first."""
        return self._best_response(self._player_index(player), self._others(player, others_actions, others_weights))[0]

    def expected_payoffs(self, *samples: Any) -> np.ndarray:
        """
        Each player's expected payoff ``f_i(pi)`` under the product of the players' empirical distributions, shape (n,).

        :param samples: ``actions_0, ..., actions_{n-1}``, optionally followed by ``weights_0, ..., weights_{n-1}``
            (as :meth:`nash_conv`)
        """
        profile = self._profile(samples)
        return np.array([self._value(i, profile) for i in range(self.n_players)])

    def player_gains(self, *samples: Any) -> list[float]:
        """Each player's term of :meth:`nash_conv`: its grid best response's value minus its own expected payoff."""
        profile = self._profile(samples)
        return [self._best_response(i, profile)[1] - self._value(i, profile) for i in range(self.n_players)]

    def nash_conv(self, *samples: Any) -> float:
        """
        The NashConv of the product of the players' empirical distributions, best responses searched on the grid:
        ``sum_i [max_{x_i} E u_i(x_i, pi^-i) - E u_i(pi)]``, Eq. 3 generalised to ``n`` general-sum players (as
        :func:`sb3_difffp.fictitious_play.meta_games.nash_conv` on tensors). The arguments are those of the zero-sum
        games' ``nash_conv`` for ``n`` players: for a zero-sum pair of payoffs the own values cancel exactly, and the
        result is the zero-sum game's to the last bit.

        :param samples: ``actions_0, ..., actions_{n-1}`` (each of shape (S_i, d), or (S_i,) when d = 1), optionally
            followed by ``weights_0, ..., weights_{n-1}`` (each non-negative, normalised, or None for uniform)
        """
        profile = self._profile(samples)
        best = sum(self._best_response(i, profile)[1] for i in range(self.n_players))
        return float(best - sum(self._value(i, profile) for i in range(self.n_players)))

    def cce_gap(self, joint_actions: Any, joint_weights: Any = None) -> float:
        """
        The CCE gap of a joint distribution of sampled profiles, deviations searched on the grid:
        ``sum_i max(0, max_{x_i'} E_{x ~ mu} u_i(x_i', x_-i) - E_{x ~ mu} u_i(x))`` (as
        :func:`sb3_difffp.fictitious_play.meta_games.cce_gap` on tensors); cost ``n G S`` payoff evaluations.

        :param joint_actions: the profiles, shape (S, n, d) (or (S, n) when d = 1): row ``s`` holds every player's action
        :param joint_weights: their non-negative weights, shape (S,), normalised (default: uniform)
        """
        n, d = self.n_players, self.action_dim
        joint = np.asarray(joint_actions, dtype=np.float64)
        if joint.ndim == 2 and d == 1:
            joint = joint[:, :, None]
        if joint.ndim != 3 or joint.shape[1:] != (n, d) or len(joint) == 0:
            raise ValueError(
                f"joint_actions must be profiles of shape (S, {n}, {d}) with S >= 1{' (or (S, n))' if d == 1 else ''}, "
                f"got shape {np.shape(joint_actions)}."
            )
        flat, weights = as_distribution(joint.reshape(len(joint), n * d), joint_weights, n * d, "joint_actions")
        grid = self.grid()
        self._check_cost("the CCE gap", len(grid) * len(flat))
        gap = 0.0
        for i in range(n):
            payoff = self._payoff(i)

            def deviation(own: np.ndarray, rows: np.ndarray, i: int = i, payoff: Payoffs = payoff) -> np.ndarray:
                return payoff(*(own if j == i else rows[:, j * d : (j + 1) * d] for j in range(n)))

            deviations = contract(deviation, [grid, flat], [None, weights])
            expected = float(weights @ deviation(flat[:, i * d : (i + 1) * d], flat))
            gap += max(float(deviations.max()) - expected, 0.0)
        return gap

    # ------------------------------------------------------------------------------------------------------------
    # Helpers

    def _best_response(self, player: int, profile: Sequence[Distribution]) -> tuple[np.ndarray, float]:
        grid = self.grid()
        points = [grid if j == player else profile[j][0] for j in range(self.n_players)]
        weights = [None if j == player else profile[j][1] for j in range(self.n_players)]
        self._check_cost(f"player_{player}'s best response", float(np.prod([len(p) for p in points], dtype=float)))
        values = contract(self._payoff(player), points, weights)
        best = int(np.argmax(values))
        return grid[best].copy(), float(values[best])

    def _value(self, player: int, profile: Sequence[Distribution]) -> float:
        # Every player's value is contracted in the same (player) order: for a zero-sum pair they are exact negatives.
        return float(contract(self._payoff(player), [p for p, _ in profile], [w for _, w in profile]))

    def _check_cost(self, what: str, evaluations: float) -> None:
        if evaluations > MAX_PAYOFF_EVALUATIONS:
            raise ValueError(
                f"{what} needs {evaluations:.3g} payoff evaluations (one per grid point and joint sample of the others), "
                f"more than {MAX_PAYOFF_EVALUATIONS}: give fewer distinct samples (a mixture's deterministic actions, or "
                "fewer samples per member), or build the game with a smaller grid_size."
            )

    def _player_index(self, player: str | int) -> int:
        if isinstance(player, str) and player in self.possible_agents:
            return self.possible_agents.index(player)
        if is_int(player) and 0 <= player < self.n_players:
            return int(player)
        raise ValueError(f"player must be one of {self.possible_agents} (or 0 to {self.n_players - 1}), got {player!r}.")

    def _others(self, player: str | int, actions: Sequence[Any], weights: Sequence[Any] | None) -> list[Distribution]:
        """The profile with the others' distributions and a placeholder at ``player``'s own place."""
        index, n = self._player_index(player), self.n_players
        others = [j for j in range(n) if j != index]
        if isinstance(actions, np.ndarray) or len(actions) != n - 1 or (weights is not None and len(weights) != n - 1):
            raise ValueError(
                f"others_actions (and others_weights) must list the other {n - 1} players' samples in player order "
                f"({', '.join(f'player_{j}' for j in others)}), as a list of arrays."
            )
        weights = [None] * (n - 1) if weights is None else weights
        profile: list[Distribution] = [(np.empty((0, self.action_dim)), np.empty(0))] * n
        for j, a, w in zip(others, actions, weights):
            profile[j] = as_distribution(a, w, self.action_dim, f"actions_{j}")
        return profile

    def _profile(self, samples: Sequence[Any]) -> list[Distribution]:
        n = self.n_players
        if len(samples) not in (n, 2 * n):
            raise ValueError(
                f"a profile of this {n}-player game is {n} arrays of action samples (actions_0, ..., actions_{n - 1}), "
                f"optionally followed by their {n} weights; got {len(samples)} arrays."
            )
        weights = samples[n:] or [None] * n
        return [as_distribution(samples[i], weights[i], self.action_dim, f"actions_{i}") for i in range(n)]
