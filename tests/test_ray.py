"""Best responses as Ray tasks: the same seed gives the same pools as the local executor."""

import sys

import pytest
from stable_baselines3 import SAC

from sb3_difffp.envs import hide_and_seek
from sb3_difffp.fictitious_play import CheckpointPool, FictitiousPlay


def make_fp(save_dir, **overrides):
    kwargs = dict(
        env_fn=hide_and_seek,
        algo=SAC,
        algo_kwargs=dict(policy_kwargs=dict(net_arch=[16]), learning_starts=50, buffer_size=1000),
        n_iterations=2,
        br_timesteps=100,
        eval_episodes=10,
        save_dir=save_dir,
        seed=0,
    )
    kwargs.update(overrides)
    return FictitiousPlay(**kwargs)


def pools(save_dir):
    return {
        agent: [(m.kind, m.iteration, m.weight, m.param_hash) for m in CheckpointPool.load(save_dir / "pools" / agent).members]
        for agent in ("player_0", "player_1")
    }


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setenv("RAY_worker_niceness", "0")  # as FictitiousPlay's own local Ray: workers not starved by other jobs
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
    monkeypatch.undo()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    return make_fp(tmp_path_factory.mktemp("local")).learn()


def test_ray_executor_gives_the_local_pools(tmp_path, local_ray, local_run):
    remote = make_fp(tmp_path / "ray", executor="ray").learn()
    assert pools(tmp_path / "ray") == pools(local_run.save_dir)
    assert [r["exploitability"] for r in remote.history] == [r["exploitability"] for r in local_run.history]
    assert [r["nash_conv"] for r in remote.history] == [r["nash_conv"] for r in local_run.history]


def test_a_ray_run_resumes_locally(tmp_path, local_ray, local_run):
    make_fp(tmp_path / "mixed", executor="ray", n_iterations=1).learn()
    make_fp(tmp_path / "mixed", n_iterations=2).learn()
    assert pools(tmp_path / "mixed") == pools(local_run.save_dir)


def test_unknown_executor(tmp_path):
    with pytest.raises(ValueError, match="Unknown executor 'dask': choose one of 'local', 'ray'"):
        make_fp(tmp_path, executor="dask")


def test_ray_executor_without_ray_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails
    with pytest.raises(ImportError, match=r"pip install 'sb3-difffp\[ray\]'"):
        make_fp(tmp_path, executor="ray")
