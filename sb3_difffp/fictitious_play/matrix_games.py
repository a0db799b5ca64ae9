"""
Two-player zero-sum matrix games: their exact solution by linear programming, and fictitious play with exact
best responses.

A matrix ``M`` of shape (m, n) is the payoff to the row player, who picks a row ``i`` and maximises, against the
column player, who picks a column ``j`` and minimises (its own payoff is ``-M[i, j]``). The one-shot games of
:mod:`sb3_difffp.envs.one_shot` are solved on their grid as the matrix game of
:meth:`~sb3_difffp.envs.one_shot.OneShotZeroSumGame.payoff_matrix`, and a pool of checkpoints can be solved as the
matrix game of its members' expected returns against each other::

    value, hider, seeker = solve_zero_sum(game.payoff_matrix())
    ideal = matrix_fictitious_play(game.payoff_matrix(), 100)  # NashConv after each iteration
    psro = matrix_fictitious_play(game.payoff_matrix(), 10, weighting="nash")  # the Nash meta-solver's curve
"""

from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize

from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.meta_solvers import (
    MixingRate,
    check_update,
    check_weighting,
    fp_weights,
    mixing_rate,
    uses_payoffs,
)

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
    matrix = _as_matrix(matrix)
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
    matrix = _as_matrix(matrix)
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


def matrix_fictitious_play(
    matrix: Any, n_iterations: int, weighting: str | MixingRate = "fictitious", update: str = "simultaneous"
) -> np.ndarray:
    """
    Fictitious play with exact best responses on a zero-sum matrix game (Algorithm 1): both average strategies start
    uniform (over the grid, for a one-shot game: the uniform-random initial policy), then at each iteration
    k = 0, 1, ... both players best-respond to the other's average ``pi_k`` (ties to the first row or column) and
    update ``pi_{k+1} = (1 - alpha_k) pi_k + alpha_k BR_{k+1}``; with ``update="alternating"`` (Gauss-Seidel) the
    column player best-responds to the row player's updated ``pi^0_{k+1}`` instead. On a one-shot game's grid this
    is the ideal curve that learned best responses are measured against.

    With ``weighting="nash"`` (PSRO with a Nash meta-solver) the averages are instead the equilibrium of the meta-game
    among the strategies found so far (the uniform start and every best response, each player's in the order found),
    ties broken toward the fictitious-play weights (:func:`nash_equilibrium`).

    :param matrix: the payoff to the row player, shape (m, n), finite
    :param n_iterations: the number of iterations K (>= 1)
    :param weighting: the step size rule: "fictitious" (alpha_k = 1 / (k + 1), Algorithm 1), "linear"
        (alpha_k = 2 / (k + 2)), "self_play" (alpha_k = 1), or a callable ``alpha(k)`` with values in (0, 1]
        (see :mod:`sb3_difffp.fictitious_play.meta_solvers`); or the meta-solver "nash"
    :param update: ``"simultaneous"`` or ``"alternating"`` (see :data:`~sb3_difffp.fictitious_play.meta_solvers.UPDATES`)
    :return: the NashConv of the average profile ``(pi_{k+1}^0, pi_{k+1}^1)`` after each iteration,
        ``max_i (M y)_i - min_j (x^T M)_j``, shape (K,)
    """
    if not is_int(n_iterations, 1):
        raise ValueError(f"n_iterations must be an integer >= 1, got {n_iterations!r}.")
    check_update(update)
    check_weighting(weighting)
    matrix = _as_matrix(matrix)
    if uses_payoffs(weighting):
        return _matrix_psro(matrix, int(n_iterations), update)
    m, n = matrix.shape
    average_0 = np.full(m, 1.0 / m)
    average_1 = np.full(n, 1.0 / n)
    # The payoff of every pure strategy against the opponent's average: kept up to date in O(m + n) per iteration,
    # since the averages move linearly toward a pure best response.
    payoffs_0 = matrix @ average_1  # the row player's i -> E_{j~pi^1} M[i, j]
    payoffs_1 = average_0 @ matrix  # the column player's j -> E_{i~pi^0} M[i, j]
    nash_convs = np.empty(int(n_iterations))
    for k in range(int(n_iterations)):
        step = mixing_rate(weighting, k)
        best_0 = int(np.argmax(payoffs_0))  # against pi^1_k
        average_0 *= 1.0 - step
        average_0[best_0] += step
        if update == "alternating":  # the column player sees pi^0_{k+1}
            payoffs_1 = (1.0 - step) * payoffs_1 + step * matrix[best_0]
        best_1 = int(np.argmin(payoffs_1))
        average_1 *= 1.0 - step
        average_1[best_1] += step
        payoffs_0 = (1.0 - step) * payoffs_0 + step * matrix[:, best_1]
        if update == "simultaneous":
            payoffs_1 = (1.0 - step) * payoffs_1 + step * matrix[best_0]
        nash_convs[k] = payoffs_0.max() - payoffs_1.min()
    return nash_convs


def _matrix_psro(matrix: np.ndarray, n_iterations: int, update: str) -> np.ndarray:
    """:func:`matrix_fictitious_play` with the Nash meta-solver: the averages are the meta-game's equilibrium."""
    m, n = matrix.shape
    rows, columns = [np.full(m, 1.0 / m)], [np.full(n, 1.0 / n)]  # each player's strategies found, as mixed strategies
    nash_convs = np.empty(n_iterations)
    average_0, average_1 = rows[0], columns[0]
    for k in range(n_iterations):
        rows.append(np.eye(m)[int(np.argmax(matrix @ average_1))])
        if update == "alternating":  # the column player answers the row player's average among the k + 2 rows
            average_0, _ = _meta_averages(matrix, rows, columns)
        columns.append(np.eye(n)[int(np.argmin(average_0 @ matrix))])
        average_0, average_1 = _meta_averages(matrix, rows, columns)
        nash_convs[k] = (matrix @ average_1).max() - (average_0 @ matrix).min()
    return nash_convs


def _meta_averages(matrix: np.ndarray, rows: list[np.ndarray], columns: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Both players' averages: the equilibrium of the meta-game among the strategies found, as mixed strategies."""
    meta = np.array(rows) @ matrix @ np.array(columns).T
    _, x, y = nash_equilibrium(meta, fp_weights("fictitious", len(rows) - 1), fp_weights("fictitious", len(columns) - 1))
    return x @ np.array(rows), y @ np.array(columns)


def _as_matrix(matrix: Any) -> np.ndarray:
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
