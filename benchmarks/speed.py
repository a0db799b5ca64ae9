"""Per-update and per-action cost of DiffusionQL against SB3's SAC and TD3, measured side by side.

Each configuration gets a model on Pendulum-v1 whose buffer holds 1000 uniform-random transitions;
then, interleaving the configurations round after round (the machine is shared and noisy), we time
``train(gradient_steps=n)`` and single-observation ``predict``. Ratios are to SAC of the same round.

    python benchmarks/speed.py --rounds 5 --updates 200 --actions 500 --out benchmarks/logs/speed.json
"""

import argparse
import json
import statistics
import time

import numpy as np
import torch as th
from configs import CONFIGS, make_model


def make(name: str, seed: int = 0):
    model = make_model(name, "Pendulum-v1", seed, learning_starts=1000)
    model.learn(1000)  # fills the buffer with uniform-random steps, no update yet
    if hasattr(model, "refinement_starts"):
        model.refinement_starts = 0  # time the whole update, refinement included, not the first updates without it
    return model


def time_updates(model, n: int) -> float:
    model.train(gradient_steps=2, batch_size=256)  # warm-up
    start = time.perf_counter()
    model.train(gradient_steps=n, batch_size=256)
    return (time.perf_counter() - start) / n


def time_actions(model, n: int) -> float:
    obs = model.get_env().reset()
    model.predict(obs, deterministic=False)
    start = time.perf_counter()
    for _ in range(n):
        model.predict(obs, deterministic=False)
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--actions", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--configs", nargs="*", default=list(CONFIGS))
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    models = {name: make(name) for name in args.configs}
    results: dict[str, dict[str, list[float]]] = {name: {"update_s": [], "action_s": []} for name in args.configs}
    for _ in range(args.rounds):
        for name, model in models.items():
            # Slow configurations get fewer repetitions: the per-call cost is what is compared.
            scale = 10 if "DIPO" in name else 1
            results[name]["update_s"].append(time_updates(model, max(args.updates // scale, 5)))
            results[name]["action_s"].append(time_actions(model, max(args.actions // scale, 20)))
    sac_update = np.array(results["SAC"]["update_s"])
    sac_action = np.array(results["SAC"]["action_s"])
    print(f"{'configuration':40s} {'update ms':>10s} {'x SAC':>7s} {'action ms':>10s} {'x SAC':>7s}")
    summary = {}
    for name, res in results.items():
        update_ratio = statistics.median(np.array(res["update_s"]) / sac_update)
        action_ratio = statistics.median(np.array(res["action_s"]) / sac_action)
        summary[name] = {
            "update_ms": 1e3 * statistics.median(res["update_s"]),
            "update_ratio": update_ratio,
            "action_ms": 1e3 * statistics.median(res["action_s"]),
            "action_ratio": action_ratio,
        }
        s = summary[name]
        print(f"{name:40s} {s['update_ms']:10.2f} {update_ratio:7.2f} {s['action_ms']:10.3f} {action_ratio:7.2f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": vars(args), "summary": summary, "raw": results}, f, indent=2)


if __name__ == "__main__":
    main()
