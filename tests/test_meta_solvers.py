"""The meta-solver registry: names and labels, options that reach a run's records, and fictitious play with "prd"."""

import json

import numpy as np
import pytest
from conftest import make_fictitious_play
from stable_baselines3 import TD3

from sb3_difffp.fictitious_play.matrix_games import matrix_fictitious_play
from sb3_difffp.fictitious_play.meta_solvers import (
    WEIGHTINGS,
    CCESolver,
    MixingRateSolver,
    NashSolver,
    PRDSolver,
    check_weighting,
    meta_solver,
)
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.settings import FPSettings

ROCK_PAPER_SCISSORS = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


def test_every_meta_solver_is_a_weighting_name():
    assert WEIGHTINGS == ("fictitious", "linear", "self_play", "nash", "prd", "cce")
    assert [type(meta_solver(name)) for name in ("nash", "prd", "cce")] == [NashSolver, PRDSolver, CCESolver]
    assert isinstance(meta_solver("linear"), MixingRateSolver)
    for name in ("prd", "cce"):
        assert FPSettings(weighting=name).weighting == name  # the CLI's --weighting and a config's key take it too


@pytest.mark.parametrize(
    "solver, label",
    [
        (NashSolver(), "nash"),
        (NashSolver(uniform_mix=0.05), "nash(uniform_mix=0.05)"),
        (PRDSolver(iterations=500, gamma=1e-3), "prd(iterations=500, gamma=0.001)"),
        (CCESolver(selection="welfare"), "cce(selection='welfare')"),
    ],
)
def test_a_solvers_label_reads_back_as_the_same_solver(solver, label):
    assert solver.label == label
    again = meta_solver(label)
    assert type(again) is type(solver) and again.options == solver.options
    check_weighting(label)  # a pool manifest's label is a weighting


@pytest.mark.parametrize(
    "weighting, message",
    [
        ("nash(mix=0.1)", "options of 'nash' are uniform_mix"),
        ("prd(iterations=__import__('os'))", "is not valid"),
        ("nashe", "Unknown weighting rule 'nashe'"),
    ],
)
def test_a_bad_name_or_label_is_refused(weighting, message):
    with pytest.raises(ValueError, match=message):
        meta_solver(weighting)


def test_bad_options_are_refused_naming_what_is_allowed():
    with pytest.raises(ValueError, match=r"uniform_mix is a share of uniform weight, in \[0, 1\]"):
        NashSolver(uniform_mix=1.5)
    with pytest.raises(ValueError, match="Unknown CCE selection 'fair'"):
        CCESolver(selection="fair")
    with pytest.raises(ValueError, match="iterations >= 1"):
        PRDSolver(iterations=0)
    with pytest.raises(ValueError, match="pass payoffs=PayoffTable"):
        PRDSolver().weights("player_0", 1)


def test_the_uniform_mix_softens_the_meta_strategies():
    game = np.stack([np.diag([1.0, 2.0]), -np.diag([1.0, 2.0])])
    plain = NashSolver().meta_strategies(game)
    soft = NashSolver(uniform_mix=0.2).meta_strategies(game)
    for x, y in zip(plain, soft):
        np.testing.assert_allclose(y, 0.8 * x + 0.1)


def test_a_solver_with_options_reaches_the_fingerprint():
    fingerprints = [FPSettings(weighting=w).fingerprint({}) for w in ("nash", NashSolver(uniform_mix=0.05))]
    assert fingerprints[1]["weighting"] == "NashSolver(uniform_mix=0.05)" != fingerprints[0]["weighting"]


@pytest.mark.parametrize("weighting", ["prd", "cce", NashSolver(uniform_mix=0.1)], ids=str)
def test_exact_psro_with_each_meta_solver_approaches_the_equilibrium(weighting):
    solver = PRDSolver(iterations=3000, dt=1e-2) if weighting == "prd" else weighting
    curve = matrix_fictitious_play(ROCK_PAPER_SCISSORS, 4, weighting=solver)
    assert curve.shape == (4,) and np.all(curve >= -1e-9)
    # After rock, paper and scissors have all been found, the meta-game's answer is (nearly) uniform.
    assert curve[-1] < 0.25


def test_exact_psro_with_nash_is_unchanged():
    # The Nash meta-solver's curve on rock-paper-scissors: every pure strategy found by iteration 3, then exact.
    np.testing.assert_allclose(matrix_fictitious_play(ROCK_PAPER_SCISSORS, 3, weighting="nash"), [2.0, 1.5, 0.0], atol=1e-7)


@pytest.mark.slow
def test_fictitious_play_with_prd_weights_each_pool_by_its_meta_game(tmp_path):
    solver = PRDSolver(iterations=2000, dt=1e-2)
    fp = make_fictitious_play(tmp_path / "run", algo=TD3, eval_episodes=8, weighting=solver).learn()
    table = PayoffTable.load(tmp_path / "run" / "payoffs.json")
    for agent in fp.agents:
        pool = fp.pools[agent]
        expected = solver.meta_strategies(table.meta_game(agent, 2))[0]
        np.testing.assert_allclose(pool.weights, expected, atol=1e-12)
        assert json.loads(pool.manifest_path.read_text())["weighting"] == solver.label
        # A pool reopened alone reads its solver from the label and solves the same weights from the run's table.
        np.testing.assert_allclose(CheckpointPool.load(pool.directory).weights, expected, atol=1e-12)
    assert json.loads((tmp_path / "run" / "run.json").read_text())["fingerprint"]["weighting"] == repr(solver)
    # Resumed with another solver, the run is refused.
    with pytest.raises(ValueError, match="weighting"):
        make_fictitious_play(tmp_path / "run", algo=TD3, eval_episodes=8, weighting="prd").learn()


@pytest.mark.slow
def test_fictitious_play_with_the_named_prd_runs_end_to_end(tmp_path):
    fp = make_fictitious_play(tmp_path / "run", algo=TD3, eval_episodes=8, weighting="prd", n_iterations=1).learn()
    for pool in fp.pools.values():
        assert pool.weights.shape == (2,) and pool.weights.sum() == pytest.approx(1.0) and pool.weights.min() >= 1e-7
    assert "nash_conv" in fp.history[0]
