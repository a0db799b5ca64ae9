import hashlib
import importlib
import os
import shutil
import stat
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.diffusion.ddpm import NoiseSchedule
from sb3_difffp.diffusion.denoiser import Denoiser
from sb3_difffp.fictitious_play.preflight import SpacesEnv as SpacesEnv  # the tests' one-step env of given spaces

# The algorithms that share the diffusion actor-critic base class: generic tests run for each of them.
MODEL_LIST = [DiffusionQL, QSM]
SMALL = dict(net_arch=[32, 32])


class ConstantPolicy:
    """A policy of one-dimensional actions that plays ``action`` on every observation (as float32, as SB3's do)."""

    def __init__(self, action: float):
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full((len(observation), 1), self.action, dtype=np.float32), state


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


# -- tiny fictitious-play runs ----------------------------------------------------------------------------------------

# The tiny config of the experiment and CLI tests: TD3 best responses of one 16-unit layer on hide and seek, one
# iteration in about a second. A test file's variant is dict(TINY_CONFIG, ...), with only what it changes.
TINY_CONFIG = {
    "game": "hide_and_seek",
    "algo": "td3",
    "hyperparams": {"learning_starts": 20, "policy_kwargs": "dict(net_arch=[16])"},
    "n_iterations": 1,
    "br_timesteps": 50,
    "eval_episodes": 5,
    "seeds": [0],
}
# Its hyperparameters as FictitiousPlay takes them (TD3 writes nothing into them: one dict serves every run).
TINY_TD3 = dict(learning_starts=20, policy_kwargs=dict(net_arch=[16]))
# Tinier SAC best responses (one 8-unit layer, batches of 16 from a 200-step buffer) on hide and seek, as a config and
# as FictitiousPlay's algo_kwargs (tiny_sac_kwargs).
TINY_SAC_CONFIG = {
    "game": "hide_and_seek",
    "algo": "sac",
    "hyperparams": {"learning_starts": 20, "batch_size": 16, "buffer_size": 200, "policy_kwargs": "dict(net_arch=[8])"},
    "n_iterations": 1,
    "br_timesteps": 40,
    "eval_episodes": 4,
    "seeds": [0],
}


def tiny_sac_kwargs() -> dict[str, Any]:
    """TINY_SAC_CONFIG's hyperparameters as FictitiousPlay takes them; a fresh dict a call (SB3 writes into policy_kwargs)."""
    return dict(policy_kwargs=dict(net_arch=[8]), learning_starts=20, batch_size=16, buffer_size=200)


def sac_kwargs(**overrides: Any) -> dict[str, Any]:
    """SAC of one 16-unit layer learning after 50 steps, with a 1000-step buffer; a fresh dict a call."""
    return {**dict(policy_kwargs=dict(net_arch=[16]), learning_starts=50, buffer_size=1000), **overrides}


def make_fictitious_play(save_dir: Any, **overrides: Any) -> Any:
    """Two iterations of 100 steps of SAC best responses (sac_kwargs) on hide and seek, seed 0; overrides replace any."""
    from stable_baselines3 import SAC

    from sb3_difffp.envs.one_shot import hide_and_seek
    from sb3_difffp.fictitious_play import FictitiousPlay

    kwargs: dict[str, Any] = dict(
        env_fn=hide_and_seek,
        algo=SAC,
        algo_kwargs=sac_kwargs(),
        n_iterations=2,
        br_timesteps=100,
        eval_episodes=10,
        save_dir=save_dir,
        seed=0,
    )
    kwargs.update(overrides)
    return FictitiousPlay(**kwargs)


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A results folder of one finished iteration of TINY_CONFIG, made once a session: tests break copies of it."""
    from sb3_difffp.experiments import run_experiment

    out = tmp_path_factory.mktemp("finished") / "run"
    run_experiment(TINY_CONFIG, out)
    return out


@pytest.fixture
def run_copy(finished_run, tmp_path):
    """A copy of finished_run, at tmp_path / "run", for a test to break."""
    shutil.copytree(finished_run, tmp_path / "run")
    return tmp_path / "run"


@pytest.fixture
def module_folder(tmp_path, monkeypatch):
    """
    tmp_path as the working folder and first on the Python path: ``module_folder(name, source)`` writes the module
    ``name`` there and returns the folder; the modules written are forgotten (``sys.modules``) after the test.
    """
    names: list[str] = []

    def write(name: str, source: str) -> Path:
        (tmp_path / f"{name}.py").write_text(source)
        importlib.invalidate_caches()  # the folder may have been searched before the module was there
        names.append(name)
        return tmp_path

    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield write
    for name in names:
        sys.modules.pop(name, None)


# -- folders compared before and after a refusal --------------------------------------------------------------------

RUN_SETTINGS = {"fingerprint": {}, "seed": 0}
"""The least ``run.json`` a run folder holds: a JSON object with a fingerprint."""


def tree(root: Path) -> dict[str, Any]:
    """Every entry under ``root`` (itself included), links not followed: its kind, mode, size, mtime and bytes."""
    entries = {}
    for path in [root, *sorted(root.rglob("*"))]:
        status = path.lstat()
        entry: dict[str, Any] = {"mode": status.st_mode, "size": status.st_size, "mtime_ns": status.st_mtime_ns}
        if stat.S_ISREG(status.st_mode):
            entry["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
        elif stat.S_ISLNK(status.st_mode):
            entry["target"] = os.readlink(path)
        entries[str(path.relative_to(root.parent))] = entry
    return entries
