"""``sb3-difffp train``: one algorithm on one Gymnasium environment, with its progress and its evaluation return."""

import argparse
import time
import warnings
from pathlib import Path

import gymnasium as gym
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_difffp.algorithms import ALGORITHMS
from sb3_difffp.cli import progress
from sb3_difffp.cli.arguments import EPISODES, MAX_THREADS, MAX_TIMESTEPS, SEED, THREADS, TIMESTEPS, VERBOSE
from sb3_difffp.common.argument_checks import check_device


def _train(args: argparse.Namespace) -> int:
    check_device(args.device)
    try:
        gym.spec(args.env)
    except gym.error.Error as error:  # gymnasium's own errors are not ValueErrors: said here in one line
        raise ValueError(f"--env {args.env!r} is not a registered Gymnasium environment: {error}") from error
    th.set_num_threads(args.threads)
    model_class = ALGORITHMS[args.algo]
    print(f"training {args.algo} on {args.env} for {args.timesteps} steps ({args.threads} torch thread(s))", flush=True)
    model = model_class("MlpPolicy", args.env, seed=args.seed, verbose=args.verbose, device=args.device)
    # Looked up on the progress module at each call, so that a replacement there (without rich, in a test) is the
    # one used.
    # SB3's bar on a terminal only: written to a file, every redraw would be kept (ProgressLines instead).
    bar = args.progress_bar and progress.progress_bar_available() and progress.bar_shows()
    callback = progress.ProgressLines(args.timesteps) if args.progress_bar and not bar else None
    start = time.perf_counter()
    with warnings.catch_warnings():
        # tqdm's rich bar, which SB3's progress_bar uses, warns at every start that it is experimental.
        warnings.filterwarnings("ignore", message="rich is experimental")
        model.learn(args.timesteps, progress_bar=bar, callback=callback)
    elapsed = time.perf_counter() - start
    print(f"evaluating over {args.eval_episodes} episodes", flush=True)
    mean_return, std_return = evaluate_policy(model, model.get_env(), n_eval_episodes=args.eval_episodes)
    print(
        f"{args.algo} on {args.env}: {args.timesteps} steps in {elapsed:.1f} s ({args.timesteps / elapsed:.0f} steps/s); "
        f"evaluation return {mean_return:.1f} +/- {std_return:.1f} over {args.eval_episodes} episodes"
    )
    if args.save:
        model.save(args.save)
        print(f"saved to {saved_path(args.save)}")
    return 0


def saved_path(path: str) -> Path:
    """Where SB3's ``save(path)`` writes: ``path`` itself if it has a suffix, else ``path`` with ``.zip`` added."""
    return Path(path) if Path(path).suffix else Path(f"{path}.zip")


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``train`` to ``commands``, the subparsers of ``sb3-difffp``."""
    train = commands.add_parser("train", help="train one algorithm on a Gymnasium environment and evaluate it")
    train.add_argument("--algo", choices=sorted(ALGORITHMS), default="diffusion_ql", help="algorithm (default: diffusion_ql)")
    train.add_argument("--env", default="Pendulum-v1", help="Gymnasium environment id (default: Pendulum-v1)")
    train.add_argument(
        "--timesteps",
        type=TIMESTEPS,
        default=3000,
        help=f"training budget in environment steps, 1 to {MAX_TIMESTEPS} (default: 3000)",
    )
    train.add_argument("--eval-episodes", type=EPISODES, default=5, help="evaluation episodes (default: 5)")
    train.add_argument("--seed", type=SEED, default=0, help="random seed (default: 0)")
    train.add_argument("--device", default="auto", help="torch device: auto, cpu or cuda (default: auto)")
    # One thread: these networks are small, and torch's threads spin against any other load on the cores.
    train.add_argument("--threads", type=THREADS, default=1, help=f"torch CPU threads, 1 to {MAX_THREADS} (default: 1)")
    train.add_argument("--save", default=None, help="save the trained model to this path (.zip added if it has no suffix)")
    train.add_argument(
        "--no-progress-bar",
        dest="progress_bar",
        action="store_false",
        help="hide the progress (a progress bar on a terminal, else a line every 5 s: into a file, or without rich)",
    )
    train.add_argument("--progress-bar", dest="progress_bar", action="store_true", help=argparse.SUPPRESS)  # the default
    train.add_argument("--verbose", type=VERBOSE, default=0, help="SB3 verbosity: 0 none, 1 info, 2 debug (default: 0)")
    train.set_defaults(handler=_train)
