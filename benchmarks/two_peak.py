"""Does DiffusionQL keep both modes of a two-peak reward at its defaults? TwoPeakBandit, several layouts, 5 seeds.

Each run sets only ``learning_starts`` (200) and ``net_arch``, trains 2,500 steps, and draws 2,000 stochastic
actions; a mode is kept when at least 25% of them lie within 0.15 of its peak. Results go to ``--out`` as JSON,
one line per (layout, network, seed), written as they come (a rerun skips what is there).

    python benchmarks/two_peak.py --net 128 128 --layouts symmetric narrow uneven near_bound
    python benchmarks/two_peak.py --summary

A variant of the defaults, and a trace of where the refined store and the policy put their mass every 250 steps::

    python benchmarks/two_peak.py --layouts uneven --kwargs '{"persist_refined_actions": false}' --out /tmp/no_persist.jsonl
    python benchmarks/two_peak.py --layouts uneven --seeds 2 --trace --out /tmp/trace.jsonl
"""

import json
from pathlib import Path

import harness
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_difffp import DiffusionQL
from sb3_difffp.envs import TWO_PEAK_LAYOUTS as LAYOUTS
from sb3_difffp.envs import TwoPeakBandit

DEFAULT_OUT = harness.LOGS / "two_peak.jsonl"


class Trace(BaseCallback):
    """Every 250 steps: the shares near each peak of the buffer's refined store and of the policy, and Q at the peaks."""

    def __init__(self, peaks: np.ndarray):
        super().__init__()
        self.peaks = peaks

    def _on_step(self) -> bool:
        if self.num_timesteps % 250 == 0:
            buffer = self.model.replay_buffer
            store = buffer.refined_actions[: buffer.size()].ravel()
            actions, _ = self.model.predict(np.zeros((1000, 1), dtype=np.float32))
            with th.no_grad():
                q = th.min(*self.model.critic(th.zeros(2, 1), th.as_tensor(self.peaks, dtype=th.float32)[:, None]))
            row = {
                "step": self.num_timesteps,
                "store_near_peaks": [float(np.mean(np.abs(store - peak) < 0.15)) for peak in self.peaks],
                "policy_near_peaks": [float(np.mean(np.abs(actions.ravel() - peak) < 0.15)) for peak in self.peaks],
                "q_at_peaks": q.ravel().tolist(),
            }
            print(json.dumps(row), flush=True)
        return True


def run(layout: str, net: list[int], seed: int, kwargs: dict | None = None, trace: bool = False) -> dict:
    env = TwoPeakBandit(**LAYOUTS[layout])
    model = DiffusionQL("MlpPolicy", env, seed=seed, learning_starts=200, policy_kwargs=dict(net_arch=net), **(kwargs or {}))
    model.learn(2500, callback=Trace(env.peaks) if trace else None)
    actions, _ = model.predict(np.zeros((2000, 1), dtype=np.float32), deterministic=False)
    deterministic, _ = model.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)
    candidates, model.policy.deterministic_candidates = model.policy.deterministic_candidates, 1
    one_chain, _ = model.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)  # draws nothing from torch
    model.policy.deterministic_candidates = candidates
    near = [float(np.mean(np.abs(actions.ravel() - peak) < 0.15)) for peak in env.peaks]
    return {
        "layout": layout,
        "net": net,
        "seed": seed,
        "near_peaks": near,
        "deterministic": float(deterministic.item()),
        "deterministic_one_chain": float(one_chain.item()),
    }


def summary(out: Path) -> None:
    rows = harness.read_lines(out)
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["layout"], tuple(row["net"])), []).append(row)
    print("| layout | peaks (widths) | net | share within 0.15 of each peak, per seed | modes kept | deterministic action |")
    print("|---|---|---|---|---|---|")
    for (layout, net), group in groups.items():
        group.sort(key=lambda row: row["seed"])
        shares = " · ".join(f"{row['near_peaks'][0]:.2f} / {row['near_peaks'][1]:.2f}" for row in group)
        kept = sum(min(row["near_peaks"]) >= 0.25 for row in group)
        spec = LAYOUTS[layout]
        actions = ", ".join(f"{row['deterministic']:+.2f}" for row in group)
        cells = [layout, f"{spec['peaks']} ({spec['widths']})", str(list(net)), shares, f"{kept} of {len(group)}", actions]
        print(harness.markdown_row(cells))


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--layouts", nargs="*", default=list(LAYOUTS), choices=list(LAYOUTS))
    parser.add_argument("--net", nargs="*", type=int, default=[128, 128])
    harness.seeds_argument(parser, default=range(5))
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--summary", action="store_true", help="print the markdown table of --out and stop")
    parser.add_argument("--kwargs", type=json.loads, default={}, help="DiffusionQL arguments beside the defaults, as JSON")
    parser.add_argument("--trace", action="store_true", help="print the store's and the policy's shares every 250 steps")
    args = parser.parse_args()
    if args.summary:
        summary(args.out)
        return
    harness.one_thread()
    done = harness.done_keys(harness.read_lines(args.out), ("layout", "net", "seed"))
    for layout in args.layouts:
        for seed in args.seeds:
            if (layout, tuple(args.net), seed) in done:
                continue
            row = run(layout, args.net, seed, args.kwargs, args.trace)
            print(json.dumps(row), flush=True)
            harness.append_line(args.out, row)  # one whole line per run: an interrupted study loses at most the run


if __name__ == "__main__":
    main()
