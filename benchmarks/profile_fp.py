"""
Where the time of a fictitious-play run goes: one run of a config under cProfile, split into the parts of an
iteration (the best responses' updates, their own actions, the opponent's inference, the game, the evaluation games,
the run folder's files), each as a share of the whole.

    OMP_NUM_THREADS=1 python benchmarks/profile_fp.py zoo_configs/fp/table1/diffusion_ql.yml --iterations 3 \
        --br-timesteps 2500 --out benchmarks/logs/profile_fp/table1_diffusion_ql
    python benchmarks/profile_fp.py --stats benchmarks/logs/profile_fp/table1_diffusion_ql/run.prof

The shares are cumulative times of the functions below, which nest: "train" and "collect" add up to the best
responses' ``learn``; the opponent's inference is part of "collect"; the game's steps are
counted wherever they are played.
"""

import cProfile
import dataclasses
import pstats
import tempfile
from pathlib import Path

import harness

# (part, file suffix, function name): cumulative time of that function
PARTS = [
    ("whole run", "fictitious_play/trainer.py", "learn"),
    ("best responses (learn)", "diffusion_ql/diffusion_ql.py", "learn"),
    ("  updates (train)", "diffusion/off_policy.py", "train"),
    ("    critic update", "diffusion/off_policy.py", "_train_critic"),
    ("      target actions (EMA actor's chain)", "diffusion/off_policy.py", "_target_actions"),
    ("    actor loss", "diffusion_ql/diffusion_ql.py", "_actor_loss"),
    ("      refinement steps", "diffusion_ql/diffusion_ql.py", "_refine_actions"),
    ("  collection (collect_rollouts)", "stable_baselines3/common/off_policy_algorithm.py", "collect_rollouts"),
    ("    the learner's own actions", "stable_baselines3/common/off_policy_algorithm.py", "_sample_action"),
    ("    the opponent's inference", "fictitious_play/mixture.py", "predict_members"),
    ("evaluation games (payoff table, best-response returns)", "fictitious_play/payoffs.py", "play"),
    ("the game's steps (in collection and in evaluation games)", "envs/mpe_adversary.py", "step"),
    ("pools: writes and verified reads", "fictitious_play/pool.py", "add"),
    ("history and progress files", "store/run_directory.py", "write_history"),
]


def breakdown(stats_file: str) -> list[dict]:
    """Cumulative seconds and share of the whole of each part in :data:`PARTS`."""
    stats = pstats.Stats(stats_file).stats  # {(file, line, name): (cc, nc, tottime, cumtime, callers)}
    rows = []
    for part, suffix, name in PARTS:
        # a recursive function's outermost cumulative time is the largest of its entries
        seconds = max((v[3] for (f, _, n), v in stats.items() if f.endswith(suffix) and n == name), default=0.0)
        rows.append({"part": part, "seconds": seconds})
    whole = rows[0]["seconds"] or 1.0
    for row in rows:
        row["share"] = row["seconds"] / whole
    return rows


def shortened_run(config_path: str, iterations: int, br_timesteps: int, folder: Path, seed: int):
    """The config's fictitious play for one seed, shortened to ``iterations`` of ``br_timesteps`` steps, in ``folder``."""
    from sb3_difffp.experiments.config import load_config
    from sb3_difffp.experiments.running import fictitious_play

    config = dataclasses.replace(load_config(config_path), n_iterations=iterations, br_timesteps=br_timesteps)
    return fictitious_play(config, folder, seed)


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("config", nargs="?")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--br-timesteps", type=int, default=2500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="folder for run.prof and breakdown.json (default: a temporary one)")
    parser.add_argument("--stats", default=None, help="only print the breakdown of this profile")
    args = parser.parse_args()
    if args.stats is None:
        if args.config is None:
            parser.error("give a config, or --stats FILE")
        harness.one_thread()
        out = Path(args.out or tempfile.mkdtemp())
        out.mkdir(parents=True, exist_ok=True)
        fp = shortened_run(args.config, args.iterations, args.br_timesteps, out / "run", args.seed)
        profiler = cProfile.Profile()
        profiler.runcall(fp.learn)
        args.stats = str(out / "run.prof")
        profiler.dump_stats(args.stats)
    rows = breakdown(args.stats)
    for row in rows:
        print(f"{row['part']:<58} {row['seconds']:9.1f} s  {100 * row['share']:5.1f} %")
    harness.write_record(Path(args.stats).with_name("breakdown.json"), rows, indent=1, newline=True)


if __name__ == "__main__":
    main()
