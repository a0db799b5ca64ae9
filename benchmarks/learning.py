"""Learning curves and wall time per environment step: DiffusionQL against SB3's SAC and TD3 (Pendulum-v1, MuJoCo).

Every (configuration, seed) is one job, run in a pool of worker processes with one torch thread each,
seed-major so that the configurations of a seed run side by side, under the same load. A job trains to
each checkpoint, evaluates there (deterministic and stochastic actions, ``--eval-episodes`` episodes each on
an evaluation env seeded identically for every configuration), and writes ``<out>/<config>__seed<k>.json``. Finished
jobs are skipped, so an interrupted study resumes where it stopped.

    python benchmarks/learning.py run --seeds 0 1 2 3 4 --timesteps 20000 --workers 2
    python benchmarks/learning.py summary            # markdown tables for RESULTS.md (rliable IQM intervals)
"""

import argparse
import json
import multiprocessing
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

# Two-sided 95% Student t quantiles by degrees of freedom (confidence intervals of a mean over a few seeds).
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}
LOGS = Path(__file__).parent / "logs"
# The learners at their defaults; the named variants of benchmarks/configs.py are asked for with --configs.
DEFAULT_CONFIGS = ["SAC", "TD3", "DiffusionQL", "QSM"]


def default_out(env_id: str) -> Path:
    """``logs/pendulum`` for Pendulum-v1 (where its studies have always been), ``logs/<env id>`` for any other task."""
    return LOGS / ("pendulum" if env_id == "Pendulum-v1" else env_id.lower())


def job_path(out: Path, config: str, seed: int) -> Path:
    return out / f"{config.replace(' ', '_').replace('=', '').replace('/', '-')}__seed{seed}.json"


def is_finished(path: Path, checkpoints: list[int] | None = None) -> bool:
    """Whether the job of ``path`` has finished, or (given ``checkpoints``) has been evaluated at every one of them."""
    if not path.exists():
        return False
    record = json.loads(path.read_text())
    if checkpoints is not None and all(str(c) in record["evals"] for c in checkpoints):
        return True
    return "finished" in record


def write_record(path: Path, record: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2))
    os.replace(tmp, path)  # a killed job leaves no half-written result


def run_job(
    config: str,
    seed: int,
    timesteps: int,
    checkpoints: list[int],
    eval_episodes: int,
    out: str,
    save_models: bool,
    env_id: str = "Pendulum-v1",
) -> str:
    import torch as th
    from configs import ENV_KWARGS, make_model
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    th.set_num_threads(1)
    path = job_path(Path(out), config, seed)
    if is_finished(path, [c for c in checkpoints if c <= timesteps]):  # finished by another run meanwhile
        return str(path)
    model = make_model(config, env_id, seed, **ENV_KWARGS.get(env_id, {}))
    record: dict = {"config": config, "env": env_id, "seed": seed, "timesteps": timesteps, "evals": {}, "train_seconds": {}}
    train_seconds = 0.0
    for checkpoint in sorted(c for c in checkpoints if c <= timesteps):
        start = time.perf_counter()
        model.learn(checkpoint - model.num_timesteps, reset_num_timesteps=False)
        train_seconds += time.perf_counter() - start
        returns = {}
        candidates = getattr(model.policy, "deterministic_candidates", 1)
        # A best-of-N deterministic action is also scored as one sample (N = 1): the same training, both actions. Neither
        # draws from torch's generator, so the training after the checkpoint is the same.
        modes = ("deterministic", "stochastic", "one_sample") if candidates > 1 else ("deterministic", "stochastic")
        for mode in modes:
            eval_env = Monitor(gym.make(env_id))
            eval_env.reset(seed=10_000 + seed)
            eval_env.action_space.seed(10_000 + seed)
            if candidates > 1:  # a diffusion policy's deterministic action; SAC and TD3 have no such attribute
                model.policy.deterministic_candidates = 1 if mode == "one_sample" else candidates
            deterministic = mode != "stochastic"
            mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=deterministic)
            returns[mode] = float(mean_return)
        if candidates > 1:
            model.policy.deterministic_candidates = candidates
            record.setdefault("evals_one_sample", {})[str(checkpoint)] = returns["one_sample"]
        record["evals"][str(checkpoint)] = returns["deterministic"]
        record.setdefault("evals_stochastic", {})[str(checkpoint)] = returns["stochastic"]
        record["train_seconds"][str(checkpoint)] = train_seconds
        if hasattr(model, "policy_spread"):
            record.setdefault("policy_spread", {})[str(checkpoint)] = model.logger.name_to_value.get("train/policy_spread")
        print(
            f"{config} seed {seed}: {checkpoint} steps, return {returns['deterministic']:.1f} (deterministic), "
            f"{returns['stochastic']:.1f} (stochastic), {train_seconds:.0f} s",
            flush=True,
        )
        write_record(path, record)
    if save_models:
        (Path(out) / "models").mkdir(exist_ok=True)
        model.save(Path(out) / "models" / path.stem)
    record["seconds_per_step"] = train_seconds / model.num_timesteps
    record["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    write_record(path, record)
    return str(path)


def run(args: argparse.Namespace) -> None:
    out = Path(args.out or default_out(args.env))
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (config, seed, args.timesteps, args.checkpoints, args.eval_episodes, str(out), args.save_models, args.env)
        for seed in args.seeds
        for config in args.configs
        if not is_finished(job_path(out, config, seed), [c for c in args.checkpoints if c <= args.timesteps])
    ]
    print(f"{len(jobs)} jobs to run", flush=True)
    with multiprocessing.get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
        for result in pool.starmap(run_job, jobs, chunksize=1):
            print("wrote", result, flush=True)


def mean_ci(values: list[float]) -> str:
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return f"{values.mean():.0f} (n=1)"
    half = T_975.get(len(values) - 1, 1.96) * values.std(ddof=1) / np.sqrt(len(values))
    return f"{values.mean():.0f} ± {half:.0f}"


def iqm_interval(values: list[float], reps: int = 2000) -> str:
    """The interquartile mean over seeds with rliable's 95% stratified-bootstrap interval."""
    try:
        from rliable import library as rly
        from rliable import metrics
    except (ImportError, TypeError) as error:
        # rliable imports arch, which fails with a TypeError under pandas 3: the benchmarks extra pins pandas < 3.
        raise ImportError(
            f"The summary's IQM intervals need rliable with pandas < 3 ({error}): pip install -e '.[benchmarks]'."
        ) from error

    scores = {"run": np.asarray(values, dtype=float).reshape(-1, 1)}
    point, interval = rly.get_interval_estimates(scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    low, high = interval["run"][:, 0]
    return f"{point['run'][0]:.0f} [{low:.0f}, {high:.0f}]"


def summary(args: argparse.Namespace) -> None:
    records = [json.loads(p.read_text()) for p in sorted(Path(args.out or default_out(args.env)).glob("*.json"))]
    unfinished = [f"{r['config']} seed {r['seed']}" for r in records if "finished" not in r]
    if unfinished:
        print("still running (checkpoints so far included):", ", ".join(unfinished))
    by_config: dict[str, list[dict]] = {}
    for record in records:
        by_config.setdefault(record["config"], []).append(record)
    checkpoints = sorted({int(c) for r in records for c in r["evals"]})
    if args.checkpoints:
        checkpoints = [c for c in checkpoints if c in args.checkpoints]
    tables = [("deterministic", "evals"), ("stochastic", "evals_stochastic")]
    if any("evals_one_sample" in r for r in records):
        tables.append(("deterministic, one sample (best-of-N configurations)", "evals_one_sample"))
    for title, key in tables:
        print(f"\n{title} evaluation: mean ± 95% t-interval over seeds; IQM [95% bootstrap interval]\n")
        header = "| configuration | seeds | " + " | ".join(f"{c // 1000}k mean | {c // 1000}k IQM" for c in checkpoints)
        print(header + " |")
        print("|---" * (2 * len(checkpoints) + 2) + "|")
        for config, rows in by_config.items():
            cells = []
            for c in checkpoints:
                values = [r[key][str(c)] for r in rows if str(c) in r.get(key, {})]
                cells += [mean_ci(values), iqm_interval(values)] if values else ["", ""]
            print(f"| {config} | {len(rows)} | " + " | ".join(cells) + " |")
    print("\nper seed, deterministic evaluation at " + " / ".join(f"{c // 1000}k" for c in checkpoints) + "\n")
    seeds = sorted({r["seed"] for r in records})
    print("| configuration | " + " | ".join(f"seed {s}" for s in seeds) + " |")
    print("|---" * (len(seeds) + 1) + "|")
    for config, rows in by_config.items():
        by_seed = {r["seed"]: r for r in rows}
        cells = [
            " / ".join(f"{by_seed[s]['evals'][str(c)]:.0f}" if str(c) in by_seed[s]["evals"] else "-" for c in checkpoints)
            if s in by_seed
            else ""
            for s in seeds
        ]
        print(f"| {config} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run")
    run_parser.add_argument("--configs", nargs="*", default=DEFAULT_CONFIGS)
    run_parser.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2, 3, 4])
    run_parser.add_argument("--timesteps", type=int, default=20_000)
    run_parser.add_argument("--checkpoints", nargs="*", type=int, default=[5_000, 10_000, 20_000])
    run_parser.add_argument("--eval-episodes", type=int, default=10)
    run_parser.add_argument("--workers", type=int, default=2)
    run_parser.add_argument("--env", default="Pendulum-v1")
    run_parser.add_argument("--out", default=None, help="results folder (default: logs/pendulum or logs/<env id>)")
    run_parser.add_argument("--save-models", action="store_true", help="keep each final model in <out>/models")
    run_parser.set_defaults(handler=run)
    summary_parser = commands.add_parser("summary")
    summary_parser.add_argument("--env", default="Pendulum-v1")
    summary_parser.add_argument("--out", default=None)
    summary_parser.add_argument("--checkpoints", nargs="*", type=int, default=None, help="only these (default: all)")
    summary_parser.set_defaults(handler=summary)
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
