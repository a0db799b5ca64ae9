"""Learning curves and wall time per environment step on Pendulum-v1: DiffusionQL against SB3's SAC and TD3.

Every (configuration, seed) is one job, run in a pool of worker processes with one torch thread each,
seed-major so that the configurations of a seed run side by side, under the same load. A job trains to
each checkpoint, evaluates there (deterministic actions, ``--eval-episodes`` episodes on an evaluation
env seeded identically for every configuration), and writes ``<out>/<config>__seed<k>.json``. Finished
jobs are skipped, so an interrupted study resumes where it stopped.

    python benchmarks/pendulum.py run --seeds 0 1 2 3 4 --timesteps 20000 --workers 2
    python benchmarks/pendulum.py summary            # markdown table for RESULTS.md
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
DEFAULT_OUT = Path(__file__).parent / "logs" / "pendulum"
DEFAULT_CONFIGS = [
    "SAC",
    "TD3",
    "DiffusionQL action_gradient",
    "DiffusionQL action_gradient no-persist",
    "DiffusionQL q_loss",
]


def job_path(out: Path, config: str, seed: int) -> Path:
    return out / f"{config.replace(' ', '_').replace('=', '')}__seed{seed}.json"


def run_job(config: str, seed: int, timesteps: int, checkpoints: list[int], eval_episodes: int, out: str) -> str:
    import torch as th
    from configs import make_model
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    th.set_num_threads(1)
    path = job_path(Path(out), config, seed)
    if path.exists():  # finished by another run meanwhile
        return str(path)
    model = make_model(config, "Pendulum-v1", seed)
    record: dict = {"config": config, "seed": seed, "timesteps": timesteps, "evals": {}, "train_seconds": {}}
    train_seconds = 0.0
    for checkpoint in sorted(c for c in checkpoints if c <= timesteps):
        start = time.perf_counter()
        model.learn(checkpoint - model.num_timesteps, reset_num_timesteps=False)
        train_seconds += time.perf_counter() - start
        eval_env = Monitor(gym.make("Pendulum-v1"))
        eval_env.reset(seed=10_000 + seed)
        eval_env.action_space.seed(10_000 + seed)
        mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=True)
        record["evals"][str(checkpoint)] = float(mean_return)
        record["train_seconds"][str(checkpoint)] = train_seconds
        print(f"{config} seed {seed}: {checkpoint} steps, return {mean_return:.1f}, {train_seconds:.0f} s", flush=True)
    record["seconds_per_step"] = train_seconds / model.num_timesteps
    record["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2))
    os.replace(tmp, path)  # a killed job leaves no half-written result
    return str(path)


def run(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (config, seed, args.timesteps, args.checkpoints, args.eval_episodes, str(out))
        for seed in args.seeds
        for config in args.configs
        if not job_path(out, config, seed).exists()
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


def summary(args: argparse.Namespace) -> None:
    records = [json.loads(p.read_text()) for p in sorted(Path(args.out).glob("*.json"))]
    by_config: dict[str, list[dict]] = {}
    for record in records:
        by_config.setdefault(record["config"], []).append(record)
    checkpoints = sorted({int(c) for r in records for c in r["evals"]})
    header = "| configuration | seeds | " + " | ".join(f"return at {c // 1000}k" for c in checkpoints)
    # Wall time of whole learn() loops: jobs ran two at a time under varying load, so compare speed with speed.py.
    print(header + " | ms per env step |")
    print("|---" * (len(checkpoints) + 3) + "|")
    for config, rows in by_config.items():
        cells = []
        for c in checkpoints:
            values = [r["evals"][str(c)] for r in rows if str(c) in r["evals"]]
            cells.append(mean_ci(values) if values else "")
        ms = 1e3 * np.mean([r["seconds_per_step"] for r in rows])
        print(f"| {config} | {len(rows)} | " + " | ".join(cells) + f" | {ms:.1f} |")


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
    run_parser.add_argument("--out", default=str(DEFAULT_OUT))
    run_parser.set_defaults(handler=run)
    summary_parser = commands.add_parser("summary")
    summary_parser.add_argument("--out", default=str(DEFAULT_OUT))
    summary_parser.set_defaults(handler=summary)
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
