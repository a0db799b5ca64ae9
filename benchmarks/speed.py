"""Per-update and per-action cost of DiffusionQL against SB3's SAC and TD3, measured side by side.

Each configuration gets a model on Pendulum-v1 (``--env``: another task) whose buffer holds 1000 uniform-random
transitions; then, interleaving the configurations round after round (the machine is shared and noisy), we time
``train(gradient_steps=n)`` and single-observation ``predict``, and with ``--learn-steps n`` the wall time per
environment step of ``learn(n)`` (collection, updates and SB3's bookkeeping together, continuing the same model
round after round). Ratios are to SAC of the same round.

``--flops`` counts instead the floating-point operations of one update and one action per configuration
(``torch.utils.flop_counter``: matrix products, forward and backward), the machine-independent part of the cost;
``policy_delay=k`` is averaged over k updates.

    python benchmarks/speed.py --rounds 5 --updates 200 --actions 500 --out benchmarks/logs/speed.json
    python benchmarks/speed.py --rounds 5 --updates 0 --actions 0 --learn-steps 300 --configs SAC DiffusionQL
    python benchmarks/speed.py --flops --configs SAC DiffusionQL "DiffusionQL target k=2"
    python benchmarks/speed.py --env HalfCheetah-v5 --updates 0 --actions 0 --learn-steps 300 --configs SAC DiffusionQL
"""

import argparse
import statistics
import time

import harness
import numpy as np
from configs import CONFIGS, make_model
from torch.utils.flop_counter import FlopCounterMode


def make(name: str, env_id: str = "Pendulum-v1", seed: int = 0):
    model = make_model(name, env_id, seed, learning_starts=1000)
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


def time_learn(model, n: int) -> float:
    start = time.perf_counter()
    model.learn(n, reset_num_timesteps=False)
    return (time.perf_counter() - start) / n


def count_flops(model) -> dict[str, float] | None:
    """Floating-point operations of one update (averaged over ``policy_delay`` updates) and of one action; None where
    torch's counter cannot follow the update (it refuses ``autograd.grad`` on a leaf tensor, as QSM's score takes)."""
    updates = getattr(model, "policy_delay", 1)
    try:
        with FlopCounterMode(display=False) as counter:
            model.train(gradient_steps=updates, batch_size=256)
    except RuntimeError:
        return None
    update = counter.get_total_flops() / updates
    obs = model.get_env().reset()
    with FlopCounterMode(display=False) as counter:
        model.predict(obs, deterministic=False)
    return {"update_flops": update, "action_flops": counter.get_total_flops()}


def print_flops(models: dict) -> dict[str, dict[str, float] | None]:
    flops = {name: count_flops(model) for name, model in models.items()}
    sac = flops["SAC"]
    print(f"{'configuration':40s} {'update MFLOP':>12s} {'x SAC':>7s} {'action kFLOP':>12s} {'x SAC':>7s}")
    for name, f in flops.items():
        if f is None:
            print(f"{name:40s} not countable by torch's flop counter")
            continue
        f["update_ratio"] = f["update_flops"] / sac["update_flops"]
        f["action_ratio"] = f["action_flops"] / sac["action_flops"]
        print(
            f"{name:40s} {f['update_flops'] / 1e6:12.1f} {f['update_ratio']:7.2f}"
            f" {f['action_flops'] / 1e3:12.1f} {f['action_ratio']:7.2f}"
        )
    return flops


def print_times(models: dict, args: argparse.Namespace) -> dict[str, dict]:
    """Interleaved timings of every configuration, round after round; medians and medians of the ratio to SAC."""
    timers = {
        "update": (time_updates, args.updates),
        "action": (time_actions, args.actions),
        "step": (time_learn, args.learn_steps),
    }
    timers = {kind: timer for kind, timer in timers.items() if timer[1] > 0}
    results: dict[str, dict[str, list[float]]] = {name: {f"{kind}_s": [] for kind in timers} for name in args.configs}
    for _ in range(args.rounds):
        for name, model in models.items():
            # Slow configurations get fewer repetitions: the per-call cost is what is compared.
            scale = 10 if "DIPO" in name else 1
            for kind, (timer, n) in timers.items():
                results[name][f"{kind}_s"].append(timer(model, max(n // scale, 5)))
    print(f"{'configuration':40s}" + "".join(f" {kind + ' ms':>10s} {'x SAC':>7s}" for kind in timers))
    summary = {}
    for name, res in results.items():
        summary[name] = {}
        for kind in timers:
            times = np.array(res[f"{kind}_s"])
            summary[name][f"{kind}_ms"] = 1e3 * statistics.median(times)
            summary[name][f"{kind}_ratio"] = statistics.median(times / np.array(results["SAC"][f"{kind}_s"]))
        s = summary[name]
        print(f"{name:40s}" + "".join(f" {s[f'{kind}_ms']:10.3f} {s[f'{kind}_ratio']:7.2f}" for kind in timers))
    return {"summary": summary, "raw": results}


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--actions", type=int, default=500)
    parser.add_argument("--learn-steps", type=int, default=0, help="also time learn(n) per environment step (0: not)")
    parser.add_argument("--env", default="Pendulum-v1", help="the task (its rl-zoo3 hyperparameters, as the suite's)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--flops", action="store_true", help="count floating-point operations instead of timing")
    parser.add_argument("--configs", nargs="*", default=list(CONFIGS))
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    harness.one_thread(args.threads)
    models = {name: make(name, args.env) for name in args.configs}
    payload = {"flops": print_flops(models)} if args.flops else print_times(models, args)
    if args.out:
        harness.write_record(args.out, {"args": vars(args), **payload})


if __name__ == "__main__":
    main()
