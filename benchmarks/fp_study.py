"""
A fictitious-play study: several configs of ``zoo_configs/fp``, every seed a job, run on a pool of processes into one
results folder per config (the same folders as ``sb3-difffp fp``, so ``sb3-difffp tournament`` and ``plot`` read them).
Resumable: a job started again continues its seed where it stopped.

    python benchmarks/fp_study.py run --configs zoo_configs/fp/mpe_adversary_{diffusion_ql,qsm,sac,td3}.yml \\
        --out benchmarks/logs/mpe_study --workers 2
    python benchmarks/fp_study.py summary --out benchmarks/logs/mpe_study

``score`` scores the average profiles of every run and seed with one common learner (``sb3-difffp exploitability``),
one job per (run, seed, iteration), each written to its own CSV as it finishes, so a stopped scoring resumes; the rows
are merged into ``<out>/scores/exploitability.csv`` (``--scores-dir`` names another folder, for a second scorer):

    python benchmarks/fp_study.py score --out benchmarks/logs/table1 --learner sac --timesteps 10000 \\
        --hyperparams "{learning_starts: 500, batch_size: 256, gamma: 0.95, policy_kwargs: 'dict(net_arch=[64, 64])'}" \\
        --eval-episodes 20 --iterations 2 4 6 8 --workers 2
"""

import argparse
from pathlib import Path

import harness
import numpy as np

DEFAULT_OUT = harness.LOGS / "fp_study"


def run_job(config_path: str, out: str, seed: int) -> str:
    from sb3_difffp.experiments import run_experiment

    harness.one_thread()
    folder = Path(out) / Path(config_path).stem
    run_experiment(config_path, folder, seeds=[seed])
    return f"{folder} seed {seed}"


def run(args: argparse.Namespace) -> None:
    from sb3_difffp.experiments import load_config

    jobs = [(config, args.out, seed) for config in args.configs for seed in (args.seeds or load_config(config).seeds)]
    # Seeds first: the first seed of every config finishes before any second seed starts.
    jobs.sort(key=lambda job: job[2])
    for result in harness.run_jobs(run_job, jobs, args.workers):
        print("finished", result, flush=True)


def score_job(
    seed_dir: str, name: str, k: int, learner: str, hyperparams: dict, timesteps: int, episodes: int, out: str
) -> str:
    from sb3_difffp.common.io import write_atomically
    from sb3_difffp.experiments import load_run, score_runs
    from sb3_difffp.experiments.runs import rows_csv

    harness.one_thread()
    rows = score_runs([load_run(seed_dir, name=name)], learner, hyperparams, timesteps, [k], episodes)
    write_atomically(Path(out), rows_csv(rows).encode())
    return f"{name} {Path(seed_dir).name} iteration {k}: {rows[0]['exploitability']:.3f}"


def merge_scores(folder: Path) -> Path:
    """Every finished job's rows, in one CSV sorted by run, seed and iteration."""
    import csv

    from sb3_difffp.common.io import write_atomically
    from sb3_difffp.experiments.runs import rows_csv

    rows = []
    for path in sorted(folder.glob("*/*.csv")):
        with open(path) as file:
            rows += list(csv.DictReader(file))
    rows.sort(key=lambda row: (row["run"], int(row["seed"]), int(row["n_best_responses"])))
    merged = folder / "exploitability.csv"
    if rows:
        write_atomically(merged, rows_csv(rows).encode())
    return merged


def score(args: argparse.Namespace) -> None:
    import yaml

    from sb3_difffp.experiments import load_run
    from sb3_difffp.store.run_directory import RunDirectory, RunFolderInUseError

    hyperparams = yaml.safe_load(args.hyperparams) if args.hyperparams else {}
    folder = Path(args.out) / args.scores_dir
    jobs = []
    for run_dir in sorted(Path(args.out).iterdir()):
        if not (run_dir / "config.yml").exists() or (args.runs and run_dir.name not in args.runs):
            continue
        run = load_run(run_dir)
        for seed_dir in run.seed_dirs:
            try:  # scoring takes the seed's lock: one a run still holds is left for a later call
                with RunDirectory(seed_dir).lock():
                    pass
            except RunFolderInUseError:
                print(f"{seed_dir} is in use, scored once its run stops", flush=True)
                continue
            completed = len(RunDirectory(seed_dir).read_history())
            for k in args.iterations:
                target = folder / run.name / f"{seed_dir.name}_{k}.csv"
                if k <= completed and not harness.done(target):
                    target.parent.mkdir(parents=True, exist_ok=True)
                    jobs.append(
                        (
                            str(seed_dir),
                            run.name,
                            k,
                            args.learner,
                            hyperparams,
                            args.timesteps,
                            args.eval_episodes,
                            str(target),
                        )
                    )
    # Iterations first: every run's curve gets its early points before any run's late ones.
    jobs.sort(key=lambda job: (job[2], job[1], job[0]))
    print(f"{len(jobs)} scoring jobs", flush=True)
    for result in harness.run_jobs(score_job, jobs, args.workers):
        print("scored", result, flush=True)
        merge_scores(folder)
    print("written to", merge_scores(folder))


def summary(args: argparse.Namespace) -> None:
    from sb3_difffp.experiments import load_run

    runs = [load_run(folder) for folder in sorted(Path(args.out).iterdir()) if (folder / "config.yml").exists()]
    histories = {run.name: run.histories() for run in runs}
    n = max((len(h) for hs in histories.values() for h in hs), default=0)
    header = ["best response", "seeds done", *range(1, n + 1)]
    print(harness.markdown_row(header))
    print(harness.markdown_rule(len(header)))
    for name, seeds in histories.items():
        # Per iteration, the seeds that have reached it: a study still running shows its finished seeds' curve.
        cells = []
        for k in range(n):
            values = np.array([h[k]["exploitability"] for h in seeds if len(h) > k])
            if not len(values):
                cells.append("-")
                continue
            mean, se = harness.mean_and_se(values)
            cells.append(f"{mean:.2f} ± {se:.2f}")
        print(harness.markdown_row([name, sum(len(h) == n for h in seeds), *cells]))
    print(
        "\nwall time per finished seed [min]: "
        + ", ".join(
            f"{name} {np.mean([sum(r['seconds'] for r in h) for h in seeds if len(h) == n]) / 60:.0f}"
            for name, seeds in histories.items()
            if any(len(h) == n for h in seeds)
        )
    )


def main() -> None:
    # harness.run_jobs ends the workers with this process on a SIGTERM: the runs resume from their folders.
    parser = harness.parser(__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run")
    run_parser.add_argument("--configs", nargs="+", required=True)
    harness.seeds_argument(run_parser, default=None, help="default: each config's seeds")
    harness.workers_argument(run_parser)
    run_parser.add_argument("--out", default=str(DEFAULT_OUT))
    run_parser.set_defaults(handler=run)
    score_parser = commands.add_parser("score")
    score_parser.add_argument("--out", default=str(DEFAULT_OUT), help="the study's folder, as given to run")
    score_parser.add_argument("--runs", nargs="*", default=None, help="only these runs (folder names; default: all)")
    score_parser.add_argument("--learner", default="sac")
    score_parser.add_argument("--hyperparams", default=None, help="the scoring learner's hyperparams, as a YAML mapping")
    score_parser.add_argument("--timesteps", type=int, required=True)
    score_parser.add_argument("--eval-episodes", type=int, default=None)
    score_parser.add_argument("--iterations", type=int, nargs="+", required=True)
    harness.workers_argument(score_parser)
    score_parser.add_argument(
        "--scores-dir", default="scores", help="the subfolder of --out for the rows (another per scoring learner)"
    )
    score_parser.set_defaults(handler=score)
    summary_parser = commands.add_parser("summary")
    summary_parser.add_argument("--out", default=str(DEFAULT_OUT))
    summary_parser.set_defaults(handler=summary)
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
