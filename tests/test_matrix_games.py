"""Zero-sum matrix games: the linear-programming solution and fictitious play, on games with known answers."""

import numpy as np
import pytest

from sb3_difffp.fictitious_play.matrix_games import matrix_fictitious_play, solve_zero_sum

ROCK_PAPER_SCISSORS = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])
MATCHING_PENNIES = np.array([[1.0, -1.0], [-1.0, 1.0]])
# Row 2 is best for the row player against every column, column 1 best for the column player against every row:
# a pure saddle point at (2, 1), M[2, 1] = 2 the smallest of its row and the largest of its column.
PURE_SADDLE = np.array([[3.0, 1.0, 4.0], [2.0, 0.0, 1.0], [5.0, 2.0, 6.0]])
# Unequal stakes: the row player mixes 2/5 on row 0, the column player 2/5 on column 0, value 1/5.
BIASED_PENNIES = np.array([[2.0, -1.0], [-1.0, 1.0]])
# Matching pennies with a third column the column player never plays (it pays the row player more everywhere).
RECTANGULAR = np.array([[1.0, -1.0, 2.0], [-1.0, 1.0, 3.0]])

KNOWN = {
    "rock_paper_scissors": (ROCK_PAPER_SCISSORS, 0.0, [1 / 3] * 3, [1 / 3] * 3),
    "matching_pennies": (MATCHING_PENNIES, 0.0, [0.5, 0.5], [0.5, 0.5]),
    "pure_saddle": (PURE_SADDLE, 2.0, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
    "biased_pennies": (BIASED_PENNIES, 0.2, [0.4, 0.6], [0.4, 0.6]),
    "rectangular": (RECTANGULAR, 0.0, [0.5, 0.5], [0.5, 0.5, 0.0]),
}


def nash_conv(matrix, x, y):
    """What the two players' best responses gain against the profile (x, y), summed."""
    return (matrix @ y).max() - (x @ matrix).min()


@pytest.mark.parametrize("name", sorted(KNOWN))
def test_solve_zero_sum_known_games(name):
    matrix, value, row, column = KNOWN[name]
    solved_value, x, y = solve_zero_sum(matrix)
    assert solved_value == pytest.approx(value, abs=1e-9)
    assert x == pytest.approx(row, abs=1e-9) and y == pytest.approx(column, abs=1e-9)
    assert x.shape == (matrix.shape[0],) and y.shape == (matrix.shape[1],)
    assert not x.flags.writeable and not y.flags.writeable
    assert x @ matrix @ y == pytest.approx(value, abs=1e-9)
    assert abs(nash_conv(matrix, x, y)) < 1e-9


def test_solve_zero_sum_takes_nested_lists_and_a_transposed_game():
    value, x, y = solve_zero_sum(BIASED_PENNIES.tolist())
    # The column player's game, -M^T, has the opposite value and the players' strategies swapped.
    other_value, other_x, other_y = solve_zero_sum(-BIASED_PENNIES.T)
    assert other_value == pytest.approx(-value) and other_x == pytest.approx(y) and other_y == pytest.approx(x)


@pytest.mark.parametrize("name", ["rock_paper_scissors", "matching_pennies", "biased_pennies", "rectangular"])
@pytest.mark.parametrize("weighting", ["fictitious", "linear"])
def test_fictitious_play_approaches_the_equilibrium(name, weighting):
    matrix = KNOWN[name][0]
    nash_convs = matrix_fictitious_play(matrix, 2000, weighting)
    assert nash_convs.shape == (2000,) and np.all(nash_convs >= -1e-12)
    # Fictitious play on a zero-sum matrix game converges (Robinson 1951), here faster than 1 / sqrt(k).
    assert nash_convs[-100:].max() < 0.1


def test_fictitious_play_finds_a_pure_saddle_at_once():
    # Against the uniform start the best responses are already the saddle point's row and column, and the first
    # best response has the whole weight (alpha_0 = 1).
    assert np.all(matrix_fictitious_play(PURE_SADDLE, 20) == 0.0)


def test_self_play_cycles_on_matching_pennies():
    # Self-play keeps only the latest pure best response: some player always gains 2 by deviating.
    assert np.all(matrix_fictitious_play(MATCHING_PENNIES, 30, "self_play") == 2.0)


def test_fictitious_play_by_hand_on_matching_pennies():
    # k = 0: against the uniform start every strategy ties, both players take their first (row 0, column 0), and with
    # alpha_0 = 1 the profile is that pure pair: each player's best deviation gains it 1 + 1, NashConv 2.
    # k = 1: against column 0 the row player keeps row 0, against row 0 the column player switches to column 1; with
    # alpha_1 = 1/2 the profile is x = (1, 0), y = (1/2, 1/2): the row player gains nothing (0), the column player
    # moves from 0 to -1, NashConv 1.
    nash_convs = matrix_fictitious_play(MATCHING_PENNIES, 2)
    assert nash_convs == pytest.approx([2.0, 1.0])
    assert nash_convs[1] == pytest.approx(nash_conv(MATCHING_PENNIES, np.array([1.0, 0.0]), np.array([0.5, 0.5])))


def test_alternating_fictitious_play_by_hand_on_matching_pennies():
    # k = 0: the row player takes row 0 against the uniform start; the column player, against the updated x = (1, 0),
    # takes column 1: NashConv 2 (each gains 2 by deviating). k = 1: against column 1 the row player takes row 1, so
    # x = (1/2, 1/2); against it every column ties and column 0 joins: y = (1/2, 1/2), the equilibrium, NashConv 0
    # (the simultaneous order is still at 1).
    assert matrix_fictitious_play(MATCHING_PENNIES, 2, update="alternating") == pytest.approx([2.0, 0.0])
    assert matrix_fictitious_play(MATCHING_PENNIES, 2, update="simultaneous") == pytest.approx([2.0, 1.0])
    with pytest.raises(ValueError, match="Unknown update 'gauss_seidel': choose one of 'simultaneous', 'alternating'"):
        matrix_fictitious_play(MATCHING_PENNIES, 2, update="gauss_seidel")


@pytest.mark.parametrize(
    "matrix, match",
    [
        (np.zeros(3), "2-D payoff matrix"),
        (np.zeros((0, 2)), "2-D payoff matrix"),
        ([[0.0, np.nan]], "must be finite"),
        ([[0.0, np.inf]], "must be finite"),
    ],
    ids=["1-d", "empty", "nan", "inf"],
)
def test_bad_matrices(matrix, match):
    with pytest.raises(ValueError, match=match):
        solve_zero_sum(matrix)
    with pytest.raises(ValueError, match=match):
        matrix_fictitious_play(matrix, 3)


def test_bad_fictitious_play_arguments():
    with pytest.raises(ValueError, match="n_iterations must be an integer >= 1"):
        matrix_fictitious_play(MATCHING_PENNIES, True)
    with pytest.raises(ValueError, match="Unknown weighting rule 'uniform'"):
        matrix_fictitious_play(MATCHING_PENNIES, 3, "uniform")
