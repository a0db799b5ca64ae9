"""
Fictitious play on two-player general-sum games: the payoff table's meta-game of each player's own returns, the
NashConv and the CCE gap of known profiles of a Cournot market, the payoff file, and runs with 'nash' and 'cce'.

The market of every test is ``cournot()``: two firms, price ``1 - q_0 - q_1``, cost 0.2, quantities ``0.8 (x + 1) / 2``
of the actions ``x`` in [-1, 1]. Firm i's profit is ``q_i (0.8 - q_i - q_j)``, its best response ``(0.8 - q_j) / 2``
with profit ``(0.8 - q_j)^2 / 4``; the Nash quantity is 0.8 / 3.
"""

import json

import numpy as np
import pytest
from conftest import ConstantPolicy

from sb3_difffp.envs.general_sum_games import cournot
from sb3_difffp.fictitious_play.cce_scores import exact_cce_gap, table_cce_gap
from sb3_difffp.fictitious_play.equilibria import two_player_nash
from sb3_difffp.fictitious_play.exact import exact_nash_conv
from sb3_difffp.fictitious_play.exploitability import table_exploitability
from sb3_difffp.fictitious_play.history import headline
from sb3_difffp.fictitious_play.meta_games import cce_gap, is_constant_sum
from sb3_difffp.fictitious_play.meta_solvers import NashSolver, check_fits, meta_solver
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.payoff_solvers import CCESolver
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.store.checks import cce_keys, record_keys
from sb3_difffp.store.payoff_file import PayoffTableError

AGENTS = ["player_0", "player_1"]
GRID = 2 * (0.8 / (len(cournot().grid()) - 1)) ** 2 / 4  # how far two grid best responses fall short, at most (b h^2 / 4)


def action(quantity: float) -> float:
    return 2.0 * quantity / 0.8 - 1.0


def profit(own: float, other: float) -> float:
    return own * (0.8 - own - other)


def market_table(path, quantities: list[float]) -> PayoffTable:
    """A table whose members k of both firms produce ``quantities[k]``, every pair played (the game is deterministic)."""
    table = PayoffTable(path, AGENTS, n_episodes=2, seed=0)
    for agent in AGENTS:
        for k, quantity in enumerate(quantities):
            table.register(agent, k, f"q={quantity}")
    table.play(cournot, lambda agent, k: ConstantPolicy(action(quantities[k])))
    return table


# -- the meta-game ---------------------------------------------------------------------------------------------------


def test_a_general_sum_meta_game_is_each_players_own_returns(tmp_path):
    quantities = [0.0, 0.4, 0.3]
    table = market_table(tmp_path / "payoffs.json", quantities)
    expected = np.array([[profit(a, b) for b in quantities] for a in quantities])
    for agent in AGENTS:  # a symmetric market: each firm's own profits are the rows, the other's the transpose
        game = table.meta_game(agent, 2)
        assert not is_constant_sum(game)
        np.testing.assert_allclose(game[0], expected, atol=1e-6)
        np.testing.assert_allclose(game[1], expected.T, atol=1e-6)
    # 'nash' solves it as the general-sum game it is: the selection of two_player_nash.
    priors = [np.array([0.0, 0.5, 0.5])] * 2
    np.testing.assert_allclose(table.nash_weights("player_0", 2), two_player_nash(table.meta_game("player_0", 2), priors)[0])


def test_a_zero_sum_meta_game_is_the_zero_sum_form_as_before(tmp_path):
    table = PayoffTable(tmp_path / "payoffs.json", AGENTS, n_episodes=1, seed=0)
    for agent in AGENTS:
        for k in range(2):
            table.register(agent, k, f"m{k}")
    matrix = np.array([[0.5, -1.0], [2.0, 0.25]])
    for (i, j), value in np.ndenumerate(matrix):
        table._pairs[(i, j)] = (value, -value, 0.0, 0.0)
    game = table.meta_game("player_0", 1)
    np.testing.assert_array_equal(game, np.stack([matrix, -matrix]))  # bit for bit: (f_0 - f_1) / 2 = M
    np.testing.assert_array_equal(table.meta_game("player_1", 1), np.stack([-matrix.T, matrix.T]))


# -- NashConv and the CCE gap of known profiles -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "profile, expected",
    [
        ({"player_0": [(0.8 / 3, 1.0)], "player_1": [(0.8 / 3, 1.0)]}, 0.0),  # the Nash equilibrium
        ({"player_0": [(0.0, 1.0)], "player_1": [(0.0, 1.0)]}, 2 * 0.16),  # nobody produces: each forgoes 0.16
        # Firm 0 at its best response 0.3 to firm 1's mean 0.2 (half 0, half 0.4): only firm 1 gains, 0.0625 - 0.
        ({"player_0": [(0.3, 1.0)], "player_1": [(0.0, 0.5), (0.4, 0.5)]}, (0.5 / 2) ** 2 - 0.5 * (0.0 + profit(0.4, 0.3))),
    ],
    ids=["nash", "nothing", "mixed"],
)
def test_exact_nash_conv_of_known_profiles(profile, expected):
    game = cournot()
    space = game.observation_space("player_0")
    averages = {
        agent: MixturePolicy([ConstantPolicy(action(q)) for q, _ in members], [w for _, w in members])
        for agent, members in profile.items()
    }
    found = exact_nash_conv(game, averages, {agent: space for agent in AGENTS}, samples_per_member=3, seed=0)
    assert expected - GRID - 1e-12 <= found <= expected + 1e-12


def test_the_learned_nash_conv_is_each_players_own_gain(tmp_path):
    # Members 0 produce nothing, members 1 their best response 0.4 to that: Eq. 3 of pi_0 is 0.16 for each firm.
    table = market_table(tmp_path / "payoffs.json", [0.0, 0.4])
    result = table_exploitability(table, 0, {agent: np.ones(1) for agent in AGENTS})
    for agent in AGENTS:
        assert result[agent].best_response_return == pytest.approx(0.16, abs=1e-6)
        assert result[agent].average_return == pytest.approx(0.0, abs=1e-9)
    assert result.total == pytest.approx(0.32, abs=1e-6)  # the exact NashConv of (0, 0): a best response is exact here


def test_the_cce_gap_of_a_correlated_joint_is_not_its_marginals(tmp_path):
    # mu draws (0, 0) or (0.4, 0.4), half each: every firm earns 0 under mu, and committing to 0.3 against the other's
    # marginal (mean 0.2) earns 0.3 * 0.3 = 0.09. The product of the marginals earns 0.04, so its NashConv term is 0.05.
    table = market_table(tmp_path / "payoffs.json", [0.0, 0.4, 0.3])
    joint = np.array([[0.5, 0.0], [0.0, 0.5]])
    gap = table_cce_gap(table, 1, joint)
    for agent in AGENTS:
        assert gap[agent].best_response_return == pytest.approx(0.09, abs=1e-6)
        assert gap[agent].average_return == pytest.approx(0.0, abs=1e-9)
    assert gap.total == pytest.approx(0.18, abs=1e-6)
    product = table_exploitability(table, 1, {agent: np.array([0.5, 0.5]) for agent in AGENTS})
    assert product.total == pytest.approx(2 * (0.09 - 0.04), abs=1e-6)
    # The exact CCE gap of the same joint agrees, to the grid's resolution.
    game = cournot()
    members = {agent: [ConstantPolicy(action(0.0)), ConstantPolicy(action(0.4))] for agent in AGENTS}
    spaces = {agent: game.observation_space(agent) for agent in AGENTS}
    assert 0.18 - GRID <= exact_cce_gap(game, joint, members, spaces, 3, seed=0) <= 0.18 + 1e-12
    with pytest.raises(ValueError, match=r"after 1 best responses has shape \(2, 2\), got \(3, 3\)"):
        table_cce_gap(table, 1, np.full((3, 3), 1 / 9))


def test_the_cce_rules_joint_has_the_pools_weights_as_marginals(tmp_path):
    table = market_table(tmp_path / "payoffs.json", [0.0, 0.4, 0.3, 0.8 / 3])
    for solver in (CCESolver(), CCESolver(uniform_mix=0.2)):
        joint = table.joint_solution(solver, 3)
        assert joint.shape == (4, 4) and joint.sum() == pytest.approx(1.0)
        assert cce_gap(table.meta_game("player_0", 3), joint) <= 1e-6 + (0.2 if solver.uniform_mix else 0.0)
        np.testing.assert_allclose(joint.sum(axis=1), table.solution(solver, "player_0", 3), atol=1e-12)
        np.testing.assert_allclose(joint.sum(axis=0), table.solution(solver, "player_1", 3), atol=1e-6)
    with pytest.raises(ValueError, match="gives one strategy per player, not a joint distribution"):
        table.joint_solution(NashSolver(), 3)


# -- the payoff file ---------------------------------------------------------------------------------------------------


def test_a_general_sum_payoff_file_round_trips_and_a_damaged_one_is_refused(tmp_path):
    path = tmp_path / "payoffs.json"
    table = market_table(path, [0.0, 0.4, 0.3])
    written = path.read_bytes()
    loaded = PayoffTable.load(path)
    assert loaded.members == table.members and loaded.missing() == []
    for agent in AGENTS:
        np.testing.assert_array_equal(loaded.meta_game(agent, 2), table.meta_game(agent, 2))
    loaded.save()
    assert path.read_bytes() == written
    data = json.loads(path.read_text())
    for change, match in [
        (lambda d: d["pairs"][4].__setitem__(3, "0.1"), "not a finite number"),
        (lambda d: d["pairs"][4].pop(), r"a pair must be \[i, j, mean_0, mean_1, variance_0, variance_1\]"),
        (lambda d: d["pairs"][4].__setitem__(5, -0.5), "negative variance"),
    ]:
        damaged = json.loads(json.dumps(data))
        change(damaged)
        bad = tmp_path / "damaged.json"
        bad.write_text(json.dumps(damaged))
        with pytest.raises(PayoffTableError, match=match) as error:
            PayoffTable.load(bad)
        assert str(bad) in str(error.value)


# -- the rules that fit a game -----------------------------------------------------------------------------------------


def test_a_rule_that_does_not_fit_the_game_is_refused_naming_those_that_do():
    for weighting in ("nash", "prd", "cce", "fictitious"):
        check_fits(meta_solver(weighting), 2)  # two players, of any sum: every rule
    with pytest.raises(ValueError, match=r"^weighting='nash' solves games of at most 2 players, and this game has 3") as e:
        check_fits(meta_solver("nash"), 3)
    assert "'prd', 'cce'" in str(e.value) and "'nash'" not in str(e.value).split("choose")[1]
    assert "\n" not in str(e.value)
    check_fits(meta_solver("prd"), 3)


def test_a_record_with_a_cce_gap_holds_all_its_terms():
    assert not set(cce_keys(AGENTS)) & set(record_keys(AGENTS))
    record = {key: 0.0 for key in record_keys(AGENTS) + cce_keys(AGENTS)} | {"cce/gap": 0.0123, "cce_gap": 0.004}
    record |= {"cce/player_0/gap": 0.5, "cce/player_1/gap": -0.4877}
    assert headline(record) == (
        "exact CCE gap 0.0040; exploitability 0.0000 (learned lower bound); "
        "CCE gap 0.0123 (learned lower bound; player_0 +0.5000, player_1 -0.4877)"
    )


# -- runs ------------------------------------------------------------------------------------------------------------


def tiny_market_run(save_dir, weighting, n_iterations=2):
    from stable_baselines3 import TD3

    from sb3_difffp.fictitious_play import FictitiousPlay

    return FictitiousPlay(
        env_fn=cournot,
        algo=TD3,
        algo_kwargs=dict(learning_starts=20, policy_kwargs=dict(net_arch=[16])),
        n_iterations=n_iterations,
        br_timesteps=40,
        eval_episodes=4,
        weighting=weighting,
        save_dir=save_dir,
        seed=0,
    )


@pytest.mark.slow
def test_a_nash_run_on_a_market_weights_each_pool_by_the_general_sum_equilibrium(tmp_path):
    fp = tiny_market_run(tmp_path / "run", "nash").learn()
    table = PayoffTable.load(tmp_path / "run" / "payoffs.json")
    assert not is_constant_sum(table.meta_game("player_0", 2))
    priors = [np.array([0.0, 0.5, 0.5])] * 2
    for agent in fp.agents:
        expected = two_player_nash(table.meta_game(agent, 2), priors)[0]
        np.testing.assert_allclose(fp.pools[agent].weights, expected, atol=1e-9)
    for record in fp.history:
        assert set(record_keys(fp.agents)) <= set(record) and "nash_conv" in record
        assert not any(key.startswith("cce") for key in record)
        terms = [record[f"{agent}/exploitability"] for agent in fp.agents]
        assert record["exploitability"] == pytest.approx(sum(terms))


@pytest.mark.slow
def test_a_cce_run_on_a_market_records_the_gap_of_its_joint(tmp_path):
    fp = tiny_market_run(tmp_path / "run", "cce").learn()
    table = PayoffTable.load(tmp_path / "run" / "payoffs.json")
    solver = CCESolver()
    for k, record in enumerate(fp.history):
        assert set(record_keys(fp.agents) + cce_keys(fp.agents) + ["nash_conv", "cce_gap"]) <= set(record)
        expected = table_cce_gap(table, k, table.joint_solution(solver, k))
        assert record["cce/gap"] == pytest.approx(expected.total, abs=1e-9)
        # The exact gap of a joint is at most the NashConv of the product of its marginals (to the solver's tolerance).
        assert 0.0 <= record["cce_gap"] <= record["nash_conv"] + 1e-6
        assert "CCE gap" in headline(record)
    # The folder reopens (its records checked, the CCE gap's terms with them).
    assert tiny_market_run(tmp_path / "run", "cce").iteration == 2


def test_a_zero_sum_tables_file_is_the_format_it_always_was(tmp_path):
    # One pair of a zero-sum game, written as every release before wrote it: the same bytes, no new entry.
    table = PayoffTable(tmp_path / "payoffs.json", AGENTS, n_episodes=2, seed=3)
    for agent in AGENTS:
        table.register(agent, 0, "uniform:3")
    table._pairs[(0, 0)] = (0.25, -0.25, 0.5, 0.5)
    table.save()
    assert (tmp_path / "payoffs.json").read_text() == (
        '{"format": "sb3_difffp.PayoffTable", "version": 1, "agents": ["player_0", "player_1"], "episodes": 2, '
        '"seed": 3, "deterministic": false, "members": {"player_0": ["uniform:3"], "player_1": ["uniform:3"]}, '
        '"pairs": [[0, 0, 0.25, -0.25, 0.5, 0.5]]}\n'
    )
