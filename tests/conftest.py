from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.common.diffusion import Denoiser, NoiseSchedule

# The algorithms that share the diffusion actor-critic base class: generic tests run for each of them.
MODEL_LIST = [DiffusionQL, QSM]
SMALL = dict(net_arch=[32, 32])


class SpacesEnv(gym.Env):
    """A one-step environment with the given spaces, to check how an algorithm treats them."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space):
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        return self.observation_space.sample(), 0.0, True, False, {}


class PointMassOracle(Denoiser):
    """
    The exact noise predictor of a point mass at ``target``: ``eps = (x_t - sqrt(abar_t) c) / sqrt(1 - abar_t)``.

    ``time_table`` holds the step index itself (shape (T, 1)) and ``condition`` is zero, so ``denoise`` recovers
    the step from ``time_part + condition`` whether it is reached through :func:`ddpm_sample` (one row of the table)
    or through ``forward`` (one row per sample).
    """

    def __init__(self, schedule: NoiseSchedule, target: np.ndarray):
        target = np.asarray(target, dtype=np.float64)
        super().__init__(action_dim=target.shape[-1], features_dim=1, n_steps=schedule.n_steps, net_arch=[4])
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
