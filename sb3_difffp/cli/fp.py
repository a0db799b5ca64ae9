"""``sb3-difffp fp`` and ``sb3-difffp sweep``: fictitious-play experiments from a config, one or many at a time."""

import argparse
import dataclasses
from pathlib import Path

import torch as th

from sb3_difffp.cli.arguments import MAX_THREADS, MAX_VERBOSE, SEED, THREADS, VERBOSE, _add_trust_code, bounded_int
from sb3_difffp.cli.progress import Heartbeat
from sb3_difffp.fictitious_play.settings import FPSettings
from sb3_difffp.store.run_directory import RunDirectory


def _fp(args: argparse.Namespace) -> int:
    from sb3_difffp.experiments import DEFAULT_EXPERIMENT, DEFAULT_RULE, load_config, run_experiment

    config = load_config(args.config if args.config is not None else DEFAULT_EXPERIMENT, args.trust_code)
    given = {name: getattr(args, name) for name, _, _ in FPSettings.options() if getattr(args, name) is not None}
    if given:  # the options replace the config's values, checked again
        config = dataclasses.replace(config, **given)
    name = Path(args.config).stem if args.config is not None else "default"
    out = Path(args.out) if args.out is not None else Path("runs") / name
    print(
        f"fictitious play: {config.game}, {config.algo} best responses ({config.update}, {config.weighting}), "
        f"{config.n_iterations} "
        f"iterations of {config.br_timesteps} steps, seeds {config.seeds} -> {out}"
    )
    if args.config is None and not given:
        print(DEFAULT_RULE)
    th.set_num_threads(args.threads)
    # With --verbose 1 the run itself says every few seconds what it is doing (FictitiousPlay's heartbeat).
    for seed_dir in run_experiment(config, out, seeds=args.seeds, progress_bar=args.progress_bar, verbose=args.verbose):
        last = RunDirectory(seed_dir).read_history()[-1]
        exact = f", exact NashConv {last['nash_conv']:.4f}" if "nash_conv" in last else ""
        print(f"{seed_dir}: iteration {last['iteration']}, exploitability {last['exploitability']:.4f}{exact}")
    print(f"results in {out}; plot them with: sb3-difffp plot {out}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from sb3_difffp.experiments.sweep import expand_sweep, run_sweep

    configs = expand_sweep(args.config, args.trust_code)
    out = Path(args.out) if args.out is not None else Path("runs") / Path(args.config).stem
    print(f"sweep: {len(configs)} configs ({', '.join(configs)}) -> {out}, executor {args.executor}")
    with Heartbeat("sb3-difffp sweep"):  # run_sweep returns once every task has finished
        lines = run_sweep(
            args.config,
            out,
            executor=args.executor,
            ray_address=args.ray_address,
            torch_threads=args.threads,
            trust_code=args.trust_code,
        )
    for line in lines:
        print("finished", line)
    print(f"results in {out}; compare them with: sb3-difffp plot {out}/*")
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``fp`` and ``sweep`` to ``commands``, the subparsers of ``sb3-difffp``."""
    fp = commands.add_parser("fp", help="run or resume a fictitious-play experiment from a YAML config")
    fp.add_argument("config", nargs="?", default=None, help="the config (zoo_configs/fp/*.yml); none: a small default")
    fp.add_argument("--out", default=None, help="results folder (default: runs/<config name>)")
    fp.add_argument("--seeds", type=SEED, nargs="+", default=None, help="run only these of the config's seeds")
    for name, cli, doc in FPSettings.options():  # one option per scalar setting, in place of the config's value
        flag = "--" + name.replace("_", "-")
        if cli is bool:
            fp.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=f"{doc} (default: the config's)")
        elif isinstance(cli[0], int):
            low, high = cli
            fp.add_argument(
                flag, type=bounded_int(low, high), default=None, help=f"{doc}, {low} to {high} (default: the config's)"
            )
        else:
            fp.add_argument(flag, choices=list(cli), default=None, help=f"{doc} (default: the config's)")
    fp.add_argument("--threads", type=THREADS, default=1, help=f"torch CPU threads, 1 to {MAX_THREADS} (default: 1)")
    fp.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="hide the progress bar")
    fp.add_argument(
        "--verbose",
        type=VERBOSE,
        default=1,
        help=f"0 silent, 1 (or {MAX_VERBOSE}, as SB3's levels go) one line per iteration and one every 10 s meanwhile "
        "(default: 1)",
    )
    _add_trust_code(fp)
    fp.set_defaults(handler=_fp)

    sweep = commands.add_parser("sweep", help="seeds x algorithms x games of a config, as Ray tasks (resumable)")
    sweep.add_argument("config", help="a fictitious-play config whose game and algo may be lists")
    sweep.add_argument("--out", default=None, help="results folder (default: runs/<config name>), one folder per config")
    sweep.add_argument("--executor", choices=["ray", "local"], default="ray", help="ray (default) or local")
    sweep.add_argument("--ray-address", default=None, help="a Ray cluster (default: RAY_ADDRESS, else a local Ray)")
    sweep.add_argument(
        "--threads", type=THREADS, default=1, help=f"torch CPU threads per task, 1 to {MAX_THREADS} (default: 1)"
    )
    _add_trust_code(sweep)
    sweep.set_defaults(handler=_sweep)
