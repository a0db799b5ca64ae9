"""
Head-to-head tournaments of runs' average policies, in both roles: the paper's Table 1, with bootstrap intervals.

Games pair the seeds of two runs, so the games of one pairing are not independent draws: two games of the same two
seeds share both policies. The intervals resample both levels, the runs' seeds and then the games of each pair of
seeds (:func:`~sb3_difffp.experiments.win_rates.bootstrap_win_rate`); a binomial interval over the games alone would
be too narrow. A game of n >= 3 players plays each run in every seat against each other run filling the other seats
(:mod:`~sb3_difffp.experiments.n_player_tournament`); the functions here serve both.
"""

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sb3_difffp.common.validation import is_int
from sb3_difffp.experiments.n_player_tournament import (
    GamesPlayed,
    field_games_csv,
    field_markdown,
    field_summary,
    field_tournament,
    is_field_rows,
)
from sb3_difffp.experiments.runs import Run, check_distinct_names, game_variant, rows_csv
from sb3_difffp.experiments.win_rates import OUTCOMES, bootstrap_win_rate, check_bootstrap, percent
from sb3_difffp.fictitious_play.distillation import AVERAGES
from sb3_difffp.fictitious_play.evaluation import play_games

RETURN_NOTE = (
    "Ranked by return: {n} of {games} games reported no info['outcome'], and each was won by the higher return, so "
    "these win rates rank by return (a game that decides wins reports info[agent]['outcome'] at its end)."
)
"""The line above a tournament's table whose games, some or all, were decided by the higher return."""


def tournament(
    runs: list[Run],
    n_games: int = 100,
    seed: int = 0,
    deterministic: bool | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    average: str | Sequence[str] = "mixture",
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """
    Head-to-head games of the runs' final average policies, every ordered pair of distinct runs, so each run plays
    both roles. The games of a pairing are spread over every pair of the two runs' seeds in turn (game g plays cell
    ``g mod (m n)`` of the m x n seed pairs), so that seeds of both runs can be resampled. The outcome is the game's
    own (``info["outcome"]``), or by the higher return for a game without outcomes: such games are counted in each
    row's ``decided_by_return``, and :func:`tournament_markdown` says that its win rates then rank by return.

    In a game of n >= 3 players each run plays every seat against each other run in every other seat, and every
    player's return (and wins, where the game reports outcomes) is reported: the rows of
    :func:`~sb3_difffp.experiments.n_player_tournament.field_tournament`, which the other functions here read too.

    :param deterministic: the members play their deterministic actions; ``None`` (default): each run's members play as
        they played in the run (its ``deterministic_members``), which its pool's weights were computed for
    :param env_kwargs: play a variant of the runs' game: these env_kwargs replace theirs (e.g. ``{"track": "oval"}``
        for racing on a track none of them trained on), see :func:`game_variant`
    :param n_resamples: bootstrap resamples of each win rate's interval
        (:func:`~sb3_difffp.experiments.win_rates.bootstrap_win_rate`)
    :param confidence: the intervals' coverage
    :param average: which average policy each run plays: its pools' ``"mixture"``, or the ``"distilled"`` policy of a run
        made with ``average: distilled`` (:meth:`~sb3_difffp.experiments.runs.Run.average_policy`); one for every run,
        or a list of one per run (a run's distilled average against its own mixture: the run twice, by two names)
    :param progress: called with the games played so far and the games in all, once before the first and after each
        pair of seeds' games (``sb3-difffp tournament`` counts them on its heartbeat)
    :raises ValueError: for fewer than two runs, two runs of one name, runs of different games, or a distilled average
        in a game of n >= 3 players (such a run has none)
    :return: for two players, one row per pairing: first, second (run names), first_agent, second_agent, games,
        first_wins, second_wins, draws, the interval of each win rate (``first_win_rate_low``/``_high``, the same for
        second), each side's mean undiscounted return (``first_return``, ``second_return``: the payoff that fictitious
        play's weights are computed for, which a win rate need not follow), ``decided_by_return`` (the games without an
        outcome of their own) and ``records``, the games one by one: (first's seed folder, second's seed folder,
        first's outcome, first's return, second's return)
    """
    if len(runs) < 2:
        raise ValueError(f"A tournament needs at least two runs, got {len(runs)}.")
    check_distinct_names(runs)
    games = {(run.config.game, json.dumps(run.config.env_kwargs, sort_keys=True)) for run in runs}
    if len(games) != 1:
        raise ValueError(f"All runs of a tournament must play the same game with the same env_kwargs, got {sorted(games)}.")
    if not is_int(n_games, 1):
        raise ValueError(f"n_games must be an integer >= 1, got {n_games!r}.")
    check_bootstrap(n_resamples, confidence)
    averages = [average] * len(runs) if isinstance(average, str) else list(average)
    if len(averages) != len(runs) or any(value not in AVERAGES for value in averages):
        raise ValueError(
            f"average must be one of {', '.join(map(repr, AVERAGES))} for every run, or a list of one per run "
            f"({len(runs)} runs), got {average!r}."
        )
    env_fn = game_variant(runs[0].config, env_kwargs) if env_kwargs else runs[0].config.env_fn()
    players = list(env_fn().possible_agents)
    if len(players) > 2:
        return field_tournament(
            runs, env_fn, players, n_games, seed, deterministic, averages, n_resamples, confidence, progress
        )
    first_agent, second_agent = players
    tally = GamesPlayed(n_games * len(runs) * (len(runs) - 1), progress)
    rows = []
    for i, first in enumerate(runs):
        for j, second in enumerate(runs):
            if i == j:
                continue
            modes = {
                first_agent: first.config.deterministic_members if deterministic is None else deterministic,
                second_agent: second.config.deterministic_members if deterministic is None else deterministic,
            }
            m, n = len(first.seed_dirs), len(second.seed_dirs)
            per_cell = np.bincount(np.arange(n_games) % (m * n), minlength=m * n)
            records, by_return = [], 0
            for cell, count in enumerate(per_cell):
                if not count:
                    continue
                a, b = divmod(cell, n)
                # Each pair of seeds plays its own episodes: the same seeds for both orders of the same two runs.
                game_seed = seed + 1000 * cell
                policies = {
                    first_agent: first.average_policy(first.seed_dirs[a], first_agent, game_seed, average=averages[i]),
                    second_agent: second.average_policy(second.seed_dirs[b], second_agent, game_seed + 1, average=averages[j]),
                }
                returns, outcomes = play_games(env_fn, policies, int(count), seed=game_seed, deterministic=modes)
                tally.add(int(count))
                for e in range(count):
                    outcome = outcomes[first_agent][e]
                    if outcome not in OUTCOMES:
                        by_return += 1
                        difference = returns[first_agent][e] - returns[second_agent][e]
                        outcome = "win" if difference > 0 else "loss" if difference < 0 else "draw"
                    records.append(
                        (
                            first.seed_dirs[a].name,
                            second.seed_dirs[b].name,
                            str(outcome),
                            float(returns[first_agent][e]),
                            float(returns[second_agent][e]),
                        )
                    )
            row = {
                "first": first.name,
                "second": second.name,
                "first_agent": first_agent,
                "second_agent": second_agent,
                "games": n_games,
                "first_wins": sum(record[2] == "win" for record in records),
                "second_wins": sum(record[2] == "loss" for record in records),
                "draws": sum(record[2] == "draw" for record in records),
                "first_return": float(np.mean([record[3] for record in records])),
                "second_return": float(np.mean([record[4] for record in records])),
                "decided_by_return": by_return,
            }
            for side, won in (("first", "win"), ("second", "loss")):
                _, low, high = bootstrap_win_rate([records], won, n_resamples=n_resamples, confidence=confidence, seed=seed)
                row[f"{side}_win_rate_low"], row[f"{side}_win_rate_high"] = low, high
            row["records"] = records
            rows.append(row)
    return rows


def role_summary(rows: list[dict[str, Any]], n_resamples: int = 2000, confidence: float = 0.95, seed: int = 0) -> list[dict]:
    """
    Each run's wins in each role, averaged over its opponents (Table 1's comparison of one method against all
    baselines), with the two-level bootstrap interval of :func:`~sb3_difffp.experiments.win_rates.bootstrap_win_rate`
    in which the run's own seeds are drawn once for all its opponents.

    :param rows: a :func:`tournament`'s rows
    :return: one row per run: run, first_agent's win rate as first with its interval, the same as second; for a game
        of n >= 3 players, :func:`~sb3_difffp.experiments.n_player_tournament.field_summary`
    """
    if is_field_rows(rows):
        return field_summary(rows, n_resamples, confidence, seed)
    names = list(dict.fromkeys(row["first"] for row in rows))
    first_agent, second_agent = rows[0]["first_agent"], rows[0]["second_agent"]
    summary = []
    for name in names:
        entry: dict[str, Any] = {"run": name}
        for role, agent, focal, won in (("first", first_agent, 0, "win"), ("second", second_agent, 1, "loss")):
            pairings = [row["records"] for row in rows if row[role] == name]
            rate, low, high = bootstrap_win_rate(pairings, won, focal, n_resamples, confidence, seed)
            entry.update({f"{agent}_win_rate": rate, f"{agent}_win_rate_low": low, f"{agent}_win_rate_high": high})
        summary.append(entry)
    return summary


def tournament_markdown(rows: list[dict[str, Any]], summary: list[dict[str, Any]] | None = None) -> str:
    """
    Table 1's layout: one line per pairing with the first player's and second player's wins (percent of the games
    and the bootstrap interval), draws and both mean returns; then, if given, each run's :func:`role_summary`. For a
    game of n >= 3 players, :func:`~sb3_difffp.experiments.n_player_tournament.field_markdown`.
    """
    if is_field_rows(rows):
        return field_markdown(rows, summary)
    first, second = rows[0]["first_agent"], rows[0]["second_agent"]
    by_return, games = sum(row.get("decided_by_return", 0) for row in rows), sum(row["games"] for row in rows)
    lines = [RETURN_NOTE.format(n=by_return, games=games), ""] if by_return else []
    lines += [
        f"| {first} | {second} | games | {first} wins | {second} wins | draws | mean returns ({first} / {second}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        cells = [
            percent(row[f"{side}_wins"] / row["games"], row[f"{side}_win_rate_low"], row[f"{side}_win_rate_high"])
            for side in ("first", "second")
        ]
        lines.append(
            f"| {row['first']} | {row['second']} | {row['games']} | {cells[0]} | {cells[1]} | "
            f"{100 * row['draws'] / row['games']:.0f} % | {row['first_return']:.2f} / {row['second_return']:.2f} |"
        )
    if summary:
        roles = (first, second)
        lines += [
            "",
            f"| run | wins as {first}, over its opponents | wins as {second}, over its opponents |",
            "|---|---|---|",
        ]
        for entry in summary:
            cells = [percent(*(entry[f"{agent}_win_rate{end}"] for end in ("", "_low", "_high"))) for agent in roles]
            lines.append(f"| {entry['run']} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def tournament_csv(rows: list[dict[str, Any]]) -> str:
    """The tournament's rows as CSV, without the games one by one (:func:`tournament_games_csv`)."""
    return rows_csv([{key: value for key, value in row.items() if key != "records"} for row in rows])


def tournament_games_csv(rows: list[dict[str, Any]]) -> str:
    """
    Every game of the tournament: the two runs, their seed folders, the first player's outcome and both returns (for
    n >= 3 players, :func:`~sb3_difffp.experiments.n_player_tournament.field_games_csv`).
    """
    if is_field_rows(rows):
        return field_games_csv(rows)
    keys = ("first_seed", "second_seed", "outcome", "first_return", "second_return")
    games = [(row["first"], row["second"], record) for row in rows for record in row["records"]]
    return rows_csv([{"first": first, "second": second, **dict(zip(keys, record))} for first, second, record in games])
