"""Tournaments of a game of three players: each run in every seat of a 3-firm Cournot market, the other seats another's."""

import csv
import importlib
import io

import numpy as np
import pytest
import test_n_player_fp

from sb3_difffp.cli import main
from sb3_difffp.experiments import load_run, run_experiment, tournament, tournament_csv, tournament_markdown
from sb3_difffp.experiments.tournament import role_summary, tournament_games_csv
from sb3_difffp.fictitious_play.evaluation import play_games

AGENTS = ["player_0", "player_1", "player_2"]
# The market's defaults: price a - b Q at zero output a, marginal cost c, the largest quantity (a - c) / b.
A, B, C = 1.0, 1.0, 0.2
Q_MAX = (A - C) / B

# The three-firm run of the n-player tests, one iteration long. Self-play keeps only the latest best response in each
# average, and pure members play one quantity each: every game of a profile plays the same three quantities.
MARKET = dict(test_n_player_fp.MARKET_CONFIG, n_iterations=1, eval_episodes=1, weighting="self_play")
MARKET["deterministic_members"] = True

field_module = importlib.import_module("sb3_difffp.experiments.n_player_tournament")


@pytest.fixture(scope="module")
def markets(tmp_path_factory):
    """Two tiny results folders of the 3-firm market: ``a`` with two seeds, ``b`` with one."""
    root = tmp_path_factory.mktemp("markets")
    run_experiment(dict(MARKET, seeds=[0, 1]), root / "a")
    run_experiment(dict(MARKET, seeds=[2]), root / "b")
    return root


@pytest.fixture(scope="module")
def played(markets):
    """The two runs and their tournament: two games per entrant, seat and field."""
    runs = [load_run(markets / "a"), load_run(markets / "b")]
    return runs, tournament(runs, n_games=2, seed=1, n_resamples=20)


@pytest.fixture(scope="module")
def quantities(played) -> dict[tuple[str, str], dict[str, float]]:
    """
    Per run and seed folder, each firm's quantity: its one member's deterministic action, mapped onto [0, q_max].
    """
    found: dict[tuple[str, str], dict[str, float]] = {}
    for run in played[0]:
        for seed_dir in run.seed_dirs:
            for agent in AGENTS:
                (member,) = run.average_policy(seed_dir, agent, 0).policies
                action, _ = member.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)
                quantity = Q_MAX * (float(np.clip(action[0, 0], -1.0, 1.0)) + 1.0) / 2.0
                found.setdefault((run.name, seed_dir.name), {})[agent] = quantity
    return found


def profit(q: list[float], i: int) -> float:
    """Firm i's Cournot profit, q_i (a - b sum_j q_j - c)."""
    return q[i] * (A - B * sum(q) - C)


def cournot_returns(quantities, entrant: str, seat: str, field: str, entrant_seed: str, field_seed: str) -> list[float]:
    """Every firm's profit in one game: the entrant's firm in its seat, the field's firms in the others."""
    q = [quantities[(entrant, entrant_seed) if agent == seat else (field, field_seed)][agent] for agent in AGENTS]
    return [profit(q, i) for i in range(len(AGENTS))]


def test_every_players_return_is_the_cournot_profit_of_the_played_quantities(played, quantities):
    _, rows = played
    assert [(row["entrant"], row["seat"], row["field"]) for row in rows] == [
        (entrant, seat, field) for entrant, field in (("a", "b"), ("b", "a")) for seat in AGENTS
    ]
    assert quantities["a", "seed0"] != quantities["b", "seed2"]  # the seats tell the runs apart
    for row in rows:
        assert row["games"] == len(row["records"]) == row["no_outcome"] == 2
        assert "player_0_wins" not in row  # the market decides no winner: returns only
        for entrant_seed, field_seed, *outcomes_and_returns in row["records"]:
            assert outcomes_and_returns[:3] == ["", "", ""]
            expected = cournot_returns(quantities, row["entrant"], row["seat"], row["field"], entrant_seed, field_seed)
            assert outcomes_and_returns[3:] == pytest.approx(expected, rel=1e-5, abs=1e-7)
        for k, agent in enumerate(AGENTS):
            assert row[f"{agent}_return"] == pytest.approx(np.mean([record[5 + k] for record in row["records"]]))
    # a's two seeds share its rows' games, one each; b has one seed.
    assert [record[:2] for record in rows[0]["records"]] == [("seed0", "seed2"), ("seed1", "seed2")]
    assert [record[:2] for record in rows[3]["records"]] == [("seed2", "seed0"), ("seed2", "seed1")]

    summary = role_summary(rows, n_resamples=20)
    for entry in summary:
        for agent in AGENTS:
            mine = [row[f"{agent}_return"] for row in rows if row["entrant"] == entry["run"] and row["seat"] == agent]
            assert entry[f"{agent}_return"] == pytest.approx(np.mean(mine))
    lines = tournament_markdown(rows, summary).splitlines()
    assert lines[3] == "| entrant | seat | field | games | mean returns (player_0 / player_1 / player_2) |"
    assert "none of the 12 games reported an info['outcome']" in lines[1]
    assert len(lines) == 3 + 2 + 6 + 1 + 2 + 2


def test_the_cli_plays_the_cournot_profits_and_writes_the_librarys_tables(markets, played, quantities, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["tournament", str(markets / "a"), str(markets / "b"), "--games", "2", "--resamples", "20", "--seed", "3"]
    assert main([*args, "--out", str(out)]) == 0
    runs, _ = played
    rows = tournament(runs, n_games=2, seed=3, n_resamples=20)
    table = tournament_markdown(rows, role_summary(rows, n_resamples=20, seed=3))
    assert (out / "tournament.md").read_text() == table and table in capsys.readouterr().out
    assert (out / "tournament.csv").read_bytes() == tournament_csv(rows).encode()
    written = list(csv.DictReader(io.StringIO(tournament_csv(rows))))
    assert [float(line["player_1_return"]) for line in written] == [row["player_1_return"] for row in rows]
    assert (out / "games.csv").read_bytes() == tournament_games_csv(rows).encode()
    games = tournament_games_csv(rows)
    assert games.splitlines()[0] == (
        "entrant,seat,field,entrant_seed,field_seed,player_0_outcome,player_1_outcome,player_2_outcome,"
        "player_0_return,player_1_return,player_2_return"
    )
    assert len(games.splitlines()) == 1 + 6 * 2
    for game in csv.DictReader(io.StringIO(games)):
        keys = ("entrant", "seat", "field", "entrant_seed", "field_seed")
        expected = cournot_returns(quantities, *(game[key] for key in keys))
        assert [float(game[f"{agent}_return"]) for agent in AGENTS] == pytest.approx(expected, rel=1e-5, abs=1e-7)


def test_outcomes_give_every_players_win_rate(played, monkeypatch):
    def highest_wins(env_fn, policies, n_episodes, seed=0, deterministic=False):
        # The same games, now deciding a winner: the firm of the highest profit wins, the others lose.
        returns, outcomes = play_games(env_fn, policies, n_episodes, seed, deterministic)
        best = np.argmax(np.stack([returns[agent] for agent in AGENTS]), axis=0)
        for k, agent in enumerate(AGENTS):
            outcomes[agent] = np.where(best == k, "win", "loss").astype(object)
        return returns, outcomes

    runs, plain = played
    monkeypatch.setattr(field_module, "play_games", highest_wins)
    rows = tournament(runs, n_games=2, seed=1, n_resamples=20)
    for row, before in zip(rows, plain):
        assert row["no_outcome"] == 0 and sum(row[f"{agent}_wins"] for agent in AGENTS) == 2
        for k, agent in enumerate(AGENTS):
            assert row[f"{agent}_return"] == before[f"{agent}_return"]  # the same seed plays the same games
            won = sum(max(record[5:8]) == record[5 + k] for record in row["records"])
            assert row[f"{agent}_wins"] == won
            assert row[f"{agent}_win_rate_low"] <= won / 2 <= row[f"{agent}_win_rate_high"]
    summary = role_summary(rows, n_resamples=20)
    entry = summary[0]
    seat_rows = [row for row in rows if row["entrant"] == "a" and row["seat"] == "player_2"]
    assert entry["player_2_win_rate"] == pytest.approx(np.mean([row["player_2_wins"] / 2 for row in seat_rows]))
    header = tournament_markdown(rows, summary).splitlines()[2]
    assert header == (
        "| entrant | seat | field | games | player_0 wins | player_1 wins | player_2 wins | "
        "mean returns (player_0 / player_1 / player_2) |"
    )
    assert "wins as player_0, over its fields" in tournament_markdown(rows, summary)


def test_progress_counts_every_entrant_seat_and_fields_games(markets):
    counts = []
    runs = [load_run(markets / "a"), load_run(markets / "b")]
    tournament(runs, n_games=2, seed=1, n_resamples=20, progress=lambda played, total: counts.append((played, total)))
    # 2 entrants x 3 seats x 1 field x 2 games = 12; a's 2 seeds against b's 1: one game per pair of seeds.
    assert counts == [(played, 12) for played in range(13)]


def test_a_distilled_average_is_refused_in_one_line_naming_the_mixture(markets, played, capsys):
    runs, _ = played
    message = r"average='distilled' is for two-player games; a tournament of 3 players plays every run's mixture"
    with pytest.raises(ValueError, match=message):
        tournament(runs, n_games=1, average="distilled")
    with pytest.raises(ValueError, match=message):
        tournament(runs, n_games=1, average=["mixture", "distilled"])
    assert main(["tournament", str(markets / "a"), str(markets / "b"), "--games", "1", "--average", "distilled"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "(average='mixture', --average mixture)" in err
