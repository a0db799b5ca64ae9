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
"""

from typing import Any

import numpy as np
from scipy.optimize import linprog

from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.weighting import MixingRate, check_update, mixing_rate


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

    :param matrix: the payoff to the row player, shape (m, n), finite
    :param n_iterations: the number of iterations K (>= 1)
    :param weighting: the step size rule: "fictitious" (alpha_k = 1 / (k + 1), Algorithm 1), "linear"
        (alpha_k = 2 / (k + 2)), "self_play" (alpha_k = 1), or a callable ``alpha(k)`` with values in (0, 1]
        (see :mod:`sb3_difffp.fictitious_play.weighting`)
    :param update: ``"simultaneous"`` or ``"alternating"`` (see :data:`~sb3_difffp.fictitious_play.weighting.UPDATES`)
    :return: the NashConv of the average profile ``(pi_{k+1}^0, pi_{k+1}^1)`` after each iteration,
        ``max_i (M y)_i - min_j (x^T M)_j``, shape (K,)
    """
    if not is_int(n_iterations, 1):
        raise ValueError(f"n_iterations must be an integer >= 1, got {n_iterations!r}.")
    check_update(update)
    matrix = _as_matrix(matrix)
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
