"""
Step time of the two benchmark games: the bare PettingZoo env with random actions, and the learner's view of it
(``FPOpponentWrapper`` with a uniform-random opponent, as at the first fictitious-play iteration).

    python benchmarks/env_step.py --steps 5000 --rounds 3 --out benchmarks/logs/env_step.json

Rounds interleave the environments, so that the machine's load falls on all of them alike; the median of the
rounds is reported, in milliseconds per step (one step of both players).
"""

import time

import harness
import numpy as np


def environments() -> dict:
    from mpe2 import simple_adversary_v3

    from sb3_difffp.envs import mpe_adversary_v0

    envs = {
        "mpe2 simple_adversary_v3 (stock, continuous)": lambda: simple_adversary_v3.parallel_env(continuous_actions=True),
        "mpe_adversary_v0": mpe_adversary_v0.parallel_env,
    }
    try:
        from sb3_difffp.envs import racing_v0
    except ImportError:
        return envs
    for track in ("racetrack", "oval", "large"):
        envs[f"racing_v0 track={track}"] = lambda track=track: racing_v0.parallel_env(track=track)
    return envs


def time_parallel(make, steps: int, seed: int = 0) -> float:
    """Milliseconds per step of the bare ParallelEnv, random actions, resets included."""
    env = make()
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        actions = {}
        for agent in env.agents:
            space = env.action_space(agent)
            actions[agent] = rng.uniform(space.low, space.high).astype(np.float32)
        env.step(actions)
    return 1000 * (time.perf_counter() - start) / steps


def time_wrapped(make, steps: int, seed: int = 0) -> float:
    """Milliseconds per step of the first player's FPOpponentWrapper against a uniform-random opponent."""
    from sb3_difffp.common.uniform import UniformRandomPolicy
    from sb3_difffp.fictitious_play import FPOpponentWrapper

    env = make()
    learner, other = env.possible_agents
    wrapped = FPOpponentWrapper(env, learner, UniformRandomPolicy(env.action_space(other)))
    wrapped.reset(seed=seed)
    wrapped.action_space.seed(seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = wrapped.step(wrapped.action_space.sample())
        if terminated or truncated:
            wrapped.reset()
    return 1000 * (time.perf_counter() - start) / steps


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default=str(harness.LOGS / "env_step.json"))
    args = parser.parse_args()
    harness.one_thread()
    envs = environments()
    timings: dict[str, dict[str, list[float]]] = {name: {"bare": [], "wrapped": []} for name in envs}
    for _ in range(args.rounds):
        for name, make in envs.items():
            timings[name]["bare"].append(time_parallel(make, args.steps))
            if not name.startswith("mpe2"):
                timings[name]["wrapped"].append(time_wrapped(make, args.steps))
    result = {
        name: {kind: float(np.median(values)) for kind, values in kinds.items() if values} for name, kinds in timings.items()
    }
    harness.print_table(
        ["environment", "ms per step, bare", "ms per step, wrapped (random opponent)"],
        ([name, f"{row['bare']:.3f}", f"{row.get('wrapped', float('nan')):.3f}"] for name, row in result.items()),
    )
    harness.write_record(args.out, {"steps": args.steps, "rounds": args.rounds, "ms_per_step": result})


if __name__ == "__main__":
    main()
