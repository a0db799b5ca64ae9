"""Tournaments over several seeds: every pair of seeds plays, and win rates get two-level bootstrap intervals."""

import importlib
import re

import numpy as np
import pytest
import test_experiments

from sb3_difffp.cli import main
from sb3_difffp.experiments import load_run, run_experiment, tournament
from sb3_difffp.experiments.tournament import bootstrap_win_rate, role_summary
from sb3_difffp.fictitious_play.evaluation import play_games

# The module, not the function the package exports under the same name.
tournament_module = importlib.import_module("sb3_difffp.experiments.tournament")

# The experiment tests' tiny config, on two seeds: the tournament's players.
TINY = dict(test_experiments.TINY, n_iterations=1, br_timesteps=30, eval_episodes=2, seeds=[0, 1])


def games(cells: dict[tuple[str, str], list[str]]) -> list[tuple[str, str, str]]:
    return [(a, b, outcome) for (a, b), outcomes in cells.items() for outcome in outcomes]


def test_win_rate_of_games_that_all_agree_has_no_spread():
    records = games({("s0", "t0"): ["win"] * 5, ("s1", "t0"): ["win"] * 5})
    assert bootstrap_win_rate([records], "win") == (1.0, 1.0, 1.0)
    assert bootstrap_win_rate([records], "loss") == (0.0, 0.0, 0.0)


def test_seeds_that_disagree_widen_the_interval_beyond_the_binomial():
    # Half the games won either way: within each pair of seeds (narrow), or by one seed of the two (wide).
    mixed = games({("s0", "t0"): ["win", "loss"] * 25, ("s1", "t0"): ["win", "loss"] * 25})
    split = games({("s0", "t0"): ["win"] * 50, ("s1", "t0"): ["loss"] * 50})
    rate, low, high = bootstrap_win_rate([mixed], n_resamples=4000)
    assert rate == 0.5 and 0.38 < low < 0.45 and 0.55 < high < 0.62  # the binomial's 0.5 +- 0.1
    rate, low, high = bootstrap_win_rate([split], n_resamples=4000)
    # Two seeds drawn with replacement: both s0 (rate 1) or both s1 (rate 0) a quarter of the time each.
    assert rate == 0.5 and (low, high) == (0.0, 1.0)
    assert bootstrap_win_rate([split], seed=3) == bootstrap_win_rate([split], seed=3)


def test_several_pairings_draw_the_shared_runs_seeds_once():
    # The shared run's seed s0 wins every game against both opponents, s1 none: drawn once for both pairings, the
    # mean over the opponents is 0 or 1 whenever both draws are the same seed; drawn apart it could not be.
    first = games({("s0", "a0"): ["win"] * 10, ("s1", "a0"): ["loss"] * 10})
    second = games({("s0", "b0"): ["win"] * 10, ("s1", "b0"): ["loss"] * 10})
    rate, low, high = bootstrap_win_rate([first, second], n_resamples=4000)
    assert rate == 0.5 and (low, high) == (0.0, 1.0)
    # As the records' second run (focal=1): its outcome is the first's loss.
    swapped = [[(b, a, {"win": "loss", "loss": "win"}[o]) for a, b, o in records] for records in (first, second)]
    assert bootstrap_win_rate(swapped, "loss", focal=1, n_resamples=4000) == (rate, low, high)


def test_role_summary_averages_over_opponents():
    def row(first, second, outcomes):
        return {"first": first, "second": second, "first_agent": "ego", "second_agent": "adversary", "records": outcomes}

    rows = [
        row("a", "b", games({("s0", "s0"): ["win"] * 4})),
        row("a", "c", games({("s0", "s0"): ["draw"] * 4})),
        row("b", "a", games({("s0", "s0"): ["loss"] * 4})),
        row("c", "a", games({("s0", "s0"): ["loss", "loss", "win", "win"]})),
        row("b", "c", games({("s0", "s0"): ["win"] * 4})),
        row("c", "b", games({("s0", "s0"): ["win"] * 4})),
    ]
    summary = {entry["run"]: entry for entry in role_summary(rows)}
    assert summary["a"]["ego_win_rate"] == 0.5  # 1 against b, 0 against c
    assert summary["a"]["adversary_win_rate"] == 0.75  # 1 against b's ego, 0.5 against c's
    assert summary["b"]["adversary_win_rate"] == 0.0


def test_bad_bootstrap_arguments_are_refused():
    records = games({("s0", "t0"): ["win"]})
    with pytest.raises(ValueError, match=r"outcome must be one of \('win', 'loss', 'draw'\), got 'won'"):
        bootstrap_win_rate([records], "won")
    with pytest.raises(ValueError, match="focal must be 0"):
        bootstrap_win_rate([records], focal=2)
    with pytest.raises(ValueError, match="at least one pairing, each with at least one game"):
        bootstrap_win_rate([records, []])
    with pytest.raises(ValueError, match=r"n_resamples must be an integer >= 1, got 0"):
        bootstrap_win_rate([records], n_resamples=0)
    with pytest.raises(ValueError, match=r"confidence must be a number strictly between 0 and 1, got 1\.5"):
        bootstrap_win_rate([records], confidence=1.5)


@pytest.fixture(scope="module")
def two_seed_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("two_seeds")
    run_experiment(TINY, root / "td3")
    run_experiment(dict(TINY, algo="sac", deterministic_members=True), root / "sac")
    return [load_run(root / "td3"), load_run(root / "sac")]


def test_every_pair_of_seeds_plays(two_seed_runs):
    rows = tournament(two_seed_runs, n_games=10, seed=2, n_resamples=50)
    for row in rows:
        pairs = [(a, b) for a, b, *_ in row["records"]]
        # 10 games over 2 x 2 pairs of seeds: 3, 3, 2 and 2.
        assert sorted(pairs.count(pair) for pair in set(pairs)) == [2, 2, 3, 3]
        assert {a for a, _ in pairs} == {b for _, b in pairs} == {"seed0", "seed1"}
        assert row["first_wins"] + row["second_wins"] + row["draws"] == 10


def test_each_run_plays_its_members_as_it_did_in_the_run(two_seed_runs, monkeypatch):
    seen = []

    def recording(env_fn, policies, n_episodes, seed=0, deterministic=False):
        seen.append(dict(deterministic))
        return play_games(env_fn, policies, n_episodes, seed, deterministic)

    monkeypatch.setattr(tournament_module, "play_games", recording)
    tournament(two_seed_runs, n_games=4, n_resamples=10)
    # td3's run had stochastic members, sac's pure ones: td3 as the first player, then sac as the first.
    assert seen[:4] == [{"player_0": False, "player_1": True}] * 4
    assert seen[4:] == [{"player_0": True, "player_1": False}] * 4
    seen.clear()
    tournament(two_seed_runs, n_games=4, n_resamples=10, deterministic=False)
    assert all(not any(modes.values()) for modes in seen)


def test_progress_counts_the_games_played_up_to_all_of_them(two_seed_runs, monkeypatch, capsys):
    counts = []
    tournament(two_seed_runs, n_games=10, n_resamples=10, progress=lambda played, total: counts.append((played, total)))
    # Two ordered pairings of 10 games, each over 2 x 2 pairs of seeds (3, 3, 2, 2 games): a count after each pair.
    assert counts == [(0, 20), (3, 20), (6, 20), (8, 20), (10, 20), (13, 20), (16, 20), (18, 20), (20, 20)]
    # The command's heartbeat says how many of them are played.
    monkeypatch.setattr("sb3_difffp.common.progress.HEARTBEAT_SECONDS", 0.001)
    folders = [str(run.seed_dirs[0].parent) for run in two_seed_runs]
    assert main(["tournament", *folders, "--games", "10", "--resamples", "10"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("sb3-difffp tournament: ")]
    done = [int(found.group(1)) for line in lines if (found := re.search(r": (\d+) of 20 games done \(\d+ %\), ", line))]
    assert done and done == sorted(done), lines


def test_play_games_refuses_a_per_player_mode_without_every_player(two_seed_runs):
    env_fn = two_seed_runs[0].config.env_fn()
    run = two_seed_runs[0]
    policies = {agent: run.average_policy(run.seed_dirs[0], agent, 0) for agent in ("player_0", "player_1")}
    with pytest.raises(ValueError, match=r"deterministic names players \['player_0'\]: give one bool per player"):
        play_games(env_fn, policies, 1, deterministic={"player_0": True})
    returns, _ = play_games(env_fn, policies, 3, deterministic={"player_0": False, "player_1": False})
    assert np.array_equal(returns["player_0"], play_games(env_fn, policies, 3)[0]["player_0"])
