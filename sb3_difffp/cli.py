"""The ``sb3-difffp`` command.

``sb3-difffp train`` trains one algorithm on one Gymnasium environment and prints its evaluation
return; with no arguments it runs a small DiffusionQL job on Pendulum-v1 that finishes in about a
minute on 2 CPU cores.
"""

import argparse
import sys
import time
from collections.abc import Sequence

import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_difffp.diffusion_ql import DiffusionQL
from sb3_difffp.qsm import QSM

ALGORITHMS = {"diffusion_ql": DiffusionQL, "qsm": QSM, "sac": SAC, "td3": TD3}


def _train(args: argparse.Namespace) -> int:
    th.set_num_threads(args.threads)
    model_class = ALGORITHMS[args.algo]
    model = model_class("MlpPolicy", args.env, seed=args.seed, verbose=args.verbose, device=args.device)
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=args.progress_bar)
    elapsed = time.perf_counter() - start
    mean_return, std_return = evaluate_policy(model, model.get_env(), n_eval_episodes=args.eval_episodes)
    print(
        f"{args.algo} on {args.env}: {args.timesteps} steps in {elapsed:.1f} s ({args.timesteps / elapsed:.0f} steps/s); "
        f"evaluation return {mean_return:.1f} +/- {std_return:.1f} over {args.eval_episodes} episodes"
    )
    if args.save:
        model.save(args.save)
        print(f"saved to {args.save}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-difffp", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command")
    train = commands.add_parser("train", help="train one algorithm on a Gymnasium environment and evaluate it")
    train.add_argument("--algo", choices=sorted(ALGORITHMS), default="diffusion_ql", help="algorithm (default: diffusion_ql)")
    train.add_argument("--env", default="Pendulum-v1", help="Gymnasium environment id (default: Pendulum-v1)")
    train.add_argument("--timesteps", type=int, default=3000, help="training budget in environment steps (default: 3000)")
    train.add_argument("--eval-episodes", type=int, default=5, help="evaluation episodes (default: 5)")
    train.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    train.add_argument("--device", default="auto", help="torch device: auto, cpu or cuda (default: auto)")
    # One thread: these networks are small, and torch's threads spin against any other load on the cores.
    train.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    train.add_argument("--save", default=None, help="save the trained model to this path")
    train.add_argument("--progress-bar", action="store_true", help="show a progress bar")
    train.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (default: 0)")
    train.set_defaults(handler=_train)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if args.timesteps < 1:
        parser.error(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
