"""
Two-player zero-sum matrix games solved by linear programming: the value, an equilibrium, and an equilibrium chosen
by a stated tie rule.

A matrix ``M`` of shape (m, n) is the payoff to the row player, who picks a row ``i`` and maximises, against the
column player, who picks a column ``j`` and minimises (its own payoff is ``-M[i, j]``): the payoff tensor
``np.stack([M, -M])`` of :mod:`~sb3_difffp.fictitious_play.meta_games`. Fictitious play on such a game is
:mod:`~sb3_difffp.fictitious_play.matrix_games`'s; games of any sum are :mod:`~sb3_difffp.fictitious_play.equilibria`'s.
"""

from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize

# Strategies that guarantee the value to within this much (relative to the matrix's largest entry) count as
# equilibrium strategies when a tie among them is broken. Where the solver cannot meet it (its own feasibility
# tolerance is 1e-7), the first solution is kept.
EQUILIBRIUM_TOLERANCE = 1e-8
# An equilibrium's probabilities below this are the solver's rounding: set to 0 (the rest renormalised), so that a
# mixture does not keep members it plays once in a hundred million episodes.
NEGLIGIBLE_PROBABILITY = 1e-6


def solve_zero_sum(matrix: Any) -> tuple[float, np.ndarray, np.ndarray]:
    """
    The value of a zero-sum matrix game and an equilibrium, by linear programming.

    :param matrix: the payoff to the row player, shape (m, n), finite
    :return: ``(value, row_strategy, column_strategy)``: the value to the row player, ``max_x min_y x^T M y``, and
        the two players' equilibrium mixed strategies, read-only probability vectors of shapes (m,) and (n,)
    :raises ValueError: for a matrix that is not a finite non-empty 2-D array
    :raises RuntimeError: if the linear program fails
    """
    matrix = as_matrix(matrix)
    m, n = matrix.shape
    # The row player's LP over z = (x, v): maximise v subject to (x^T M)_j >= v for every column j, x a probability
    # vector. Its inequality duals are the column player's equilibrium strategy (the minimax theorem).
    result = linprog(
        c=np.r_[np.zeros(m), -1.0],
        A_ub=np.hstack([-matrix.T, np.ones((n, 1))]),
        b_ub=np.zeros(n),
        A_eq=np.r_[np.ones(m), 0.0][None],
        b_eq=[1.0],
        bounds=[(0.0, None)] * m + [(None, None)],
        method="highs",
    )
    if not result.success:
        raise RuntimeError(f"The linear program of the matrix game failed: {result.message}")
    row_strategy = _as_probabilities(result.x[:m])
    column_strategy = _as_probabilities(-result.ineqlin.marginals)
    return float(-result.fun), row_strategy, column_strategy


def nash_equilibrium(
    matrix: Any, row_prior: Any | None = None, column_prior: Any | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """
    An equilibrium of a zero-sum matrix game, with ties broken by a stated rule: of all the row player's equilibrium
    strategies (those that guarantee the value, found by :func:`solve_zero_sum`), the one nearest to ``row_prior`` in
    Euclidean distance (unique: the prior's projection onto that convex set), and likewise for the column player.

    A game with a unique equilibrium (rock-paper-scissors, matching pennies) gives it whatever the priors; a game in
    which several strategies are equally good (two identical rows, say) gives the equilibrium that departs least
    from the prior, so that a meta-game which cannot tell members apart keeps the prior's weights. Probabilities
    below :data:`NEGLIGIBLE_PROBABILITY` are set to 0.

    :param matrix: the payoff to the row player, shape (m, n), finite
    :param row_prior: a probability vector of shape (m,) (default uniform)
    :param column_prior: a probability vector of shape (n,) (default uniform)
    :return: ``(value, row_strategy, column_strategy)`` as :func:`solve_zero_sum` returns them
    """
    matrix = as_matrix(matrix)
    value, row, column = solve_zero_sum(matrix)
    tolerance = EQUILIBRIUM_TOLERANCE * max(1.0, float(np.abs(matrix).max()))
    # The row player's strategies x with (x^T M)_j >= value for every column; the column player's y with (M y)_i <= value.
    row = _nearest_guaranteeing(-matrix.T, -(value - tolerance), row_prior, "row_prior", row)
    column = _nearest_guaranteeing(matrix, value + tolerance, column_prior, "column_prior", column)
    return value, _without_negligible(row), _without_negligible(column)


def _without_negligible(strategy: np.ndarray) -> np.ndarray:
    strategy = np.where(strategy < NEGLIGIBLE_PROBABILITY, 0.0, strategy)
    return _as_probabilities(strategy)


def _nearest_guaranteeing(
    constraints: np.ndarray, bound: float, prior: Any | None, name: str, start: np.ndarray
) -> np.ndarray:
    """
    The probability vector x nearest to ``prior`` (Euclidean, so that it is unique) with ``constraints @ x <= bound``:
    the projection of the prior onto the equilibrium strategies, by SLSQP from the equilibrium ``start``.
    """
    size = constraints.shape[1]
    prior = np.full(size, 1.0 / size) if prior is None else np.asarray(prior, dtype=np.float64)
    if prior.shape != (size,) or not np.all(np.isfinite(prior)) or np.any(prior < 0) or not np.isclose(prior.sum(), 1.0):
        raise ValueError(f"{name} must be a probability vector of {size} entries, got {prior!r}.")
    if size == 1:
        return start
    result = minimize(
        lambda x: 0.5 * float((x - prior) @ (x - prior)),
        start,
        jac=lambda x: x - prior,
        method="SLSQP",
        bounds=[(0.0, 1.0)] * size,
        constraints=[
            {"type": "ineq", "fun": lambda x: bound - constraints @ x, "jac": lambda x: -constraints},
            {"type": "eq", "fun": lambda x: x.sum() - 1.0, "jac": lambda x: np.ones((1, size))},
        ],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    feasible = result.success and np.all(constraints @ result.x <= bound + EQUILIBRIUM_TOLERANCE)
    # Where the solver cannot meet the constraints to the tolerance, the equilibrium found is kept.
    return _as_probabilities(result.x) if feasible else start


def as_matrix(matrix: Any) -> np.ndarray:
    """``matrix`` as a finite, non-empty 2-D float array, refused otherwise with what it was."""
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.ndim != 2 or matrix.size == 0:
        raise ValueError(
            f"A matrix game needs a 2-D payoff matrix with at least one row and column, got shape {matrix.shape}."
        )
    if not np.all(np.isfinite(matrix)):
        raise ValueError("The payoff matrix must be finite.")
    return matrix


def _as_probabilities(vector: np.ndarray) -> np.ndarray:
    # The LP solver's solutions are feasible to its tolerance only: remove its tiny negative entries and renormalise.
    vector = np.clip(vector, 0.0, None)
    vector = vector / vector.sum()
    vector.setflags(write=False)
    return vector
