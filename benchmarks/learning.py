"""Learning curves and wall time per environment step: the package's learners against SB3's and sb3-contrib's.

Every (configuration, task, seed) is one job, run in a pool of worker processes with one torch thread each,
seed-major so that the configurations of a seed run side by side, under the same load. A job trains to each
checkpoint, evaluates there (deterministic and stochastic actions, ``--eval-episodes`` episodes each, on an evaluation
env seeded ``10000 + seed``, apart from training and the same for every configuration) and writes
``<out>/<config>__seed<k>.json``.

A job resumes where it was killed, to the bit: at every checkpoint it keeps its whole training state (the policy's
weights, the optimizers, the replay buffer, the counters) as inert files beside its record, and every stretch of
training starts from a boundary that a resumed job reproduces exactly (the training env reset and every generator
reseeded from the seed and the step: ``training_state``). The price is one episode cut short per checkpoint, as
a time limit would (its last transition still bootstraps).

The suite runs from a worktree pinned to its commit (``harness.checkout_warnings`` says how, and ``suite`` warns
otherwise): each job's process imports the package and ``configs.py`` as they are when the job starts.

    python benchmarks/learning.py suite --algorithms SAC TD3 TQC --workers 2    # the suite "mujoco" (see SUITES)
    python benchmarks/learning.py csv                                            # its tracked summary file
    python benchmarks/learning.py report                                         # normalised scores, IQM, figures
    python benchmarks/learning.py compare "DiffusionQL noise=0.1" DiffusionQL    # the rule for changing a default
    python benchmarks/learning.py run --configs SAC DiffusionQL --env Hopper-v5 --timesteps 30000 --seeds 0 1 2
    python benchmarks/learning.py summary --env Hopper-v5                        # markdown tables of a run folder
"""

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import harness
import numpy as np
import training_state

# The learners at their defaults; the named variants of benchmarks/configs.py are asked for with --configs.
DEFAULT_CONFIGS = ["SAC", "TD3", "DiffusionQL", "QSM"]
EVAL_SEED_OFFSET = 10_000
RECORD_FORMAT = 2  # 2: the training state kept at each checkpoint, the commit and versions recorded
VERSIONS = ("sb3-difffp", "torch", "stable_baselines3", "sb3_contrib", "rl_zoo3", "gymnasium", "mujoco", "numpy")


@dataclass(frozen=True)
class Suite:
    """A set of tasks, each with its budget, evaluated every ``eval_every`` steps over ``eval_episodes`` episodes."""

    tasks: dict[str, int]
    eval_every: int = 5_000
    eval_episodes: int = 10
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)

    def checkpoints(self, env_id: str) -> list[int]:
        return list(range(self.eval_every, self.tasks[env_id] + 1, self.eval_every))


SUITES = {
    "mujoco": Suite(
        {"HalfCheetah-v5": 50_000, "Hopper-v5": 50_000, "Walker2d-v5": 50_000, "Ant-v5": 50_000, "Pendulum-v1": 20_000}
    ),
}
# CrossQ at sb3-contrib's critic width costs about eight times SAC's step: three seeds (the suite's rows say so).
SEEDS_BY_ALGORITHM = {"CrossQ": (0, 1, 2)}


def default_out(env_id: str) -> Path:
    """``logs/pendulum`` for Pendulum-v1 (where its studies have always been), ``logs/<env id>`` for any other task."""
    return harness.LOGS / ("pendulum" if env_id == "Pendulum-v1" else env_id.lower())


def suite_out(suite: str, env_id: str) -> Path:
    return harness.LOGS / "suite" / suite / env_id.lower()


def is_finished(path: Path, checkpoints: list[int] | None = None) -> bool:
    """Whether the job of ``path`` has finished, or (given ``checkpoints``) has been evaluated at every one of them."""
    record = harness.read_record(path)
    if record is None:
        return False
    return "finished" in record or (checkpoints is not None and all(str(c) in record["evals"] for c in checkpoints))


def config_hash(config: str, env_id: str) -> str:
    """The hash of configuration ``config``'s full settings on ``env_id``: a record's and the CSV's ``config``."""
    from configs import full_settings_of

    return harness.settings_hash(full_settings_of(config, env_id)[0])


# -- a job: training stretches between checkpoints, each resumable (training_state) ----------------------------------


def evaluate(model: Any, env_id: str, seed: int, step: int, episodes: int) -> dict[str, float]:
    """Mean returns of ``episodes`` episodes with deterministic and with stochastic actions, from the same start states."""
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.utils import set_random_seed

    returns = {}
    for mode in ("deterministic", "stochastic"):
        set_random_seed(training_state.stretch_seed(seed, step) + 1)  # a stochastic policy's draws: the same on a resumed job
        eval_env = Monitor(gym.make(env_id))
        eval_env.reset(seed=EVAL_SEED_OFFSET + seed)
        eval_env.action_space.seed(EVAL_SEED_OFFSET + seed)
        mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=episodes, deterministic=mode == "deterministic")
        eval_env.close()
        returns[mode] = float(mean_return)
    return returns


def run_job(
    config: str, seed: int, checkpoints: list[int], eval_episodes: int, out: str, env_id: str, save_model: bool = False
) -> str:
    """
    Train configuration ``config`` on ``env_id`` with ``seed`` to each of ``checkpoints``, evaluating at each, into
    ``<out>/<job>.json`` and its folder of training states, continuing from the last checkpoint a record holds.
    """
    from configs import full_settings_of, make_model

    harness.one_thread()
    path = harness.job_path(out, config, seed)
    states = path.with_suffix(".state")
    checkpoints = sorted(checkpoints)
    record = harness.read_record(path)
    if record is not None and record.get("format") != RECORD_FORMAT:
        raise ValueError(f"{path} is a record of another harness (format {record.get('format')}): move it away to rerun.")
    model = make_model(config, env_id, seed)
    settings, entry = full_settings_of(config, env_id)
    if record is None:
        record = {
            "format": RECORD_FORMAT,
            "config": config,
            "env": env_id,
            "seed": seed,
            "timesteps": checkpoints[-1],
            "config_hash": harness.settings_hash(settings),
            "settings": settings,
            "zoo_entry": entry,
            "commit": harness.checkout_commit(),
            "versions": harness.versions(VERSIONS),
            "evals": {},
            "evals_stochastic": {},
            "train_seconds": {},
        }
    elif record["config_hash"] != harness.settings_hash(settings):
        raise ValueError(f"{path} was made with other settings of {config!r} than benchmarks/configs.py's now: move it away.")
    train_seconds = max(record["train_seconds"].values(), default=0.0)
    if "state" in record:
        training_state.load_state(model, states, record["state"], str(path))
    for checkpoint in checkpoints:
        if checkpoint <= model.num_timesteps:
            continue
        training_state.start_stretch(model, seed, model.num_timesteps)
        start = time.perf_counter()
        model.learn(checkpoint - model.num_timesteps, reset_num_timesteps=False)
        train_seconds += time.perf_counter() - start
        state = training_state.save_state(model, states, checkpoint)  # before the record: a kill in between redoes it
        returns = evaluate(model, env_id, seed, checkpoint, eval_episodes)
        record["evals"][str(checkpoint)] = returns["deterministic"]
        record["evals_stochastic"][str(checkpoint)] = returns["stochastic"]
        record["train_seconds"][str(checkpoint)] = train_seconds
        if hasattr(model, "policy_spread"):
            record.setdefault("policy_spread", {})[str(checkpoint)] = model.logger.name_to_value.get("train/policy_spread")
        record["state"] = state
        record.setdefault("commits", {})[str(checkpoint)] = harness.checkout_commit()
        harness.write_record(path, record)
        training_state.drop_older_states(states, checkpoint)
        print(
            f"{env_id} {config} seed {seed}: {checkpoint} steps, return {returns['deterministic']:.1f} (deterministic), "
            f"{returns['stochastic']:.1f} (stochastic), {train_seconds:.0f} s",
            flush=True,
        )
    if save_model:
        (Path(out) / "models").mkdir(exist_ok=True)
        model.save(Path(out) / "models" / path.stem)
    record["seconds_per_step"] = train_seconds / model.num_timesteps
    record.setdefault("finished", harness.now())
    harness.write_record(path, record)
    return str(path)


def run_pool(jobs: list[tuple], workers: int) -> None:
    """:func:`run_job` of every job in ``workers`` processes, started in order (seed-major); a failed job stops no other."""
    print(f"{len(jobs)} jobs to run", flush=True)
    for result in harness.run_jobs(run_job, jobs, workers, keep_going=True):
        print("wrote", result, flush=True)


def run(args: argparse.Namespace) -> None:
    out = Path(args.out or default_out(args.env))
    out.mkdir(parents=True, exist_ok=True)
    checkpoints = [c for c in args.checkpoints if c <= args.timesteps] + [args.timesteps]
    checkpoints = sorted(set(checkpoints))
    jobs = [
        (config, seed, checkpoints, args.eval_episodes, str(out), args.env, args.save_models)
        for seed in args.seeds
        for config in args.configs
        if not is_finished(harness.job_path(out, config, seed), checkpoints)
    ]
    run_pool(jobs, args.workers)


def tracked_jobs(suite_name: str) -> set[tuple[str, str, int, str, int]]:
    """
    The jobs whose rows the tracked CSV holds at some checkpoint, as ``(algorithm, env, seed, config hash, step)``: the
    run folders stay on the machine that ran them, so a fresh checkout knows a finished job only from these rows.
    """
    from suite_results import MODES, read_suite_csv

    path = default_csv(suite_name)
    if not path.exists():
        return set()
    modes: dict[tuple, set[str]] = {}
    for row in read_suite_csv(path):
        modes.setdefault((row["algorithm"], row["env"], row["seed"], row["config"], row["step"]), set()).add(row["mode"])
    return {key for key, found in modes.items() if found == set(MODES)}


def suite_jobs(suite_name: str, algorithms: list[str], envs: list[str] | None, seeds: list[int] | None) -> list[tuple]:
    """
    The jobs of ``algorithms`` on the suite not yet finished, here or in the tracked CSV (a job with rows at every
    checkpoint, at the configuration's settings of now): seed by seed, each task's algorithms side by side.
    """
    suite = SUITES[suite_name]
    tracked = tracked_jobs(suite_name)
    hashes = {(config, env_id): config_hash(config, env_id) for config in algorithms for env_id in envs or suite.tasks}
    jobs = []
    for seed in seeds if seeds is not None else suite.seeds:
        for env_id in envs or suite.tasks:
            for config in algorithms:
                if seeds is None and seed not in SEEDS_BY_ALGORITHM.get(config, suite.seeds):
                    continue
                out = suite_out(suite_name, env_id)
                checkpoints = suite.checkpoints(env_id)
                in_csv = all((config, env_id, seed, hashes[config, env_id], c) in tracked for c in checkpoints)
                if not in_csv and not is_finished(harness.job_path(out, config, seed), checkpoints):
                    jobs.append((config, seed, checkpoints, suite.eval_episodes, str(out), env_id))
    return jobs


def suite(args: argparse.Namespace) -> None:
    for warning in harness.checkout_warnings(harness.checkout_commit(), "benchmarks/learning.py suite ..."):
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    for env_id in args.envs or SUITES[args.suite].tasks:
        suite_out(args.suite, env_id).mkdir(parents=True, exist_ok=True)
    random_returns(args.suite)
    run_pool(suite_jobs(args.suite, args.algorithms, args.envs, args.seeds), args.workers)


def random_returns(suite_name: str) -> Path:
    """The uniform-random policy's mean return on each task and seed's evaluation episodes (the score's zero)."""
    import gymnasium as gym

    suite = SUITES[suite_name]
    path = harness.LOGS / "suite" / suite_name / "random.json"
    found = harness.read_record(path) or {
        "commit": harness.checkout_commit(),
        "versions": harness.versions(VERSIONS),
        "returns": {},
    }
    for env_id in suite.tasks:
        for seed in suite.seeds:
            key = f"{env_id} {seed}"
            if key in found["returns"]:
                continue
            env = gym.make(env_id)
            env.reset(seed=EVAL_SEED_OFFSET + seed)
            env.action_space.seed(EVAL_SEED_OFFSET + seed)
            totals = []
            for _ in range(suite.eval_episodes):
                done, total = False, 0.0
                env.reset()
                while not done:
                    _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                    total += float(reward)
                    done = terminated or truncated
                totals.append(total)
            found["returns"][key] = float(np.mean(totals))
            harness.write_record(path, found)
    return path


# -- summaries ------------------------------------------------------------------------------------------------------


def summary(args: argparse.Namespace) -> None:
    from suite_results import markdown_summary

    records = [r for p in sorted(Path(args.out or default_out(args.env)).glob("*.json")) if (r := harness.read_record(p))]
    print(markdown_summary(records, args.checkpoints))


def csv(args: argparse.Namespace) -> None:
    from suite_results import write_suite_csv

    records = [
        r
        for env_id in SUITES[args.suite].tasks
        for p in sorted(suite_out(args.suite, env_id).glob("*.json"))
        if (r := harness.read_record(p))
    ]
    random = harness.read_record(harness.LOGS / "suite" / args.suite / "random.json")
    path = write_suite_csv(records, random, Path(args.csv or default_csv(args.suite)))
    print(f"wrote {path} ({len(records)} jobs)")


def default_csv(suite_name: str) -> Path:
    return Path(__file__).parent / "results" / "learning_suite" / f"{suite_name}.csv"


def report(args: argparse.Namespace) -> None:
    from suite_results import read_suite_csv, suite_report

    rows = read_suite_csv(Path(args.csv or default_csv(args.suite)))
    print(suite_report(rows, SUITES[args.suite], args.figures))


def compare(args: argparse.Namespace) -> None:
    from suite_results import compare_configurations, read_suite_csv

    rows = read_suite_csv(Path(args.csv or default_csv(args.suite)))
    print(compare_configurations(rows, args.candidate, args.baseline, SUITES[args.suite], mode=args.mode))


def main() -> None:
    parser = harness.parser(__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run", help="configurations on one task (screening)")
    run_parser.add_argument("--configs", nargs="*", default=DEFAULT_CONFIGS)
    harness.seeds_argument(run_parser, default=(0, 1, 2, 3, 4))
    run_parser.add_argument("--timesteps", type=int, default=20_000)
    run_parser.add_argument("--checkpoints", nargs="*", type=int, default=[5_000, 10_000, 20_000])
    run_parser.add_argument("--eval-episodes", type=int, default=10)
    harness.workers_argument(run_parser)
    run_parser.add_argument("--env", default="Pendulum-v1")
    run_parser.add_argument("--out", default=None, help="results folder (default: logs/pendulum or logs/<env id>)")
    run_parser.add_argument("--save-models", action="store_true", help="keep each final model in <out>/models")
    run_parser.set_defaults(handler=run)
    suite_parser = commands.add_parser("suite", help="algorithms on every task of a suite, into logs/suite/<suite>/")
    suite_parser.add_argument("--suite", default="mujoco", choices=sorted(SUITES))
    suite_parser.add_argument("--algorithms", nargs="+", required=True, help="configurations of benchmarks/configs.py")
    suite_parser.add_argument("--envs", nargs="*", default=None, help="a part of the suite's tasks (default: all)")
    harness.seeds_argument(suite_parser, default=None, help="default: the suite's (CrossQ 0-2)")
    harness.workers_argument(suite_parser)
    suite_parser.set_defaults(handler=suite)
    summary_parser = commands.add_parser("summary", help="markdown tables of a run folder")
    summary_parser.add_argument("--env", default="Pendulum-v1")
    summary_parser.add_argument("--out", default=None)
    summary_parser.add_argument("--checkpoints", nargs="*", type=int, default=None, help="only these (default: all)")
    summary_parser.set_defaults(handler=summary)
    for name, handler, text in (
        ("csv", csv, "the suite's records as its tracked CSV"),
        ("report", report, "normalised scores, IQM and optimality gap with intervals, figures"),
        ("compare", compare, "a candidate configuration against a baseline, by the rule for changing a default"),
    ):
        sub = commands.add_parser(name, help=text)
        sub.add_argument("--suite", default="mujoco", choices=sorted(SUITES))
        sub.add_argument("--csv", default=None, help="default: benchmarks/results/learning_suite/<suite>.csv")
        sub.set_defaults(handler=handler)
        if name == "report":
            sub.add_argument("--figures", default=None, help="a folder for the figures (default: none)")
        if name == "compare":
            sub.add_argument("candidate", help="ALGORITHM or ALGORITHM@COMMIT")
            sub.add_argument("baseline", help="ALGORITHM or ALGORITHM@COMMIT")
            sub.add_argument("--mode", default="both", choices=("deterministic", "stochastic", "both"))
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
