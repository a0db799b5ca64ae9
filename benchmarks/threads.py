"""Environment steps per second of DiffusionQL and SAC (the default networks) on Pendulum-v1 with 1 torch thread
against torch's default, in the same process, the settings interleaved round after round (the machine is shared).

Each measurement is ``learn(learning_starts + updates)`` of a fresh model with one gradient step per environment step
after ``learning_starts`` uniform-random steps: what a user of the Python API runs.

    python benchmarks/threads.py --rounds 4 --updates 300 --out benchmarks/logs/threads.json
    python benchmarks/threads.py --rounds 4 --updates 300 --busy 1 --out benchmarks/logs/threads_busy.json

``--busy N`` runs N processes that spin on a core meanwhile: another job on the machine, as on a shared one.
"""

import multiprocessing
import os
import statistics
import time

import harness
import torch as th
from stable_baselines3 import SAC

from sb3_difffp import DiffusionQL

ALGOS = {"diffusion_ql": DiffusionQL, "sac": SAC}


def steps_per_second(algo: str, threads: int, updates: int, learning_starts: int, seed: int) -> float:
    th.set_num_threads(threads)
    model = ALGOS[algo]("MlpPolicy", "Pendulum-v1", learning_starts=learning_starts, seed=seed, device="cpu")
    steps = learning_starts + updates
    start = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - start)


def spin() -> None:
    while True:
        pass


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--learning-starts", type=int, default=100)
    parser.add_argument("--busy", type=int, default=0, help="processes spinning on a core meanwhile (default: 0)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    spinners = [multiprocessing.Process(target=spin, daemon=True) for _ in range(args.busy)]
    for process in spinners:
        process.start()
    default = th.get_num_threads()
    settings = sorted({1, default})
    print(f"torch {th.__version__}, {os.cpu_count()} CPUs, torch's default {default} threads, {args.busy} busy process(es)")
    results: dict[str, dict[int, list[float]]] = {algo: {n: [] for n in settings} for algo in ALGOS}
    for round_ in range(args.rounds):
        for algo in ALGOS:
            for threads in settings:
                rate = steps_per_second(algo, threads, args.updates, args.learning_starts, seed=round_)
                results[algo][threads].append(rate)
                print(f"round {round_}: {algo}, {threads} thread(s): {rate:.0f} steps/s", flush=True)
    for process in spinners:
        process.terminate()
    summary = {}
    for algo, by_threads in results.items():
        medians = {n: statistics.median(rates) for n, rates in by_threads.items()}
        summary[algo] = {"steps_per_second": medians, "speedup_of_1_thread": medians[1] / medians[default]}
        print(
            f"{algo}: "
            + ", ".join(f"{n} thread(s) {rate:.0f} steps/s" for n, rate in medians.items())
            + f"; 1 thread is {medians[1] / medians[default]:.2f}x the default"
        )
    if args.out:
        record = {
            "default_threads": default,
            "busy": args.busy,
            "load_average": os.getloadavg(),
            "updates": args.updates,
            "rounds": args.rounds,
            "results": results,
            "summary": summary,
        }
        harness.write_record(args.out, record)


if __name__ == "__main__":
    main()
