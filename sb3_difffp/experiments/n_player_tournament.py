"""
Tournaments of a game of n >= 3 players: the entrant under test in one seat, every other seat from one other run.

A two-player tournament plays every ordered pair of runs, so each run meets each other run in both roles. With n
seats the same comparison is the *entrant* in one seat against a *field*: one other run, whose average strategies fill
every other seat (each seat with that run's own player of the seat, as fictitious play's opponent wrapper fills every
other seat from its own player's pool). Every entrant plays every seat against every field, so a run's return per
seat is read against each other run as in the two-player table; with n = 2 these are exactly the two-player games.
Profiles of three or more different runs are not played: each row compares two runs, and its games spread over the
pairs of their seeds, which the intervals resample (:func:`~sb3_difffp.experiments.win_rates.bootstrap_win_rate`).

Every player's mean undiscounted return is reported per row, and every player's wins where the game reports an
outcome (``info[agent]["outcome"]``); a game without outcomes is not ranked by return here (with three or more
players a higher return need not mean a win), so its tables give returns only.
"""

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.experiments.runs import Run, rows_csv
from sb3_difffp.experiments.win_rates import OUTCOMES, bootstrap_win_rate, percent
from sb3_difffp.fictitious_play.evaluation import play_games

RETURNS_ONLY_NOTE = (
    "Returns only: none of the {games} games reported an info['outcome'], so no win rates are given (a game that "
    "decides wins reports info[agent]['outcome'] at its end)."
)
"""The line above an n-player tournament's tables when the game decides no winner."""
UNDECIDED_NOTE = "{n} of {games} games reported no info['outcome'] for any player: they count as nobody's win."
"""The line above an n-player tournament's tables when some of its games, not all, decided no winner."""
LAYOUT_NOTE = "Each row: the entrant's average strategy in its seat, every other seat the field's."


def is_field_rows(rows: list[dict[str, Any]]) -> bool:
    """Whether ``rows`` are an n-player tournament's (:func:`field_tournament`), not a two-player one's."""
    return bool(rows) and "entrant" in rows[0]


class GamesPlayed:
    """A tournament's games played so far, told to its ``progress`` callback (played, in all) at the start and as they
    grow."""

    def __init__(self, total: int, progress: Callable[[int, int], None] | None):
        self.total, self.done, self.progress = total, 0, progress
        self.add(0)

    def add(self, games: int) -> None:
        self.done += games
        if self.progress is not None:
            self.progress(self.done, self.total)


def field_tournament(
    runs: list[Run],
    env_fn: Callable[[], ParallelEnv],
    players: list[str],
    n_games: int,
    seed: int,
    deterministic: bool | None,
    averages: Sequence[str],
    n_resamples: int,
    confidence: float,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """
    The games of :func:`~sb3_difffp.experiments.tournament.tournament` for a game of n >= 3 players (its arguments,
    checked there): every entrant in every seat against every other run as its field. A row's games are spread over
    the pairs of the entrant's and the field's seeds in turn (game g plays cell ``g mod (m n)``); each pair of seeds
    plays its own episodes, seeded by the cell as in a two-player tournament, and seat k's average strategy is drawn
    with seed ``game seed + k`` whichever run fills it.

    :raises ValueError: for a distilled average (a run of n >= 3 players has none): every run plays its mixture
    :return: one row per entrant, seat and field, in that order: entrant, seat, field (run names and the entrant's
        player), games, ``no_outcome`` (games in which no player reported an outcome), per player
        ``<player>_return`` (its mean undiscounted return), and where any game of the tournament reported an
        outcome, per player ``<player>_wins`` with its bootstrap interval (``<player>_win_rate_low``/``_high``);
        then ``records``, the games one by one: (entrant's seed folder, field's seed folder, every player's outcome
        in seat order, ``""`` where none, then every player's return)
    """
    refused = sorted({average for average in averages if average != "mixture"})
    if refused:
        raise ValueError(
            f"average={refused[0]!r} is for two-player games; a tournament of {len(players)} players plays every run's "
            "mixture (average='mixture', --average mixture)."
        )
    played, tally = [], GamesPlayed(n_games * len(runs) * len(players) * (len(runs) - 1), progress)
    for i, entrant in enumerate(runs):
        for s, seat in enumerate(players):
            for field in runs[:i] + runs[i + 1 :]:
                records = _play(entrant, s, field, env_fn, players, n_games, seed, deterministic, tally)
                played.append((entrant, seat, field, records))
    n = len(players)
    decided = any(any(record[2 : 2 + n]) for *_, records in played for record in records)
    rows = []
    for entrant, seat, field, records in played:
        row: dict[str, Any] = {"entrant": entrant.name, "seat": seat, "field": field.name, "games": n_games}
        row["no_outcome"] = sum(not any(record[2 : 2 + n]) for record in records)
        for k, agent in enumerate(players):
            row[f"{agent}_return"] = float(np.mean([record[2 + n + k] for record in records]))
        if decided:
            for k, agent in enumerate(players):
                row[f"{agent}_wins"] = sum(record[2 + k] == "win" for record in records)
                _, low, high = bootstrap_win_rate([_outcomes(records, k)], "win", 0, n_resamples, confidence, seed)
                row[f"{agent}_win_rate_low"], row[f"{agent}_win_rate_high"] = low, high
        row["records"] = records
        rows.append(row)
    return rows


def _play(
    entrant: Run,
    s: int,
    field: Run,
    env_fn: Callable[[], ParallelEnv],
    players: list[str],
    n_games: int,
    seed: int,
    deterministic: bool | None,
    tally: GamesPlayed,
) -> list[tuple]:
    """The games of one row: the entrant in seat ``s``, the field in every other, over the pairs of their seeds (each
    pair's games added to ``tally``)."""
    m, n = len(entrant.seed_dirs), len(field.seed_dirs)
    per_cell = np.bincount(np.arange(n_games) % (m * n), minlength=m * n)
    records = []
    for cell, games in enumerate(per_cell):
        if not games:
            continue
        a, b = divmod(cell, n)
        game_seed = seed + 1000 * cell
        sources = [(entrant, entrant.seed_dirs[a]) if k == s else (field, field.seed_dirs[b]) for k in range(len(players))]
        policies = {
            agent: run.average_policy(seed_dir, agent, game_seed + k)
            for k, (agent, (run, seed_dir)) in enumerate(zip(players, sources))
        }
        modes = {
            agent: run.config.deterministic_members if deterministic is None else deterministic
            for agent, (run, _) in zip(players, sources)
        }
        returns, outcomes = play_games(env_fn, policies, int(games), seed=game_seed, deterministic=modes)
        tally.add(int(games))
        for e in range(games):
            said = [str(outcomes[agent][e]) if outcomes[agent][e] in OUTCOMES else "" for agent in players]
            records.append(
                (entrant.seed_dirs[a].name, field.seed_dirs[b].name, *said, *(float(returns[agent][e]) for agent in players))
            )
    return records


def _outcomes(records: list[tuple], k: int) -> list[tuple[str, str, str]]:
    """The games as (entrant's seed, field's seed, player k's outcome): what the bootstrap reads."""
    return [(record[0], record[1], record[2 + k]) for record in records]


def _players(row: dict[str, Any]) -> list[str]:
    return [key.removesuffix("_return") for key in row if key.endswith("_return")]


def field_summary(
    rows: list[dict[str, Any]], n_resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> list[dict[str, Any]]:
    """
    Each run's mean return in each seat, averaged over its fields (each field counts the same, as Table 1 averages
    over the baselines), and where the game reports outcomes its win rate in each seat with the two-level bootstrap
    interval of :func:`~sb3_difffp.experiments.win_rates.bootstrap_win_rate`, its own seeds drawn once for all fields.

    :param rows: an n-player tournament's rows (:func:`field_tournament`)
    :return: one row per run: run, then per seat ``<seat>_return`` and, with outcomes, ``<seat>_win_rate`` and its
        interval (``_low``, ``_high``)
    """
    players = _players(rows[0])
    decided = f"{players[0]}_wins" in rows[0]
    summary = []
    for name in dict.fromkeys(row["entrant"] for row in rows):
        entry: dict[str, Any] = {"run": name}
        for k, seat in enumerate(players):
            mine = [row for row in rows if row["entrant"] == name and row["seat"] == seat]
            entry[f"{seat}_return"] = float(np.mean([row[f"{seat}_return"] for row in mine]))
            if decided:
                pairings = [_outcomes(row["records"], k) for row in mine]
                rate, low, high = bootstrap_win_rate(pairings, "win", 0, n_resamples, confidence, seed)
                entry.update({f"{seat}_win_rate": rate, f"{seat}_win_rate_low": low, f"{seat}_win_rate_high": high})
        summary.append(entry)
    return summary


def field_markdown(rows: list[dict[str, Any]], summary: list[dict[str, Any]] | None = None) -> str:
    """
    One line per entrant, seat and field: every player's wins (percent of the games and the bootstrap interval)
    where the game reports outcomes, and every player's mean return; then, if given, each run's
    :func:`field_summary`.
    """
    players = _players(rows[0])
    decided = f"{players[0]}_wins" in rows[0]
    games, undecided = sum(row["games"] for row in rows), sum(row["no_outcome"] for row in rows)
    lines = [LAYOUT_NOTE]
    if not decided:
        lines.append(RETURNS_ONLY_NOTE.format(games=games))
    elif undecided:
        lines.append(UNDECIDED_NOTE.format(n=undecided, games=games))
    wins = "".join(f" {agent} wins |" for agent in players) if decided else ""
    lines += [
        "",
        f"| entrant | seat | field | games |{wins} mean returns ({' / '.join(players)}) |",
        "|---|---|---|---|" + "---|" * ((len(players) if decided else 0) + 1),
    ]
    for row in rows:
        cells = "".join(
            f" {percent(row[f'{agent}_wins'] / row['games'], row[f'{agent}_win_rate_low'], row[f'{agent}_win_rate_high'])} |"
            for agent in players
            if decided
        )
        returns = " / ".join(f"{row[f'{agent}_return']:.4g}" for agent in players)
        lines.append(f"| {row['entrant']} | {row['seat']} | {row['field']} | {row['games']} |{cells} {returns} |")
    if summary:
        columns = [f"return as {seat}, over its fields" for seat in players]
        columns += [f"wins as {seat}, over its fields" for seat in players if decided]
        lines += ["", f"| run | {' | '.join(columns)} |", "|---|" + "---|" * len(columns)]
        for entry in summary:
            cells = [f"{entry[f'{seat}_return']:.4g}" for seat in players]
            if decided:
                cells += [percent(*(entry[f"{seat}_win_rate{end}"] for end in ("", "_low", "_high"))) for seat in players]
            lines.append(f"| {entry['run']} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def field_games_csv(rows: list[dict[str, Any]]) -> str:
    """Every game of an n-player tournament: entrant, seat, field, their seed folders, every player's outcome and return."""
    players = _players(rows[0])
    keys = ["entrant_seed", "field_seed", *(f"{agent}_outcome" for agent in players), *(f"{a}_return" for a in players)]
    return rows_csv(
        [
            {"entrant": row["entrant"], "seat": row["seat"], "field": row["field"], **dict(zip(keys, record))}
            for row in rows
            for record in row["records"]
        ]
    )
