"""Best responses as Ray tasks: the same seed gives the same pools as the local executor."""

import sys

import pytest
from conftest import make_fictitious_play

from sb3_difffp.experiments import ConfigError
from sb3_difffp.fictitious_play import CheckpointPool

# Two iterations of 100 steps of SAC best responses on hide and seek, seed 0.
make_fp = make_fictitious_play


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


@pytest.mark.slow
def test_ray_executor_gives_the_local_pools(tmp_path, local_ray, local_run):
    remote = make_fp(tmp_path / "ray", executor="ray").learn()
    assert pools(tmp_path / "ray") == pools(local_run.save_dir)
    assert [r["exploitability"] for r in remote.history] == [r["exploitability"] for r in local_run.history]
    assert [r["nash_conv"] for r in remote.history] == [r["nash_conv"] for r in local_run.history]


@pytest.mark.slow
def test_a_ray_run_resumes_locally(tmp_path, local_ray, local_run):
    make_fp(tmp_path / "mixed", executor="ray", n_iterations=1).learn()
    make_fp(tmp_path / "mixed", n_iterations=2).learn()
    assert pools(tmp_path / "mixed") == pools(local_run.save_dir)


@pytest.mark.slow
def test_nash_alternating_pure_members_on_ray_give_the_local_pools(tmp_path, local_ray):
    # The rules compose with the executor: the meta-solver, the Gauss-Seidel order and pure members on Ray, as locally.
    options = dict(weighting="nash", update="alternating", deterministic_members=True)
    local = make_fp(tmp_path / "local", **options).learn()
    remote = make_fp(tmp_path / "ray", executor="ray", **options).learn()
    assert pools(tmp_path / "ray") == pools(tmp_path / "local")
    assert [r["nash_conv"] for r in remote.history] == [r["nash_conv"] for r in local.history]
    assert (tmp_path / "ray" / "payoffs.json").read_bytes() == (tmp_path / "local" / "payoffs.json").read_bytes()


@pytest.mark.slow
def test_distilled_averages_and_opponents_on_ray_give_the_local_run(tmp_path, local_ray):
    # The fit runs in the driver, the best responses on Ray read the distilled opponent from its verified files:
    # the same pools, the same distilled policies (by their parameter hashes) and the same scores as locally.
    from sb3_difffp.store.distilled import read_distilled_record

    fit = {"episodes": 20, "gradient_steps": 20, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
    # One alternating iteration suffices: player_1's best response trains against player_0's distilled average of 1.
    options = dict(average="distilled", opponent="distilled", distill_kwargs=fit, update="alternating", n_iterations=1)
    local = make_fp(tmp_path / "local", **options).learn()
    remote = make_fp(tmp_path / "ray", executor="ray", **options).learn()
    assert pools(tmp_path / "ray") == pools(tmp_path / "local")
    for agent in ("player_0", "player_1"):
        hashes = [read_distilled_record(run.run_dir.distilled(agent), 1)["param_hash"] for run in (local, remote)]
        assert hashes[0] == hashes[1]
    keys = ("nash_conv", "distilled/nash_conv", "exploitability", "distilled/exploitability")
    assert [[r[key] for key in keys] for r in remote.history] == [[r[key] for key in keys] for r in local.history]


def test_unknown_executor(tmp_path):
    with pytest.raises(ValueError, match="Unknown executor 'dask': choose one of 'local', 'ray'"):
        make_fp(tmp_path, executor="dask")


def test_ray_executor_without_ray_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails
    with pytest.raises(ImportError, match=r"pip install 'sb3-difffp\[ray\]'"):
        make_fp(tmp_path, executor="ray")


SWEEP = {
    "game": ["hide_and_seek", "saddle"],
    "algo": ["sac", "td3"],
    "hyperparams": {"learning_starts": 20, "policy_kwargs": "dict(net_arch=[16])"},
    "n_iterations": 1,
    "br_timesteps": 40,
    "eval_episodes": 4,
    "seeds": [0, 1],
}


def test_sweep_expands_games_and_algorithms():
    from sb3_difffp.experiments.sweep import expand_sweep

    configs = expand_sweep(SWEEP)
    assert sorted(configs) == ["hide_and_seek_sac", "hide_and_seek_td3", "saddle_sac", "saddle_td3"]
    assert configs["saddle_td3"].game == "saddle" and configs["saddle_td3"].algo == "td3"
    assert list(expand_sweep(dict(SWEEP, game="saddle"))) == ["sac", "td3"]
    with pytest.raises(ConfigError, match=r"\(hide_and_seek_ppo\): unknown algo 'ppo'"):
        expand_sweep(dict(SWEEP, algo=["sac", "ppo"]))
    with pytest.raises(ConfigError, match="'algo' is an empty list"):
        expand_sweep(dict(SWEEP, algo=[]))


@pytest.mark.slow
def test_sweep_on_ray_writes_the_folders_of_fp(tmp_path, local_ray):
    from sb3_difffp.experiments import load_run, run_experiment
    from sb3_difffp.experiments.sweep import expand_sweep, run_sweep

    sweep = dict(SWEEP, game="hide_and_seek")
    assert len(run_sweep(sweep, tmp_path / "sweep")) == 4  # 2 algorithms x 2 seeds
    for name, config in expand_sweep(sweep).items():
        run = load_run(tmp_path / "sweep" / name)
        assert [d.name for d in run.seed_dirs] == ["seed0", "seed1"]
        # The same results as `sb3-difffp fp` of that config.
        run_experiment(config, tmp_path / "fp" / name, seeds=[1])
        assert pools(tmp_path / "sweep" / name / "seed1") == pools(tmp_path / "fp" / name / "seed1")
    # Started again, nothing is left to do: every seed resumes complete.
    assert len(run_sweep(sweep, tmp_path / "sweep", executor="local")) == 4


def test_sweep_command(tmp_path, capsys):
    import yaml

    from sb3_difffp.cli import main

    config = tmp_path / "sweep.yml"
    config.write_text(yaml.safe_dump(dict(SWEEP, game="saddle", algo=["td3"], seeds=[0])))
    assert main(["sweep", str(config), "--executor", "local", "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "td3" / "seed0" / "history.json").exists()
    assert "1 configs (td3)" in capsys.readouterr().out
    config.write_text(yaml.safe_dump(dict(SWEEP, algo=["td3", "a2c"])))
    assert main(["sweep", str(config), "--executor", "local", "--out", str(tmp_path / "bad")]) == 2
    assert "unknown algo 'a2c'" in capsys.readouterr().err
