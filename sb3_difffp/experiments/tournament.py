"""Head-to-head tournaments of runs' average policies, in both roles: the paper's Table 1."""

import json
from typing import Any

from sb3_difffp.common.validation import is_int
from sb3_difffp.experiments.runs import Run, game_variant, rows_csv
from sb3_difffp.fictitious_play.evaluation import play_games


def tournament(
    runs: list[Run],
    n_games: int = 100,
    seed: int = 0,
    deterministic: bool = False,
    env_kwargs: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """
    Head-to-head games of the runs' final average policies, every ordered pair of distinct runs, so each run plays
    both roles. Games are spread over the runs' seeds in turn (game g pairs seed ``g mod m`` of one run with seed
    ``g mod n`` of the other). The outcome is the game's own (``info["outcome"]``), or by the higher return for a
    game without outcomes.

    :param env_kwargs: play a variant of the runs' game: these env_kwargs replace theirs (e.g. ``{"track": "oval"}``
        for racing on a track none of them trained on), see :func:`game_variant`
    :return: one row per pairing: first, second (run names), games, first_wins, second_wins, draws
    """
    if len(runs) < 2:
        raise ValueError(f"A tournament needs at least two runs, got {len(runs)}.")
    games = {(run.config.game, json.dumps(run.config.env_kwargs, sort_keys=True)) for run in runs}
    if len(games) != 1:
        raise ValueError(f"All runs of a tournament must play the same game with the same env_kwargs, got {sorted(games)}.")
    if not is_int(n_games, 1):
        raise ValueError(f"n_games must be an integer >= 1, got {n_games!r}.")
    env_fn = game_variant(runs[0].config, env_kwargs) if env_kwargs else runs[0].config.env_fn()
    first_agent, second_agent = env_fn().possible_agents
    rows = []
    for i, first in enumerate(runs):
        for j, second in enumerate(runs):
            if i == j:
                continue
            counts = {"win": 0, "loss": 0, "draw": 0}
            pairs: dict[tuple[int, int], int] = {}
            for g in range(n_games):
                key = (g % len(first.seed_dirs), g % len(second.seed_dirs))
                pairs[key] = pairs.get(key, 0) + 1
            for (a, b), n in sorted(pairs.items()):
                # Each pairing plays its own episodes: the same seeds for both orders of the same two runs.
                game_seed = seed + 1000 * (a * len(second.seed_dirs) + b)
                policies = {
                    first_agent: first.average_policy(first.seed_dirs[a], first_agent, game_seed),
                    second_agent: second.average_policy(second.seed_dirs[b], second_agent, game_seed + 1),
                }
                returns, outcomes = play_games(env_fn, policies, n, seed=game_seed, deterministic=deterministic)
                for e in range(n):
                    outcome = outcomes[first_agent][e]
                    if outcome not in counts:
                        difference = returns[first_agent][e] - returns[second_agent][e]
                        outcome = "win" if difference > 0 else "loss" if difference < 0 else "draw"
                    counts[outcome] += 1
            rows.append(
                {
                    "first": first.name,
                    "second": second.name,
                    "first_agent": first_agent,
                    "second_agent": second_agent,
                    "games": n_games,
                    "first_wins": counts["win"],
                    "second_wins": counts["loss"],
                    "draws": counts["draw"],
                }
            )
    return rows


def tournament_markdown(rows: list[dict[str, Any]]) -> str:
    """Table 1's layout: one line per pairing, the first player's and second player's wins, and draws."""
    first, second = rows[0]["first_agent"], rows[0]["second_agent"]
    lines = [
        f"| {first} | {second} | {first} wins | {second} wins | draws |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(f"| {row['first']} | {row['second']} | {row['first_wins']} | {row['second_wins']} | {row['draws']} |")
    return "\n".join(lines) + "\n"


def tournament_csv(rows: list[dict[str, Any]]) -> str:
    """The tournament's rows as CSV."""
    return rows_csv(rows)
