"""
A fictitious-play study: several configs of ``zoo_configs/fp``, every seed a job, run on a pool of processes into one
results folder per config (the same folders as ``sb3-difffp fp``, so ``sb3-difffp tournament`` and ``plot`` read them).
Resumable: a job started again continues its seed where it stopped.

    python benchmarks/fp_study.py run --configs zoo_configs/fp/mpe_adversary_{diffusion_ql,qsm,sac,td3}.yml \\
        --out benchmarks/logs/mpe_study --workers 2
    python benchmarks/fp_study.py summary --out benchmarks/logs/mpe_study
"""

import argparse
import multiprocessing
from pathlib import Path

import numpy as np

DEFAULT_OUT = Path(__file__).parent / "logs" / "fp_study"


def run_job(config_path: str, out: str, seed: int) -> str:
    import torch as th

    from sb3_difffp.experiments import run_experiment

    th.set_num_threads(1)
    folder = Path(out) / Path(config_path).stem
    run_experiment(config_path, folder, seeds=[seed])
    return f"{folder} seed {seed}"


def run(args: argparse.Namespace) -> None:
    from sb3_difffp.experiments import load_config

    jobs = [(config, args.out, seed) for config in args.configs for seed in (args.seeds or load_config(config).seeds)]
    # Seeds first: the first seed of every config finishes before any second seed starts.
    jobs.sort(key=lambda job: job[2])
    with multiprocessing.get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
        for result in pool.starmap(run_job, jobs, chunksize=1):
            print("finished", result, flush=True)


def summary(args: argparse.Namespace) -> None:
    from sb3_difffp.experiments import load_run

    runs = [load_run(folder) for folder in sorted(Path(args.out).iterdir()) if (folder / "config.yml").exists()]
    histories = {run.name: run.histories() for run in runs}
    n = max((len(h) for hs in histories.values() for h in hs), default=0)
    print("| best response | seeds done | " + " | ".join(str(k + 1) for k in range(n)) + " |")
    print("|---" * (n + 2) + "|")
    for name, seeds in histories.items():
        # Per iteration, the seeds that have reached it: a study still running shows its finished seeds' curve.
        cells = []
        for k in range(n):
            values = np.array([h[k]["exploitability"] for h in seeds if len(h) > k])
            if not len(values):
                cells.append("-")
                continue
            se = values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else 0.0
            cells.append(f"{values.mean():.2f} ± {se:.2f}")
        done = sum(len(h) == n for h in seeds)
        print(f"| {name} | {done} | " + " | ".join(cells) + " |")
    print(
        "\nwall time per finished seed [min]: "
        + ", ".join(
            f"{name} {np.mean([sum(r['seconds'] for r in h) for h in seeds if len(h) == n]) / 60:.0f}"
            for name, seeds in histories.items()
            if any(len(h) == n for h in seeds)
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run")
    run_parser.add_argument("--configs", nargs="+", required=True)
    run_parser.add_argument("--seeds", nargs="*", type=int, default=None, help="default: each config's seeds")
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
