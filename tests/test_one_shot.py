"""The one-shot zero-sum games: the PettingZoo API, and the exact analysis against hand-computed answers."""

import math
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from sb3_difffp.envs import OneShotZeroSumGame, hide_and_seek, saddle_game, sum_game_2d
from sb3_difffp.fictitious_play.matrix_games import matrix_fictitious_play, solve_zero_sum

FACTORIES = [saddle_game, hide_and_seek, sum_game_2d]
IDS = ["saddle", "hide_and_seek", "sum_2d"]

# The documented values; the grid game's value is within grid accuracy of them (1-D spacing 0.005, 2-D 0.05).
VALUES = {"saddle": (-0.058, 1e-3), "hide_and_seek": (1.0, 1e-3), "sum_2d": (0.942, 1e-2)}

# The documented equilibria, as samples (player_0's, player_1's).
EQUILIBRIA = {
    "saddle": ([[0.16]], [[-0.28]]),
    "hide_and_seek": ([[-1.0], [1.0]], [[0.0]]),
    "sum_2d": ([[0.16, -1.0], [0.16, 1.0]], [[-0.28, 0.0]]),
}


@pytest.fixture(scope="module")
def games() -> dict[str, OneShotZeroSumGame]:
    # Shared across the analysis tests, so that each payoff matrix and linear program is computed once.
    return {name: factory() for name, factory in zip(IDS, FACTORIES)}


@pytest.fixture(scope="module")
def solutions(games) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    # The grid games' values and equilibria, each linear program solved once.
    return {name: solve_zero_sum(game.payoff_matrix()) for name, game in games.items()}


# ----------------------------------------------------------------------------------------------------------------
# The environment


@pytest.mark.parametrize("factory", FACTORIES, ids=IDS)
def test_pettingzoo_api(factory):
    with warnings.catch_warnings():
        # The API test reports most problems as warnings: none is expected.
        warnings.simplefilter("error")
        parallel_api_test(factory(), num_cycles=10)
        parallel_seed_test(factory, num_cycles=10)


@pytest.mark.parametrize("factory", FACTORIES, ids=IDS)
def test_spaces_and_metadata(factory):
    env = factory()
    d = env.action_dim
    assert env.possible_agents == ["player_0", "player_1"]
    assert env.metadata == {"name": factory.__name__, "render_modes": []}
    for agent in env.possible_agents:
        assert env.action_space(agent).shape == (d,)
        assert env.action_space(agent).dtype == np.float32
        assert np.all(env.action_space(agent).low == -1) and np.all(env.action_space(agent).high == 1)
        assert env.observation_space(agent).shape == (1,)


def test_one_step_zero_sum_rewards():
    env = saddle_game()
    observations, infos = env.reset(seed=3)
    assert env.agents == ["player_0", "player_1"]
    assert set(infos) == set(env.agents)
    for agent, observation in observations.items():
        assert observation in env.observation_space(agent) and np.all(observation == 0)

    a, b = 0.5, -0.1
    observations, rewards, terminations, truncations, _ = env.step({"player_0": np.array([a]), "player_1": np.array([b])})
    expected = -((a - 0.3) ** 2) + (b + 0.2) ** 2 + a * b
    assert rewards["player_0"] == pytest.approx(expected, abs=1e-6)
    assert rewards["player_0"] + rewards["player_1"] == 0
    assert terminations == {"player_0": True, "player_1": True}
    assert truncations == {"player_0": False, "player_1": False}
    assert env.agents == []
    assert all(np.all(observation == 0) for observation in observations.values())
    # The analysis pays what the environment pays.
    assert env.expected_payoff([[a]], [[b]]) == pytest.approx(rewards["player_0"], abs=1e-6)

    with pytest.raises(RuntimeError, match="call reset"):
        env.step({"player_0": np.array([a]), "player_1": np.array([b])})


def test_actions_are_clipped():
    env = hide_and_seek()
    env.reset()
    _, rewards, *_ = env.step({"player_0": np.array([3.0]), "player_1": np.array([-5.0])})
    assert rewards == {"player_0": 2.0, "player_1": -2.0}
    assert env.best_response_value(1, [[7.0]]) == env.best_response_value(1, [[1.0]])


def test_sum_game_reward():
    env = sum_game_2d()
    env.reset()
    _, rewards, *_ = env.step({"player_0": np.array([0.0, 0.5]), "player_1": np.array([0.0, -0.5])})
    assert rewards["player_0"] == pytest.approx(-0.09 + 0.04 + 1.0)
    assert rewards["player_1"] == -rewards["player_0"]


def test_any_action_dim_for_the_environment():
    env = OneShotZeroSumGame(lambda a, b: (a * b).sum(axis=1), action_dim=3)
    parallel_api_test(env, num_cycles=5)
    env.reset()
    _, rewards, *_ = env.step({"player_0": np.ones(3), "player_1": np.full(3, 0.5)})
    assert rewards["player_0"] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="supports action_dim 1 or 2"):
        env.grid()
    with pytest.raises(ValueError, match="supports action_dim 1 or 2"):
        env.nash_conv(np.zeros((1, 3)), np.zeros((1, 3)))


# ----------------------------------------------------------------------------------------------------------------
# The exact analysis


def test_grid_and_payoff_matrix(games):
    one_d, two_d = games["saddle"], games["sum_2d"]
    assert one_d.grid().shape == (401, 1)
    assert one_d.grid()[0, 0] == -1 and one_d.grid()[-1, 0] == 1
    assert two_d.grid().shape == (41 * 41, 2)
    assert len(np.unique(two_d.grid(), axis=0)) == 41 * 41
    matrix = two_d.payoff_matrix()
    assert matrix.shape == (1681, 1681)
    assert two_d.payoff_matrix() is matrix
    assert not matrix.flags.writeable
    i, j = 100, 1234
    assert matrix[i, j] == pytest.approx(two_d.payoff(two_d.grid()[[i]], two_d.grid()[[j]])[0])


@pytest.mark.slow
@pytest.mark.parametrize("name", IDS)
def test_game_value(solutions, name):
    value, tolerance = VALUES[name]
    assert solutions[name][0] == pytest.approx(value, abs=tolerance)


@pytest.mark.parametrize("name", IDS)
def test_grid_equilibrium_is_unexploitable(games, solutions, name):
    game = games[name]
    value, x, y = solutions[name]
    grid = game.grid()
    assert x.shape == y.shape == (len(grid),)
    assert np.all(x >= 0) and np.all(y >= 0) and x.sum() == pytest.approx(1) and y.sum() == pytest.approx(1)
    assert abs(game.nash_conv(grid, grid, x, y)) < 1e-8
    assert game.expected_payoff(grid, grid, x, y) == pytest.approx(value, abs=1e-8)


def test_grid_equilibria_match_the_documented_ones(games, solutions):
    saddle = games["saddle"]
    _, x, y = solutions["saddle"]
    assert saddle.grid()[np.argmax(x), 0] == pytest.approx(0.16) and x.max() > 0.99
    assert saddle.grid()[np.argmax(y), 0] == pytest.approx(-0.28) and y.max() > 0.99
    # The hider's equilibrium strategy is unique: half its mass at each end.
    _, x, _ = solutions["hide_and_seek"]
    assert x[0] == pytest.approx(0.5, abs=1e-6) and x[-1] == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize("name", IDS)
def test_documented_equilibrium_nash_conv(games, name):
    actions_0, actions_1 = EQUILIBRIA[name]
    nash_conv = games[name].nash_conv(actions_0, actions_1)
    # On the 2-D grid 0.16 and -0.28 fall between grid points: the grid best responses fall short by ~1e-4.
    assert abs(nash_conv) < (1e-3 if name == "sum_2d" else 1e-9)


def test_saddle_pure_profile_by_hand(games):
    game = games["saddle"]
    # Against b = 0, player_0 maximises -(a - 0.3)^2 + 0.04: a = 0.3, value 0.04.
    assert game.best_response_value("player_0", [[0.0]]) == pytest.approx(0.04)
    assert game.best_response("player_0", [[0.0]]) == pytest.approx([0.3])
    # Against a = 0, player_1 minimises -0.09 + (b + 0.2)^2: b = -0.2, payoff -0.09, its own value 0.09.
    assert game.best_response_value("player_1", [[0.0]]) == pytest.approx(0.09)
    assert game.best_response("player_1", [[0.0]]) == pytest.approx([-0.2])
    assert game.expected_payoff([[0.0]], [[0.0]]) == pytest.approx(-0.05)
    # NashConv = 0.04 - (-0.09), the sum of eps_0 = 0.04 - (-0.05) and eps_1 = 0.09 - 0.05.
    assert game.nash_conv([[0.0]], [[0.0]]) == pytest.approx(0.13)


def test_hide_and_seek_pure_profile_by_hand(games):
    game = games["hide_and_seek"]
    # The hider runs to an end (|a - 0| = 1), the seeker stays on the hider at 0.
    assert game.best_response_value(0, [[0.0]]) == pytest.approx(1.0)
    assert game.best_response_value(1, [[0.0]]) == pytest.approx(0.0)
    assert game.nash_conv([[0.0]], [[0.0]]) == pytest.approx(1.0)
    # Seeker at the hider's end: the hider runs to the other end, NashConv 2 - 0.
    assert game.nash_conv([[1.0]], [[1.0]]) == pytest.approx(2.0)


def test_sum_game_pure_profile_by_hand(games):
    # The two coordinates' NashConvs add: 0.13 (saddle at (0, 0)) + 1 (hide and seek at (0, 0)).
    assert games["sum_2d"].nash_conv([[0.0, 0.0]], [[0.0, 0.0]]) == pytest.approx(1.13)


def test_weights_are_honoured(games):
    game = games["hide_and_seek"]
    repeated = np.array([[0.5], [0.5], [0.5], [-0.5]])
    weighted, weights = np.array([[0.5], [-0.5]]), np.array([3.0, 1.0])
    other = np.array([[0.2], [-0.9], [0.4]])
    for player in (0, 1):
        assert game.best_response_value(player, weighted, weights) == pytest.approx(game.best_response_value(player, repeated))
        # Weights are normalised, and a zero weight drops its sample.
        assert game.best_response_value(player, weighted, 10 * weights) == pytest.approx(
            game.best_response_value(player, weighted, weights)
        )
        assert game.best_response_value(player, [[0.5], [0.9]], [1.0, 0.0]) == pytest.approx(
            game.best_response_value(player, [[0.5]])
        )
    assert game.expected_payoff(weighted, other, weights) == pytest.approx(game.expected_payoff(repeated, other))
    assert game.expected_payoff(other, weighted, None, weights) == pytest.approx(game.expected_payoff(other, repeated))
    assert game.nash_conv(weighted, other, weights) == pytest.approx(game.nash_conv(repeated, other))
    assert game.nash_conv(other, weighted, None, weights) == pytest.approx(game.nash_conv(other, repeated))
    # One-dimensional games also take samples of shape (n,).
    assert game.nash_conv(repeated[:, 0], other[:, 0]) == pytest.approx(game.nash_conv(repeated, other))


def test_nash_conv_is_the_sum_of_exploitabilities(games):
    game = games["sum_2d"]
    rng = np.random.default_rng(0)
    actions_0, actions_1 = rng.uniform(-1, 1, (50, 2)), rng.uniform(-1, 1, (30, 2))
    value = game.expected_payoff(actions_0, actions_1)
    # Eq. 3: eps_0 = f_0(BR_0, pi_1) - f_0(pi), eps_1 = f_1(BR_1, pi_0) - f_1(pi), with f_1 = -f_0.
    eps_0 = game.best_response_value(0, actions_1) - value
    eps_1 = game.best_response_value(1, actions_0) + value
    assert eps_0 > 0 and eps_1 > 0
    assert game.nash_conv(actions_0, actions_1) == pytest.approx(eps_0 + eps_1)


# ----------------------------------------------------------------------------------------------------------------
# Fictitious play with exact best responses, on the grid game


@pytest.mark.parametrize("name, threshold", [("saddle", 1e-3), ("hide_and_seek", 0.15), ("sum_2d", 0.15)])
@pytest.mark.parametrize("weighting", ["fictitious", "linear"])
def test_grid_fictitious_play_converges(games, name, threshold, weighting):
    nash_convs = matrix_fictitious_play(games[name].payoff_matrix(), 200, weighting)
    assert nash_convs.shape == (200,)
    assert nash_convs[-1] < nash_convs[0] / 5
    assert nash_convs[-1] < (2 if weighting == "linear" else 1) * threshold


def test_grid_fictitious_play_rate(games):
    # Fictitious play on a matrix game: NashConv falls at least as fast as 1 / sqrt(k) here.
    nash_convs = matrix_fictitious_play(games["hide_and_seek"].payoff_matrix(), 1000)
    assert nash_convs[0] == pytest.approx(1.0)
    k = np.arange(1, 1001)
    assert np.all(nash_convs[9:] * np.sqrt(k[9:]) < 2.0)


def test_self_play_cycles_on_hide_and_seek(games):
    # Self-play keeps only the latest (pure) best response: the hider is always found or the seeker always fooled.
    nash_convs = matrix_fictitious_play(games["hide_and_seek"].payoff_matrix(), 50, "self_play")
    assert np.all(nash_convs >= 1.0)


def test_callable_weighting(games):
    matrix = games["saddle"].payoff_matrix()
    assert np.array_equal(
        matrix_fictitious_play(matrix, 30, lambda k: 1 / (k + 1)), matrix_fictitious_play(matrix, 30, "fictitious")
    )


# ----------------------------------------------------------------------------------------------------------------
# Input checks


@pytest.mark.parametrize(
    "payoff, action_dim, error, match",
    [
        (lambda a, b: a * b, 2, ValueError, r"must return shape \(n,\).*returned shape \(3, 2\)"),
        (lambda a, b: float(np.sum(a * b)), 1, ValueError, r"must return shape \(n,\)"),
        (lambda a, b: math.fabs(a - b), 1, TypeError, "vectorised"),
        (lambda a, b: np.log(a[:, 0]), 1, ValueError, "finite"),
        ("not a function", 1, TypeError, "callable"),
    ],
    ids=["per-coordinate", "scalar", "not-vectorised", "nan", "not-callable"],
)
def test_bad_payoff_refused_at_construction(payoff, action_dim, error, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(error, match=match):
            OneShotZeroSumGame(payoff, action_dim=action_dim)


@pytest.mark.parametrize("kwargs", [dict(action_dim=0), dict(action_dim=1.5), dict(grid_size=1), dict(grid_size=True)])
def test_bad_constructor_arguments(kwargs):
    with pytest.raises(ValueError, match=r"action_dim must be|grid_size must be"):
        OneShotZeroSumGame(lambda a, b: a[:, 0], **kwargs)


@pytest.mark.parametrize("player", ["player_2", 2, -1, True, "ego"])
def test_unknown_player(games, player):
    with pytest.raises(ValueError, match="'player_0' or 'player_1'"):
        games["saddle"].best_response_value(player, [[0.0]])


@pytest.mark.parametrize(
    "weights", [[1.0, -1.0], [1.0, np.nan], [0.0, 0.0], [1.0, np.inf], [1.0]], ids=["negative", "nan", "zero", "inf", "shape"]
)
def test_bad_weights(games, weights):
    with pytest.raises(ValueError, match="opponent_weights must"):
        games["saddle"].best_response_value(0, [[0.0], [0.5]], weights)
    with pytest.raises(ValueError, match="weights_1 must"):
        games["saddle"].nash_conv([[0.0]], [[0.0], [0.5]], None, weights)


@pytest.mark.parametrize("actions", [np.zeros((2, 2)), np.zeros((0, 1)), [[np.nan]]], ids=["dim", "empty", "nan"])
def test_bad_action_samples(games, actions):
    with pytest.raises(ValueError, match="actions_0 must"):
        games["saddle"].nash_conv(actions, [[0.0]])


def test_bad_step_actions():
    env = sum_game_2d()
    env.reset()
    with pytest.raises(ValueError, match=r"one action for each of \['player_0', 'player_1'\]"):
        env.step({"player_0": np.zeros(2)})
    with pytest.raises(ValueError, match=r"player_1's action must hold 2 value"):
        env.step({"player_0": np.zeros(2), "player_1": np.zeros(3)})


def test_bad_fictitious_play_arguments(games):
    matrix = games["saddle"].payoff_matrix()
    with pytest.raises(ValueError, match="Unknown weighting rule 'uniform'"):
        matrix_fictitious_play(matrix, 5, "uniform")
    with pytest.raises(ValueError, match=r"alpha_0 = 2.0: a mixing rate must lie in \(0, 1\]"):
        matrix_fictitious_play(matrix, 5, lambda k: 2.0)
    with pytest.raises(ValueError, match="n_iterations must be an integer >= 1"):
        matrix_fictitious_play(matrix, 0)
