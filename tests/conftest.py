from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.diffusion.ddpm import NoiseSchedule
from sb3_difffp.diffusion.denoiser import Denoiser
from sb3_difffp.fictitious_play.settings import SpacesEnv as SpacesEnv  # the tests' one-step env of given spaces

# The algorithms that share the diffusion actor-critic base class: generic tests run for each of them.
MODEL_LIST = [DiffusionQL, QSM]
SMALL = dict(net_arch=[32, 32])


class PointMassOracle(Denoiser):
    """
    The exact noise predictor of a point mass at ``target``: ``eps = (x_t - sqrt(abar_t) c) / sqrt(1 - abar_t)``, or
    with ``prediction="v"`` the exact ``v = sqrt(abar_t) eps - sqrt(1 - abar_t) c``.

    ``time_table`` holds the step index itself (shape (T, 1)) and ``condition`` is zero, so ``denoise`` recovers
    the step from ``time_part + condition`` whether it is reached through :func:`ddpm_sample` (one row of the table)
    or through ``forward`` (one row per sample).
    """

    def __init__(self, schedule: NoiseSchedule, target: np.ndarray, prediction: str = "epsilon"):
        target = np.asarray(target, dtype=np.float64)
        super().__init__(target.shape[-1], features_dim=1, n_steps=schedule.n_steps, net_arch=[4], prediction=prediction)
        self.target = th.as_tensor(target)
        self.sqrt_abar = th.as_tensor(np.sqrt(schedule.alphas_cumprod))
        self.sqrt_one_minus_abar = th.as_tensor(np.sqrt(1.0 - schedule.alphas_cumprod))

    def time_table(self) -> th.Tensor:
        return th.arange(self.n_steps, dtype=th.float32).unsqueeze(-1)

    def condition(self, features: th.Tensor) -> th.Tensor:
        return th.zeros(features.shape[0], 1)

    def denoise(self, x_t: th.Tensor, time_part: th.Tensor, condition: th.Tensor) -> th.Tensor:
        t = (time_part + condition).round().long().squeeze(-1)
        x = x_t.double()
        eps = (x - self.sqrt_abar[t].unsqueeze(-1) * self.target) / self.sqrt_one_minus_abar[t].unsqueeze(-1)
        if self.prediction == "v":
            signal, spread = self.sqrt_abar[t].unsqueeze(-1), self.sqrt_one_minus_abar[t].unsqueeze(-1)
            return (signal * eps - spread * self.target).to(x_t.dtype)
        return eps.to(x_t.dtype)


# The test networks are tiny: one intra-op thread is faster than several, and does not fight other jobs for the cores.
th.set_num_threads(1)


def check_one_fictitious_play_iteration(env_fn: Any, algos: dict[str, type], save_dir: Any) -> None:
    """
    One tiny FP iteration with a different learner per player runs on a game unchanged: both players get a finite
    exploitability, and their average is the new best response alone (fictitious weights after one iteration give
    the uniform start weight 0).
    """
    from sb3_difffp import FictitiousPlay

    fp = FictitiousPlay(
        env_fn,
        algos,
        {"learning_starts": 20, "policy_kwargs": {"net_arch": [16]}},
        n_iterations=1,
        br_timesteps=60,
        save_dir=save_dir,
        eval_episodes=3,
        n_envs=2,
    )
    fp.learn()
    (record,) = fp.history
    assert record["iteration"] == 1
    for agent in algos:
        assert np.isfinite(record[f"{agent}/exploitability"])
        assert list(fp.average_policy(agent).member_ids) == [1]


# The README's and the docs' examples run with every learner's budget, and every fictitious-play run's iterations,
# cut to these (the ``capped`` fixture).
MAX_TIMESTEPS = 150
MAX_ITERATIONS = 2
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def capped(monkeypatch, tmp_path):
    """Budgets cut to MAX_TIMESTEPS steps per learn() and MAX_ITERATIONS per fictitious-play run, in tmp_path."""
    setup_learn = BaseAlgorithm._setup_learn

    def capped_setup_learn(self, total_timesteps, *args, **kwargs):
        return setup_learn(self, min(int(total_timesteps), MAX_TIMESTEPS), *args, **kwargs)

    from sb3_difffp.fictitious_play import FictitiousPlay

    learn = FictitiousPlay.learn

    def capped_learn(self, n_iterations=None):
        target = self.n_iterations if n_iterations is None else n_iterations
        return learn(self, min(target, MAX_ITERATIONS))

    monkeypatch.setattr(BaseAlgorithm, "_setup_learn", capped_setup_learn)
    monkeypatch.setattr(FictitiousPlay, "learn", capped_learn)
    # The config paths the README gives are relative to the repository's root.
    (tmp_path / "zoo_configs").symlink_to(ROOT / "zoo_configs")
    monkeypatch.chdir(tmp_path)
    return tmp_path
