"""The ``sb3-difffp`` command.

- ``sb3-difffp fp [CONFIG]`` runs (or resumes) a fictitious-play experiment from a YAML config into a results
  folder; with no config, a small DiffusionQL experiment on hide-and-seek that takes a few minutes on 2 CPU cores.
- ``sb3-difffp sweep CONFIG`` runs seeds x algorithms x games of a config as Ray tasks, into the same folders.
- ``sb3-difffp tournament RUN RUN... [--env-kwargs track:oval]`` plays the runs' average policies against each other
  in both roles, on their own game or a variant of it.
- ``sb3-difffp exploitability RUN... [--learner sac]`` scores saved average profiles with one learner, the same for
  every run.
- ``sb3-difffp plot RUN...`` draws exploitability and normalised returns per iteration.
- ``sb3-difffp train`` trains one algorithm on one Gymnasium environment, with its progress, and prints its evaluation
  return.
"""

import argparse
import json
import sys
import threading
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_difffp.algorithms import ALGORITHMS
from sb3_difffp.common.io import write_atomically
from sb3_difffp.fictitious_play.meta_solvers import WEIGHTINGS
from sb3_difffp.store.run_directory import RunFolderInUseError

# `sb3-difffp train` without rich: a line this often.
PROGRESS_SECONDS = 5.0


class ProgressLines(BaseCallback):
    """
    A line on stdout every ``interval`` seconds of training (steps done, steps per second), the progress of
    ``sb3-difffp train`` where SB3's progress bar is not available (it needs tqdm and rich).
    """

    def __init__(self, total_timesteps: int, interval: float | None = None, file: Any = None):
        super().__init__()
        self.total_timesteps = total_timesteps
        self.interval = PROGRESS_SECONDS if interval is None else interval
        self.file = file
        self._start = self._last = 0.0

    def _on_training_start(self) -> None:
        self._start = self._last = time.perf_counter()

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if now - self._last >= self.interval:
            self._last = now
            steps = self.model.num_timesteps
            print(
                f"{steps}/{self.total_timesteps} steps, {steps / (now - self._start):.0f} steps/s",
                file=self.file or sys.stdout,
                flush=True,
            )
        return True


# The long commands (fp, sweep, tournament, exploitability) say they are still running at least this often.
HEARTBEAT_SECONDS = 10.0


class Heartbeat:
    """
    While the block runs, a line on stderr every ``HEARTBEAT_SECONDS`` (``sb3-difffp fp: running for 1 min 20 s``):
    a command whose own lines come once per iteration or per finished run says meanwhile that it is alive. The line is
    written with tqdm's ``write``, which keeps a progress bar of this process intact.
    """

    def __init__(self, label: str, interval: float | None = None, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self.interval = HEARTBEAT_SECONDS if interval is None else interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def _beat(self) -> None:
        from tqdm import tqdm

        start = time.perf_counter()
        while not self._stop.wait(self.interval):
            minutes, seconds = divmod(int(time.perf_counter() - start), 60)
            elapsed = f"{minutes} min {seconds} s" if minutes else f"{seconds} s"
            tqdm.write(f"{self.label}: running for {elapsed}", file=sys.stderr)

    def __enter__(self) -> "Heartbeat":
        if self.enabled:
            self._thread.start()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()


def progress_bar_available() -> bool:
    """Whether SB3's ``progress_bar=True`` works here: it needs tqdm and rich."""
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


def _train(args: argparse.Namespace) -> int:
    th.set_num_threads(args.threads)
    model_class = ALGORITHMS[args.algo]
    print(f"training {args.algo} on {args.env} for {args.timesteps} steps ({args.threads} torch thread(s))", flush=True)
    model = model_class("MlpPolicy", args.env, seed=args.seed, verbose=args.verbose, device=args.device)
    bar = args.progress_bar and progress_bar_available()
    callback = ProgressLines(args.timesteps) if args.progress_bar and not bar else None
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
        print(f"saved to {args.save}")
    return 0


def _fp(args: argparse.Namespace) -> int:
    from sb3_difffp.experiments import DEFAULT_EXPERIMENT, load_config, run_experiment

    config = load_config(args.config if args.config is not None else DEFAULT_EXPERIMENT, args.trust_code)
    if args.update is not None:
        config.update = args.update
    if args.weighting is not None:
        config.weighting = args.weighting
    name = Path(args.config).stem if args.config is not None else "default"
    out = Path(args.out) if args.out is not None else Path("runs") / name
    print(
        f"fictitious play: {config.game}, {config.algo} best responses ({config.update}, {config.weighting}), "
        f"{config.n_iterations} "
        f"iterations of {config.br_timesteps} steps, seeds {config.seeds} -> {out}"
    )
    th.set_num_threads(args.threads)
    with Heartbeat("sb3-difffp fp", enabled=args.verbose > 0):
        for seed_dir in run_experiment(config, out, seeds=args.seeds, progress_bar=args.progress_bar, verbose=args.verbose):
            history = json.loads((seed_dir / "history.json").read_text())
            last = history[-1]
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
        with Heartbeat("sb3-difffp tournament"):
            rows = tournament(
                runs,
                n_games=args.games,
                seed=args.seed,
                deterministic=MEMBER_MODES[args.members],
                env_kwargs=args.env_kwargs,
                n_resamples=args.resamples,
            )
    except ValueError as error:  # runs of different games, env_kwargs the policies cannot play, a bad --resamples
        print(f"sb3-difffp tournament: {error}", file=sys.stderr)
        return 2
    summary = role_summary(rows, n_resamples=args.resamples, seed=args.seed)
    _print_table(tournament_markdown(rows, summary), tournament_csv(rows), args.out, "tournament")
    if args.out is not None:
        write_atomically(Path(args.out) / "games.csv", tournament_games_csv(rows).encode())
    return 0


def _exploitability(args: argparse.Namespace) -> int:
    from sb3_difffp.experiments import load_runs, score_runs, scores_markdown
    from sb3_difffp.experiments.runs import rows_csv

    th.set_num_threads(args.threads)
    runs = load_runs(args.runs, trust_code=args.trust_code)
    budget = f"{args.timesteps} steps" if args.timesteps else "each run's br_timesteps"
    print(f"scoring {len(runs)} run(s) with {args.learner} best responses of {budget}")
    try:
        with Heartbeat("sb3-difffp exploitability"):
            rows = score_runs(
                runs, args.learner, args.hyperparams, args.timesteps, args.iterations, args.eval_episodes, args.trust_code
            )
    except ValueError as error:  # a profile the runs do not have; ConfigError is one too
        print(f"sb3-difffp exploitability: {error}", file=sys.stderr)
        return 2
    _print_table(scores_markdown(rows), rows_csv(rows), args.out, "exploitability")
    return 0


def _print_table(markdown: str, csv: str, out: str | None, name: str) -> None:
    """Print a results table, and write it as ``name``.md and ``name``.csv into ``out`` if given."""
    print(markdown, end="")
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        write_atomically(folder / f"{name}.md", markdown.encode())
        write_atomically(folder / f"{name}.csv", csv.encode())
        print(f"written to {folder / f'{name}.md'} and {folder / f'{name}.csv'}")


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


def _key_value(text: str) -> tuple[str, Any]:
    """``key:value`` as rl-zoo3 writes env kwargs, the value read as YAML (``oval``, ``400``, ``0.2``, ``true``)."""
    import yaml

    key, colon, value = text.partition(":")
    if not colon or not key:
        raise argparse.ArgumentTypeError(f"expected KEY:VALUE (e.g. track:oval), got {text!r}")
    try:
        return key, yaml.safe_load(value)
    except yaml.YAMLError as error:
        raise argparse.ArgumentTypeError(f"the value of {key!r} is not valid YAML: {value!r}") from error


class _MergeKeyValues(argparse.Action):
    """Collects ``KEY:VALUE`` items into one dict."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None
    ) -> None:
        setattr(namespace, self.dest, {**(getattr(namespace, self.dest) or {}), **dict(values)})


def _add_key_values(parser: argparse.ArgumentParser, flag: str, help: str) -> None:
    """An option of ``KEY:VALUE`` items, merged into one dict (None when not given)."""
    parser.add_argument(
        flag,
        type=_key_value,
        nargs="+",
        action=_MergeKeyValues,
        default=None,
        metavar="KEY:VALUE",
        help=help + " (YAML values)",
    )


def _add_trust_code(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trust-code",
        action="store_true",
        help="import a learner named 'module:Class' outside the installed ones (runs that module's code: only for "
        "configs you trust)",
    )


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
    train.add_argument(
        "--no-progress-bar",
        dest="progress_bar",
        action="store_false",
        help="hide the progress (a progress bar, or a line every 5 s where rich is not installed)",
    )
    train.add_argument("--progress-bar", dest="progress_bar", action="store_true", help=argparse.SUPPRESS)  # the default
    train.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (default: 0)")
    train.set_defaults(handler=_train)

    fp = commands.add_parser("fp", help="run or resume a fictitious-play experiment from a YAML config")
    fp.add_argument("config", nargs="?", default=None, help="the config (zoo_configs/fp/*.yml); none: a small default")
    fp.add_argument("--out", default=None, help="results folder (default: runs/<config name>)")
    fp.add_argument("--seeds", type=int, nargs="+", default=None, help="run only these of the config's seeds")
    fp.add_argument(
        "--update",
        choices=["simultaneous", "alternating"],
        default=None,
        help="the best responses' order, in place of the config's update (default: the config's)",
    )
    fp.add_argument(
        "--weighting",
        choices=list(WEIGHTINGS),
        default=None,
        help="the averaging rule, in place of the config's weighting; nash: the meta-game's equilibrium (zero-sum games)",
    )
    fp.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    fp.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="hide the progress bar")
    fp.add_argument(
        "--verbose", type=int, default=1, help="0 silent, 1 one line per iteration and one every 10 s meanwhile (default: 1)"
    )
    _add_trust_code(fp)
    fp.set_defaults(handler=_fp)

    sweep = commands.add_parser("sweep", help="seeds x algorithms x games of a config, as Ray tasks (resumable)")
    sweep.add_argument("config", help="a fictitious-play config whose game and algo may be lists")
    sweep.add_argument("--out", default=None, help="results folder (default: runs/<config name>), one folder per config")
    sweep.add_argument("--executor", choices=["ray", "local"], default="ray", help="ray (default) or local")
    sweep.add_argument("--ray-address", default=None, help="a Ray cluster (default: RAY_ADDRESS, else a local Ray)")
    sweep.add_argument("--threads", type=int, default=1, help="torch CPU threads per task (default: 1)")
    _add_trust_code(sweep)
    sweep.set_defaults(handler=_sweep)

    tourney = commands.add_parser("tournament", help="head-to-head games of saved average policies, in both roles")
    tourney.add_argument(
        "runs", nargs="+", help="results folders (or seed folders) of `sb3-difffp fp`, two or more; NAME=PATH names one"
    )
    tourney.add_argument("--games", type=int, default=100, help="games per pairing and role (default: 100)")
    tourney.add_argument("--seed", type=int, default=0, help="seed of the games (default: 0)")
    tourney.add_argument(
        "--resamples", type=int, default=2000, help="bootstrap resamples of each 95%% interval (default: 2000)"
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
    _add_key_values(tourney, "--env-kwargs", "play a variant of the runs' game, e.g. --env-kwargs track:oval")
    tourney.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    _add_trust_code(tourney)
    tourney.set_defaults(handler=_tournament)

    score = commands.add_parser(
        "exploitability", help="Eq. 3 for saved average profiles, every run scored by the same learner and budget"
    )
    score.add_argument("runs", nargs="+", help="results folders (or seed folders) of `sb3-difffp fp`; NAME=PATH names one")
    score.add_argument("--learner", default="sac", help="the scoring learner: diffusion_ql, qsm, sac, td3 (default: sac)")
    score.add_argument("--timesteps", type=int, default=None, help="its training steps (default: each run's br_timesteps)")
    _add_key_values(
        score, "--hyperparams", "its hyperparameters, e.g. learning_starts:500 'policy_kwargs:dict(net_arch=[64])'"
    )
    score.add_argument(
        "--iterations", type=int, nargs="+", default=None, help="score the average after these iterations (default: the last)"
    )
    score.add_argument("--eval-episodes", type=int, default=None, help="episodes per pair of members (default: each run's)")
    score.add_argument("--out", default=None, help="also write exploitability.md and exploitability.csv into this folder")
    score.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    _add_trust_code(score)
    score.set_defaults(handler=_exploitability)

    plot = commands.add_parser("plot", help="exploitability and normalised returns per iteration, as PNG")
    plot.add_argument("runs", nargs="+", help="results folders of `sb3-difffp fp`; NAME=PATH names one")
    plot.add_argument("--out", default=None, help="folder for the PNGs (default: the first run's folder)")
    plot.add_argument(
        "--trajectories", type=int, nargs="+", default=None, help="racing: also draw one race of these iterations (e.g. 1 8)"
    )
    plot.add_argument("--seed", type=int, default=0, help="seed of the drawn races (default: 0)")
    _add_trust_code(plot)
    plot.set_defaults(handler=_plot)

    return parser


def error_line(error: BaseException) -> str:
    """
    An error a user can fix, in one line: the message of our checks (ConfigError, ManifestError, ... all name the file
    and the key), an OSError with the file it concerns, invalid JSON with where it is invalid.
    """
    if isinstance(error, OSError) and error.filename is not None:
        files = f"{error.filename}" + (f" -> {error.filename2}" if error.filename2 is not None else "")
        return f"{error.strerror or error}: {files}"
    if isinstance(error, json.JSONDecodeError):
        return f"a file is not valid JSON ({error}); run with --debug to see which"
    return " ".join(str(error).split()) or type(error).__name__


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, its full traceback, not one line (give it first: sb3-difffp --debug fp ...)",
    )
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    for name in ("timesteps", "threads", "games", "eval_episodes"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    try:
        return args.handler(args)
    # Bad input (ValueError: ConfigError, ManifestError, CheckpointIntegrityError, invalid JSON ...), files that
    # cannot be read or written, an optional dependency missing, a run folder another process writes: one line, exit
    # status 2; --debug re-raises.
    except (ValueError, OSError, ImportError, RunFolderInUseError) as error:
        if args.debug:
            raise
        print(f"sb3-difffp {args.command}: {error_line(error)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
