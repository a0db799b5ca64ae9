"""
Wall time of a fictitious-play iteration with the two best responses trained one after the other here
(``executor="local"``) or as two parallel Ray tasks (``executor="ray"``, a local Ray of 2 CPUs), side by side.

    python benchmarks/ray_executor.py --iterations 3 --br-timesteps 800 --rounds 2 --out benchmarks/logs/ray_executor.json

Each round runs both executors on fresh folders with the same seed (their pools come out identical); the first
Ray iteration includes starting the workers, so it is reported apart.
"""

import json
import tempfile
import time
from pathlib import Path

import harness
import numpy as np


def iteration_times(executor: str, iterations: int, br_timesteps: int, seed: int) -> list[float]:
    from sb3_difffp import DiffusionQL, FictitiousPlay
    from sb3_difffp.envs import hide_and_seek

    fp = FictitiousPlay(
        hide_and_seek,
        DiffusionQL,
        {"learning_starts": 100, "policy_kwargs": {"net_arch": [64, 64]}},
        n_iterations=iterations,
        br_timesteps=br_timesteps,
        save_dir=Path(tempfile.mkdtemp()) / executor,
        seed=seed,
        eval_episodes=50,
        executor=executor,
    )
    times = []
    for k in range(1, iterations + 1):
        start = time.perf_counter()
        fp.learn(k)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--br-timesteps", type=int, default=800)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default=str(harness.LOGS / "ray_executor.json"))
    args = parser.parse_args()
    import os

    import ray

    os.environ.setdefault("RAY_worker_niceness", "0")
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    ray_init = time.perf_counter() - start
    results: dict[str, list[list[float]]] = {"local": [], "ray": []}
    for round_ in range(args.rounds):
        for executor in ("local", "ray"):
            results[executor].append(iteration_times(executor, args.iterations, args.br_timesteps, seed=round_))
            print(executor, [f"{t:.1f}" for t in results[executor][-1]], flush=True)
    # Iterations after the first: the Ray workers are up, and both executors do the same work.
    steady = {executor: float(np.median([t for times in runs for t in times[1:]])) for executor, runs in results.items()}
    summary = {
        "ray_init_s": ray_init,
        "first_iteration_s": {executor: float(np.median([times[0] for times in runs])) for executor, runs in results.items()},
        "iteration_s": steady,
        "speedup": steady["local"] / steady["ray"],
        "runs": results,
        "settings": vars(args),
    }
    print(json.dumps({key: value for key, value in summary.items() if key != "runs"}, indent=2))
    harness.write_record(args.out, summary)


if __name__ == "__main__":
    main()
