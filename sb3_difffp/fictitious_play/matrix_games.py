"""
Fictitious play with exact best responses on two-player zero-sum matrix games (their exact solution by linear
programming is :mod:`~sb3_difffp.fictitious_play.zero_sum`'s, imported here too).

A matrix ``M`` of shape (m, n) is the payoff to the row player, who picks a row ``i`` and maximises, against the
column player, who picks a column ``j`` and minimises (its own payoff is ``-M[i, j]``). The one-shot games of
:mod:`sb3_difffp.envs.one_shot` are solved on their grid as the matrix game of
:meth:`~sb3_difffp.envs.one_shot.OneShotZeroSumGame.payoff_matrix`, and a pool of checkpoints can be solved as the
matrix game of its members' expected returns against each other::

    value, hider, seeker = solve_zero_sum(game.payoff_matrix())
    ideal = matrix_fictitious_play(game.payoff_matrix(), 100)  # NashConv after each iteration
    psro = matrix_fictitious_play(game.payoff_matrix(), 10, weighting="nash")  # the Nash meta-solver's curve
    prd = matrix_fictitious_play(game.payoff_matrix(), 10, weighting="prd")  # PSRO with replicator dynamics
"""

from typing import Any

import numpy as np

from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.meta_solvers import (
    MixingRate,
    PayoffSolver,
    check_update,
    check_weighting,
    fp_weights,
    mixing_rate,
    payoff_solver,
)
from sb3_difffp.fictitious_play.zero_sum import as_matrix, nash_equilibrium, solve_zero_sum

__all__ = ["matrix_fictitious_play", "nash_equilibrium", "solve_zero_sum"]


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

    With a meta-solver (``weighting="nash"``, ``"prd"``, ``"cce"`` or a :class:`~sb3_difffp.fictitious_play.
    meta_solvers.PayoffSolver`: PSRO) the averages are instead the meta-strategies of the meta-game among the
    strategies found so far (the uniform start and every best response, each player's in the order found), as the
    run's pools are weighted: ``"nash"`` breaks ties toward the fictitious-play weights (:func:`nash_equilibrium`).

    :param matrix: the payoff to the row player, shape (m, n), finite
    :param n_iterations: the number of iterations K (>= 1)
    :param weighting: the step size rule: "fictitious" (alpha_k = 1 / (k + 1), Algorithm 1), "linear"
        (alpha_k = 2 / (k + 2)), "self_play" (alpha_k = 1), or a callable ``alpha(k)`` with values in (0, 1]
        (see :mod:`sb3_difffp.fictitious_play.meta_solvers`); or a meta-solver
    :param update: ``"simultaneous"`` or ``"alternating"`` (see :data:`~sb3_difffp.fictitious_play.meta_solvers.UPDATES`)
    :return: the NashConv of the average profile ``(pi_{k+1}^0, pi_{k+1}^1)`` after each iteration,
        ``max_i (M y)_i - min_j (x^T M)_j``, shape (K,)
    """
    if not is_int(n_iterations, 1):
        raise ValueError(f"n_iterations must be an integer >= 1, got {n_iterations!r}.")
    check_update(update)
    check_weighting(weighting)
    matrix = as_matrix(matrix)
    solver = payoff_solver(weighting)
    if solver is not None:
        return _matrix_psro(matrix, int(n_iterations), update, solver)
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


def _matrix_psro(matrix: np.ndarray, n_iterations: int, update: str, solver: PayoffSolver) -> np.ndarray:
    """:func:`matrix_fictitious_play` with a meta-solver: the averages are the meta-game's meta-strategies."""
    m, n = matrix.shape
    rows, columns = [np.full(m, 1.0 / m)], [np.full(n, 1.0 / n)]  # each player's strategies found, as mixed strategies
    nash_convs = np.empty(n_iterations)
    average_0, average_1 = rows[0], columns[0]
    for k in range(n_iterations):
        rows.append(np.eye(m)[int(np.argmax(matrix @ average_1))])
        if update == "alternating":  # the column player answers the row player's average among the k + 2 rows
            average_0, _ = _meta_averages(matrix, rows, columns, solver)
        columns.append(np.eye(n)[int(np.argmin(average_0 @ matrix))])
        average_0, average_1 = _meta_averages(matrix, rows, columns, solver)
        nash_convs[k] = (matrix @ average_1).max() - (average_0 @ matrix).min()
    return nash_convs


def _meta_averages(
    matrix: np.ndarray, rows: list[np.ndarray], columns: list[np.ndarray], solver: PayoffSolver
) -> tuple[np.ndarray, np.ndarray]:
    """Both players' averages: the meta-strategies of the meta-game among the strategies found, as mixed strategies."""
    meta = np.array(rows) @ matrix @ np.array(columns).T
    priors = [fp_weights("fictitious", len(rows) - 1), fp_weights("fictitious", len(columns) - 1)]
    x, y = solver.meta_strategies(np.stack([meta, -meta]), priors)
    return x @ np.array(rows), y @ np.array(columns)
