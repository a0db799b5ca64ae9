"""
Wall time of fictitious-play seeds, several configs side by side: each round runs one shortened seed of every config
(the same iterations and best-response steps for all), one after the other in this process, in a fresh run folder,
so that the configs of a round share the machine's load; the ratio of each config's time to the reference config's
is taken within a round and summarised over rounds. On a shared machine the ratio is the figure to quote, not the
seconds.

    OMP_NUM_THREADS=1 python benchmarks/fp_speed.py --configs zoo_configs/fp/table1/sac.yml \
        zoo_configs/fp/table1/diffusion_ql.yml zoo_configs/fp/table1_fast/diffusion_ql.yml \
        --iterations 3 --br-timesteps 2500 --rounds 2 --out benchmarks/results/table1_speed/fp_speed.json

The first config is the reference. Shortening keeps an iteration's work per step (the best responses' updates and
actions, the opponent's inference) but not the share of the payoff table's evaluation games, which grows with the
number of members: a full seed's ratio can differ a little.
"""

import platform
import statistics
import tempfile
import time
from pathlib import Path

import harness
from profile_fp import shortened_run


def time_seed(config_path: str, iterations: int, br_timesteps: int, seed: int) -> float:
    """Seconds of ``learn`` of one shortened seed of the config, in a fresh temporary run folder."""
    with tempfile.TemporaryDirectory() as folder:
        fp = shortened_run(config_path, iterations, br_timesteps, Path(folder) / "run", seed)
        start = time.perf_counter()
        fp.learn()
        return time.perf_counter() - start


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--configs", nargs="+", required=True, help="fictitious-play configs; the first is the reference")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--br-timesteps", type=int, default=2500)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="JSON file for the per-round seconds and ratios")
    args = parser.parse_args()
    harness.one_thread()
    seconds: dict[str, list[float]] = {path: [] for path in args.configs}
    for round_ in range(args.rounds):
        for path in args.configs:
            seconds[path].append(time_seed(path, args.iterations, args.br_timesteps, args.seed))
            print(f"round {round_}: {path}: {seconds[path][-1]:.1f} s", flush=True)
    reference = args.configs[0]
    rows = []
    for path in args.configs:
        ratios = [s / r for s, r in zip(seconds[path], seconds[reference])]
        rows.append(
            {"config": path, "seconds": seconds[path], "ratio_to_reference": ratios, "median_ratio": statistics.median(ratios)}
        )
        print(f"{path:<50} median {statistics.median(seconds[path]):7.1f} s  {statistics.median(ratios):5.2f}x {reference}")
    if args.out:
        result = {
            "date": harness.today(),
            "machine": f"{platform.machine()}, torch threads 1",
            "iterations": args.iterations,
            "br_timesteps": args.br_timesteps,
            "rounds": args.rounds,
            "seed": args.seed,
            "reference": reference,
            "rows": rows,
        }
        harness.write_record(args.out, result, indent=1, newline=True)


if __name__ == "__main__":
    main()
