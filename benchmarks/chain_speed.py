"""Wall time of one diffusion chain (the learner's action, the critic target's ``a'``) against one pass of SAC's actor.

For each shape (rows, hidden width) a DiffusionQL actor (2 hidden layers, T = 10, the defaults) and an SB3 SAC actor
of the same layers and spaces are built; their calls are timed in interleaved rounds (the machine is shared and
noisy), under ``torch.inference_mode()``: the ancestral chain (a stochastic action, or a target action), the DDIM chain
(a deterministic action), and SAC's actor. Ratios are to SAC's actor of the same round, medians over rounds. The
shapes: one row at Table 1's 2 x 64 (an action in MPE-adversary), 256 rows at 2 x 64 (a Table 1 critic target), and
256 rows at Pendulum's 2 x 256.

It uses only the package's public sampler, so two checkouts can be timed one after the other:

    OMP_NUM_THREADS=1 python benchmarks/chain_speed.py --out benchmarks/logs/chain_speed.json
"""

import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import harness
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC

from sb3_difffp import DiffusionQL

SHAPES = ((1, 64), (256, 64), (256, 256))  # (rows, hidden width)
OBS_DIM, ACTION_DIM = 8, 2  # MPE-adversary's adversary with action_mode="xy"


class SpacesOnly(gym.Env):
    """An env of MPE-adversary's adversary's sizes, for building the models (never stepped in a timing)."""

    observation_space = spaces.Box(-10.0, 10.0, (OBS_DIM,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def make_calls(hidden: int, rows: int) -> dict[str, Callable[[], th.Tensor]]:
    # One policy_kwargs each: SAC writes into the dict it is given.
    sac, dql = (cls("MlpPolicy", SpacesOnly(), policy_kwargs=dict(net_arch=[hidden, hidden]), device="cpu", seed=0)
                for cls in (SAC, DiffusionQL))  # fmt: skip
    obs = th.randn(rows, OBS_DIM, generator=th.Generator().manual_seed(0))
    actor = dql.policy.actor
    noise = actor.deterministic_noise(obs)
    return {
        "SAC actor": lambda: sac.actor(obs, deterministic=False),
        "ancestral chain": lambda: actor.sample(obs),
        "DDIM chain": lambda: actor.sample(obs, noise=noise, ddim=True),
    }


def time_call(call: Callable[[], th.Tensor], n: int) -> float:
    call()
    start = time.perf_counter()
    for _ in range(n):
        call()
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=200, help="calls per timing")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    harness.one_thread()
    results = {}
    with th.inference_mode():
        for rows, hidden in SHAPES:
            calls = make_calls(hidden, rows)
            times: dict[str, list[float]] = {name: [] for name in calls}
            for _ in range(args.rounds):
                for name, call in calls.items():
                    times[name].append(time_call(call, args.calls))
            reference = times["SAC actor"]
            shape = f"{rows} rows, 2 x {hidden}"
            results[shape] = {
                name: {
                    "us": statistics.median(values) * 1e6,
                    "ratio_to_sac_actor": statistics.median(v / r for v, r in zip(values, reference)),
                }
                for name, values in times.items()
            }
            for name, row in results[shape].items():
                print(f"{shape:<20} {name:<16} {row['us']:9.0f} us {row['ratio_to_sac_actor']:7.2f}x SAC's actor")
    if args.out:
        record = {"date": harness.today(), "rounds": args.rounds, "calls": args.calls, "shapes": results}
        harness.write_record(args.out, record)


if __name__ == "__main__":
    main()
