"""``sb3-difffp plot``: exploitability and normalised returns per iteration (and racing trajectories), as PNG."""

import argparse
from pathlib import Path

from sb3_difffp.cli.arguments import ITERATION, SEED, _add_trust_code


def _plot(args: argparse.Namespace) -> int:
    from sb3_difffp.experiments import load_runs, plot_exploitability, plot_normalised_returns
    from sb3_difffp.experiments.runs import split_run_spec

    runs = load_runs(args.runs, trust_code=args.trust_code)
    out = Path(args.out) if args.out is not None else Path(split_run_spec(args.runs[0])[1])
    paths = [plot_exploitability(runs, out / "exploitability.png"), plot_normalised_returns(runs, out / "returns.png")]
    if args.trajectories:
        from sb3_difffp.experiments.plots import plot_trajectories

        for run in runs:
            name = run.name.replace("/", "_")
            paths.append(plot_trajectories(run, args.trajectories, out / f"trajectories_{name}.png", seed=args.seed))
    for path in paths:
        print(f"wrote {path}")
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``plot`` to ``commands``, the subparsers of ``sb3-difffp``."""
    plot = commands.add_parser("plot", help="exploitability and normalised returns per iteration, as PNG")
    plot.add_argument("runs", nargs="+", help="results folders of `sb3-difffp fp`; NAME=PATH names one")
    plot.add_argument("--out", default=None, help="folder for the PNGs (default: the first run's folder)")
    plot.add_argument(
        "--trajectories",
        type=ITERATION,
        nargs="+",
        default=None,
        help="racing: also draw one race of these iterations (e.g. 1 8)",
    )
    plot.add_argument("--seed", type=SEED, default=0, help="seed of the drawn races (default: 0)")
    _add_trust_code(plot)
    plot.set_defaults(handler=_plot)
