"""
``sb3-difffp tournament``: head-to-head games of saved average policies, in both roles; in a game of three or more
players, each run in every seat against each other run in the other seats, every player's return reported.
"""

import argparse
import sys
from pathlib import Path

import torch as th

from sb3_difffp.cli.arguments import (
    GAMES,
    MAX_GAMES,
    MAX_THREADS,
    RESAMPLES,
    SEED,
    THREADS,
    _add_key_values,
    _add_trust_code,
)
from sb3_difffp.cli.progress import Heartbeat
from sb3_difffp.cli.tables import _print_table
from sb3_difffp.common.io import write_atomically

# How the members act in a tournament: as in their run (its deterministic_members), or all one way.
MEMBER_MODES = {"run": None, "deterministic": True, "stochastic": False}


def _tournament(args: argparse.Namespace) -> int:
    from sb3_difffp.experiments import load_runs, tournament, tournament_csv, tournament_markdown
    from sb3_difffp.experiments.tournament import role_summary, tournament_games_csv

    th.set_num_threads(args.threads)
    runs = load_runs(args.runs, trust_code=args.trust_code)
    if args.env_kwargs:
        print(f"games on {runs[0].config.game} with env_kwargs {args.env_kwargs} in place of the runs' own")
    try:
        # Its lines count the games played, with the fraction done and the time left.
        with Heartbeat("sb3-difffp tournament") as heartbeat:
            rows = tournament(
                runs,
                n_games=args.games,
                seed=args.seed,
                deterministic=MEMBER_MODES[args.members],
                env_kwargs=args.env_kwargs,
                n_resamples=args.resamples,
                average=args.average[0] if len(args.average) == 1 else args.average,
                progress=lambda played, total: heartbeat.count(played, total, "games"),
            )
    except ValueError as error:  # different games, env_kwargs the policies cannot play, a bad --resamples or --average
        print(f"sb3-difffp tournament: {error}", file=sys.stderr)
        return 2
    summary = role_summary(rows, n_resamples=args.resamples, seed=args.seed)
    _print_table(tournament_markdown(rows, summary), tournament_csv(rows), args.out, "tournament")
    if args.out is not None:
        write_atomically(Path(args.out) / "games.csv", tournament_games_csv(rows).encode())
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``tournament`` to ``commands``, the subparsers of ``sb3-difffp``."""
    tourney = commands.add_parser("tournament", help="head-to-head games of saved average policies, in both roles")
    tourney.add_argument(
        "runs", nargs="+", help="results folders (or seed folders) of `sb3-difffp fp`, two or more; NAME=PATH names one"
    )
    tourney.add_argument(
        "--games",
        type=GAMES,
        default=100,
        help=f"games per pairing and role (with three or more players: per run, seat and other run), 1 to {MAX_GAMES} "
        "(default: 100)",
    )
    tourney.add_argument("--seed", type=SEED, default=0, help="seed of the games (default: 0)")
    tourney.add_argument(
        "--resamples", type=RESAMPLES, default=2000, help="bootstrap resamples of each 95%% interval (default: 2000)"
    )
    tourney.add_argument(
        "--out", default=None, help="also write tournament.md, tournament.csv and games.csv (every game) into this folder"
    )
    tourney.add_argument(
        "--members",
        choices=sorted(MEMBER_MODES),
        default="run",
        help="how the members act: as in their run (its deterministic_members; the default), or all deterministic, "
        "or all stochastic",
    )
    tourney.add_argument(
        "--average",
        nargs="+",
        choices=["mixture", "distilled"],
        default=["mixture"],
        help="which average policy each run plays: its pools' mixture (the default), or the policy it was distilled into "
        "(runs made with average: distilled); one for all runs, or one per run in order (a run's distilled average "
        "against its own mixture: distilled=RUN mixture=RUN --average distilled mixture); games of three or more "
        "players play the mixtures",
    )
    _add_key_values(tourney, "--env-kwargs", "play a variant of the runs' game, e.g. --env-kwargs track:oval")
    tourney.add_argument("--threads", type=THREADS, default=1, help=f"torch CPU threads, 1 to {MAX_THREADS} (default: 1)")
    _add_trust_code(tourney)
    tourney.set_defaults(handler=_tournament)
