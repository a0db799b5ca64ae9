"""The Nash meta-solver: equilibria of known matrix games, the payoff table, and fictitious play with weighting="nash"."""

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import make_fictitious_play
from stable_baselines3 import SAC, TD3

from sb3_difffp.common.predict import seeded_predict
from sb3_difffp.envs.one_shot import OneShotZeroSumGame, hide_and_seek
from sb3_difffp.fictitious_play import (
    CheckpointPool,
    FictitiousPlay,
    PayoffTable,
    matrix_fictitious_play,
    nash_equilibrium,
    seeding,
)
from sb3_difffp.store import ManifestError, PayoffTableError
from sb3_difffp.store.manifest import parameter_hash

RPS = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


# -- the meta-solver on matrix games with known equilibria ------------------------------------------------------------


@pytest.mark.parametrize(
    "matrix, value, row, column",
    [
        (RPS, 0.0, [1 / 3] * 3, [1 / 3] * 3),
        (np.array([[1.0, -1.0], [-1.0, 1.0]]), 0.0, [0.5, 0.5], [0.5, 0.5]),  # matching pennies
        (np.array([[3.0, 1.0, 4.0], [2.0, 0.0, 1.0], [5.0, 2.0, 6.0]]), 2.0, [0, 0, 1], [0, 1, 0]),  # pure saddle
        (np.array([[2.0, -1.0], [-1.0, 1.0]]), 0.2, [0.4, 0.6], [0.4, 0.6]),
    ],
)
def test_nash_equilibrium_of_known_games(matrix, value, row, column):
    found_value, x, y = nash_equilibrium(matrix)
    assert found_value == pytest.approx(value, abs=1e-9)
    np.testing.assert_allclose(x, row, atol=1e-7)
    np.testing.assert_allclose(y, column, atol=1e-7)


def test_ties_are_broken_toward_the_prior():
    # Rows 1 and 2 are the same strategy: every split between them is an equilibrium, and the prior's is chosen.
    matrix = np.array([[1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
    _, x, y = nash_equilibrium(matrix, row_prior=[0.5, 0.5, 0.0])
    np.testing.assert_allclose(x, [0.25, 0.25, 0.5], atol=1e-7)
    np.testing.assert_allclose(y, [0.5, 0.5], atol=1e-7)
    _, x, _ = nash_equilibrium(matrix, row_prior=[0.0, 1.0, 0.0])
    np.testing.assert_allclose(x, [0.0, 0.5, 0.5], atol=1e-7)
    # A constant game: every strategy is an equilibrium, so the priors themselves.
    _, x, y = nash_equilibrium(np.zeros((3, 2)), [0.0, 0.5, 0.5], [1.0, 0.0])
    np.testing.assert_allclose(x, [0.0, 0.5, 0.5], atol=1e-7)
    np.testing.assert_allclose(y, [1.0, 0.0], atol=1e-7)
    with pytest.raises(ValueError, match="row_prior must be a probability vector of 3 entries"):
        nash_equilibrium(matrix, row_prior=[0.5, 0.5])


def test_psro_on_the_grid_reaches_the_equilibrium_of_hide_and_seek():
    # Exact best responses: with the Nash meta-solver the average is the equilibrium from the third iteration (the
    # seeker's uniform start, then the two extreme hiding places), where fictitious play is still at 0.5 after ten.
    matrix = hide_and_seek().payoff_matrix()
    nash = matrix_fictitious_play(matrix, 6, weighting="nash")
    np.testing.assert_allclose(nash, [1.0, 0.749, 0.0, 0.0, 0.0, 0.0], atol=2e-3)
    alternating = matrix_fictitious_play(matrix, 3, weighting="nash", update="alternating")
    assert alternating[0] < 0.7 and np.all(alternating[1:] < 1e-6)
    assert matrix_fictitious_play(matrix, 10)[-1] == pytest.approx(0.5, abs=0.01)


# -- the payoff table ------------------------------------------------------------------------------------------------


class Constant:
    """A policy that always plays one action."""

    def __init__(self, action: float):
        self.action = np.array([action], dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        rows = np.asarray(observation).reshape(-1, 1).shape[0]
        return np.repeat(self.action[None], rows, axis=0), None


def rock_paper_scissors() -> OneShotZeroSumGame:
    """Rock-paper-scissors on [-1, 1]: the actions -0.67, 0 and 0.67 are rock, paper and scissors."""

    def payoff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        i, j = (np.digitize(x[:, 0], [-1 / 3, 1 / 3]) for x in (a, b))
        return RPS[i, j]

    return OneShotZeroSumGame(payoff, name="rock_paper_scissors")


MOVES = [Constant(-0.67), Constant(0.0), Constant(0.67)]


def rps_table(path: Path) -> PayoffTable:
    table = PayoffTable(path, ["player_0", "player_1"], n_episodes=2, seed=0)
    for agent in table.agents:
        for position, name in enumerate(["rock", "paper", "scissors"]):
            table.register(agent, position, name)
    assert table.play(rock_paper_scissors, lambda agent, position: MOVES[position]) == 9
    return table


def test_the_table_solves_the_meta_game_of_its_members(tmp_path):
    table = rps_table(tmp_path / "payoffs.json")
    means, variances = table.block("player_1", 3, 3)
    np.testing.assert_array_equal(means, -RPS.T)  # player 1's returns, its members as rows
    np.testing.assert_array_equal(variances, 0.0)
    for agent in table.agents:
        np.testing.assert_allclose(table.nash_weights(agent, 2), [1 / 3] * 3, atol=1e-7)
        np.testing.assert_allclose(table.nash_weights(agent, 1), [0.0, 1.0], atol=1e-7)  # paper beats rock
        np.testing.assert_allclose(table.nash_weights(agent, 0), [1.0])
    # Saved and read back: the same pairs, the same weights.
    loaded = PayoffTable.load(tmp_path / "payoffs.json")
    assert loaded.members == table.members and loaded.missing() == []
    np.testing.assert_array_equal(loaded.nash_weights("player_0", 2), table.nash_weights("player_0", 2))
    assert loaded.play(rock_paper_scissors, lambda agent, position: MOVES[position]) == 0  # never played again


def test_a_new_member_plays_only_its_own_pairs(tmp_path):
    table = PayoffTable(tmp_path / "payoffs.json", ["player_0", "player_1"], n_episodes=2, seed=0)
    for agent in table.agents:
        table.register(agent, 0, "rock")
    assert table.play(rock_paper_scissors, lambda agent, position: MOVES[position]) == 1
    table.register("player_0", 1, "paper")
    assert table.missing() == [(1, 0)]
    # The first player's newest member meets one member fewer (alternating updates): its weights are still solved.
    assert table.play(rock_paper_scissors, lambda agent, position: MOVES[position]) == 1
    np.testing.assert_allclose(table.nash_weights("player_0", 1), [0.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(table.nash_weights("player_1", 0), [1.0])


def test_bad_tables_are_refused(tmp_path):
    table = rps_table(tmp_path / "payoffs.json")
    with pytest.raises(PayoffTableError, match="lists another member of 'player_0' for iteration 1"):
        table.register("player_0", 1, "lizard")
    with pytest.raises(PayoffTableError, match="so the next is iteration 3"):
        table.register("player_0", 5, "spock")
    with pytest.raises(PayoffTableError, match="members of its pool, in order"):
        table.check_pool("player_0", ["rock", "scissors", "paper"])
    with pytest.raises(PayoffTableError, match="was made for the players"):
        PayoffTable.open(tmp_path / "payoffs.json", ["player_0", "player_1"], n_episodes=5, seed=0)

    data = json.loads((tmp_path / "payoffs.json").read_text())
    for change, match in [
        (lambda d: d.update(format="other"), "is not a payoff table"),
        (lambda d: d["pairs"][0].__setitem__(2, float("nan")), "not a finite number"),
        (lambda d: d["pairs"][0].__setitem__(0, 7), "names no pair of listed members"),
        (lambda d: d["pairs"][0].__setitem__(4, -1.0), "negative variance"),
        (lambda d: d.pop("members"), "missing entry 'members'"),
    ]:
        damaged = json.loads(json.dumps(data))
        change(damaged)
        path = tmp_path / "damaged.json"
        path.write_text(json.dumps(damaged))
        with pytest.raises(PayoffTableError, match=match) as error:
            PayoffTable.load(path)
        assert str(path) in str(error.value)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(PayoffTableError, match=r"broken\.json is not valid JSON"):
        PayoffTable.load(tmp_path / "broken.json")


def test_a_table_that_is_not_zero_sum_is_solved_as_the_general_sum_game_it_is(tmp_path):
    table = rps_table(tmp_path / "payoffs.json")
    np.testing.assert_array_equal(table.meta_game("player_0", 2), np.stack([RPS, -RPS]))  # zero-sum: [M, -M]
    data = json.loads((tmp_path / "payoffs.json").read_text())
    data["pairs"][1][3] += 0.5  # player 1's return of one pair no longer the negative of player 0's
    (tmp_path / "payoffs.json").write_text(json.dumps(data))
    general = PayoffTable.load(tmp_path / "payoffs.json")
    theirs = -RPS.copy()
    theirs[0, 1] += 0.5
    np.testing.assert_array_equal(general.meta_game("player_0", 2), np.stack([RPS, theirs]))  # each player's own
    assert general.nash_weights("player_0", 2).sum() == pytest.approx(1.0)
    # The table as played is zero-sum: the same weights solve.
    np.testing.assert_allclose(table.nash_weights("player_0", 2), [1 / 3] * 3, atol=1e-7)


def test_unplayed_pairs_are_refused(tmp_path):
    table = PayoffTable(tmp_path / "payoffs.json", ["player_0", "player_1"], n_episodes=2, seed=0)
    for agent in table.agents:
        table.register(agent, 0, "rock")
        table.register(agent, 1, "paper")
    with pytest.raises(PayoffTableError, match="has not played player_0's members"):
        table.nash_weights("player_0", 1)
    with pytest.raises(PayoffTableError, match="has not played player_0's member 0 against player_1's member 0"):
        table.block("player_0", 2, 2)


# -- fictitious play with weighting="nash" -----------------------------------------------------------------------------


def make_nash_fp(save_dir: Path, **overrides: Any) -> FictitiousPlay:
    return make_fictitious_play(save_dir, **{"algo": TD3, "eval_episodes": 8, "weighting": "nash", **overrides})


def pool_state(save_dir: Path) -> dict[str, list[tuple]]:
    return {
        agent: [(m.iteration, m.param_hash, m.weight) for m in CheckpointPool.load(save_dir / "pools" / agent).members]
        for agent in ("player_0", "player_1")
    }


def test_nash_weights_are_the_meta_game_equilibrium(tmp_path):
    fp = make_nash_fp(tmp_path / "run").learn()
    table = PayoffTable.load(tmp_path / "run" / "payoffs.json")
    assert table.missing() == [] and [len(ids) for ids in table.members.values()] == [3, 3]
    for index, agent in enumerate(fp.agents):
        pool = fp.pools[agent]
        assert table.members[agent] == pool.member_ids()
        assert table.members[agent][1:] == [parameter_hash(pool.policy(i)) for i in (1, 2)]
        # The weights are player i's equilibrium strategy of the 3 x 3 meta-game, payoff (f_i - f_-i) / 2.
        own = table.block(agent, 3, 3)[0]
        other = table.block(fp.agents[1 - index], 3, 3)[0].T
        _, expected, _ = nash_equilibrium((own - other) / 2, [0, 0.5, 0.5], [0, 0.5, 0.5])
        np.testing.assert_allclose(pool.weights, expected, atol=1e-9)
        # The manifest shows them; a pool reopened alone solves them again from the run's table.
        stored = json.loads((pool.manifest_path).read_text())["members"]
        np.testing.assert_allclose([m["weight"] for m in stored], expected, atol=1e-9)
        np.testing.assert_allclose(CheckpointPool.load(pool.directory).weights, expected, atol=1e-9)
    # Eq. 3 of the first profile from the table: the uniform members' pair and each best response against them.
    first = fp.history[0]
    for agent in fp.agents:
        means = table.block(agent, 2, 1)[0]
        assert first[f"{agent}/best_response_return"] == pytest.approx(means[1, 0])
        assert first[f"{agent}/average_return"] == pytest.approx(means[0, 0])
    assert "nash_conv" in first


def test_nash_weights_are_not_read_from_the_manifest(tmp_path):
    make_nash_fp(tmp_path / "run").learn()
    expected = pool_state(tmp_path / "run")
    manifest = tmp_path / "run" / "pools" / "player_0" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["members"][0]["weight"], data["members"][1]["weight"] = 1.0, 0.0  # edited, still a probability vector
    data["members"][2]["weight"] = 0.0
    manifest.write_text(json.dumps(data))
    assert pool_state(tmp_path / "run") == expected
    # Without the table the weights cannot be solved: refused, naming the file.
    (tmp_path / "run" / "payoffs.json").rename(tmp_path / "payoffs.json")
    with pytest.raises(ManifestError, match=r"there is no .*payoffs\.json"):
        CheckpointPool.load(tmp_path / "run" / "pools" / "player_0")


@pytest.mark.slow
@pytest.mark.parametrize("update", ["simultaneous", "alternating"])
def test_a_nash_run_resumes_to_the_identical_pools(tmp_path, update):
    make_nash_fp(tmp_path / "whole", update=update).learn()
    make_nash_fp(tmp_path / "parts", update=update, n_iterations=1).learn()
    make_nash_fp(tmp_path / "parts", update=update).learn()
    assert pool_state(tmp_path / "parts") == pool_state(tmp_path / "whole")
    history = [json.loads((tmp_path / name / "history.json").read_text()) for name in ("whole", "parts")]
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in history[0]] == [
        {k: v for k, v in r.items() if k != "seconds"} for r in history[1]
    ]
    # A table lost with the run is played again from its pairs' seeds: the same returns, so the same weights.
    shutil.copytree(tmp_path / "whole", tmp_path / "lost")
    (tmp_path / "lost" / "payoffs.json").unlink()
    fp = make_nash_fp(tmp_path / "lost", update=update)
    assert fp.payoffs.missing() == [] and (tmp_path / "lost" / "payoffs.json").is_file()
    assert pool_state(tmp_path / "lost") == pool_state(tmp_path / "whole")


def test_nash_on_a_general_sum_game_is_accepted(tmp_path):
    pytest.importorskip("highway_env")
    from sb3_difffp.envs.racing import parallel_env

    # Racing's default reward is general-sum: 'nash' solves its meta-games as they are.
    assert FictitiousPlay(parallel_env, SAC, weighting="nash", save_dir=tmp_path, _init_run_folder=False).agents
    with pytest.raises(ValueError, match="weighting is 'nahs': choose one of fictitious, linear, self_play, nash"):
        FictitiousPlay(hide_and_seek, SAC, weighting="nahs", save_dir=tmp_path)


def test_deterministic_members_play_their_deterministic_actions(tmp_path):
    fp = make_nash_fp(tmp_path / "run", n_iterations=1, deterministic_members=True).learn()
    table = PayoffTable.load(tmp_path / "run" / "payoffs.json")
    assert table.deterministic is True
    zero = np.zeros((1, 1), dtype=np.float32)
    a, b = (fp.pools[agent].policy(1).predict(zero, deterministic=True)[0] for agent in fp.agents)
    # Best response against best response: one pure profile, the same return in every game.
    means, variances = table.block("player_0", 2, 2)
    assert means[1, 1] == pytest.approx(float(hide_and_seek().payoff(a.reshape(1, -1), b.reshape(1, -1))[0]), abs=1e-6)
    assert variances[1, 1] == pytest.approx(0.0, abs=1e-12)
    # The uniform initial members stay uniform: two independent uniform draws per game (E|a - b| = 2/3), not one
    # point each (when both pools drew the same points from one seed, every game gave 0).
    assert variances[0, 0] > 0.01 and 0.3 < means[0, 0] < 1.0
    # The exact NashConv of the updated profile: each best response a point mass at its deterministic action.
    game = hide_and_seek()
    samples = {}
    for index, agent in enumerate(fp.agents):
        mixture = fp.pools[agent].mixture()
        actions, weights = [], []
        for position, (member, weight) in enumerate(zip(mixture.policies, mixture.weights)):
            observation = np.zeros((fp.eval_episodes, 1), dtype=np.float32)
            seed = seeding.exact_sample_seed(fp.seed, index, position)
            actions.append(seeded_predict(member, observation, seed, deterministic=True)[0].reshape(-1, 1))
            weights.append(np.full(fp.eval_episodes, weight / fp.eval_episodes))
        samples[agent] = (np.concatenate(actions), np.concatenate(weights))
    (x, wx), (y, wy) = samples.values()
    assert fp.history[0]["nash_conv"] == pytest.approx(game.nash_conv(x, y, wx, wy))
    # Another choice of actions is another run.
    with pytest.raises(ValueError, match="deterministic_members"):
        make_nash_fp(tmp_path / "run", n_iterations=1)
