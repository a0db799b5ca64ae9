"""How well does DiffusionQL's actor fit two sharp modes, apart from the critic? A fixed data set, several schedules.

The actor (the default 2 x 128 denoiser, Adam at 3e-4, batch 256) fits a fixed store of 2,300 actions for the one
observation of the uneven two-peak layout: 33% at -0.7 and 67% at +0.4, each with spread 0.05 (what the refined
store of a run holds once the critic is right). After ``--updates`` updates, 2,000 samples are drawn, and the
shares within 0.15 of each peak are what a perfect fit would put there: 0.33 / 0.67. One line of JSON per run.

    OMP_NUM_THREADS=1 python benchmarks/fixed_store_fit.py --schedules vp cosine geometric --seeds 0 1 2
    OMP_NUM_THREADS=1 python benchmarks/fixed_store_fit.py --schedules geometric --sigma-min 0.02 0.1 --seeds 0 1 2
"""

import json
from pathlib import Path

import harness
import numpy as np
import torch as th

import sb3_difffp.diffusion.ddpm as diffusion
from sb3_difffp import DiffusionQL
from sb3_difffp.envs import TWO_PEAK_LAYOUTS, TwoPeakBandit


def fit(schedule: str, n_steps: int, seed: int, updates: int, sigma_min: float) -> dict:
    env = TwoPeakBandit(**TWO_PEAK_LAYOUTS["uneven"])
    model = DiffusionQL(
        "MlpPolicy", env, seed=seed, beta_schedule=schedule, n_diffusion_steps=n_steps, policy_kwargs=dict(net_arch=[128, 128])
    )
    # The actor's schedule is its own part: another finest level is another schedule of the same steps.
    model.actor.schedule = diffusion.NoiseSchedule(schedule, n_steps, sigma_min=sigma_min)
    rng = np.random.default_rng(seed)
    size = 2300
    store = np.where(rng.random(size) < 0.33, env.peaks[0], env.peaks[1]) + 0.05 * rng.standard_normal(size)
    store_tensor = th.as_tensor(np.clip(store, -1.0, 1.0), dtype=th.float32)[:, None]
    observations = th.zeros(256, 1)
    for _ in range(updates):
        loss = model.actor.loss(observations, store_tensor[th.as_tensor(rng.integers(0, size, 256))])
        model.actor.optimizer.zero_grad()
        loss.backward()
        model.actor.optimizer.step()
    actions, _ = model.predict(np.zeros((2000, 1), dtype=np.float32), deterministic=False)
    near = [float(np.mean(np.abs(actions.ravel() - peak) < 0.15)) for peak in env.peaks]
    sigma_1 = float(np.sqrt(1.0 - model.actor.schedule.alphas_cumprod[0]))
    return {"schedule": schedule, "T": n_steps, "sigma_min": sigma_min, "sigma_1": sigma_1, "seed": seed, "updates": updates,
            "near_peaks": near}  # fmt: skip


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--schedules", nargs="*", default=["vp", "cosine", "geometric"], choices=diffusion.BETA_SCHEDULES)
    parser.add_argument("--steps", nargs="*", type=int, default=[10], help="diffusion steps T")
    parser.add_argument("--sigma-min", nargs="*", type=float, default=[diffusion.GEOMETRIC_SIGMA_MIN])
    harness.seeds_argument(parser)
    parser.add_argument("--updates", type=int, default=2300)
    parser.add_argument("--out", type=Path, default=harness.LOGS / "fixed_store_fit.jsonl")
    args = parser.parse_args()
    harness.one_thread()
    for schedule in args.schedules:
        for sigma_min in args.sigma_min if schedule == "geometric" else [diffusion.GEOMETRIC_SIGMA_MIN]:
            for n_steps in args.steps:
                for seed in args.seeds:
                    row = fit(schedule, n_steps, seed, args.updates, sigma_min)
                    print(json.dumps(row), flush=True)
                    harness.append_line(args.out, row)


if __name__ == "__main__":
    main()
