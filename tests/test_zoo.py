"""The rl-zoo3 integration: configs, registration, the train/enjoy/optimize entry point and the game ids."""

import argparse
import csv
import functools
import importlib.util
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from stable_baselines3.common.env_checker import check_env

pytest.importorskip("rl_zoo3")

from rl_zoo3 import hyperparams_opt
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import ALGOS

from sb3_difffp import QSM, DiffusionQL, zoo
from sb3_difffp.envs.registration import ENV_IDS, register_envs
from sb3_difffp.registration import single_agent_env
from sb3_difffp.zoo.__main__ import main

REPO = Path(__file__).resolve().parents[1]
HAS_MPE = importlib.util.find_spec("mpe2") is not None
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
HAS_RACING = bool(importlib.util.find_spec("highway_env") and importlib.util.find_spec("sb3_difffp.envs.racing_v0"))
# An id in none of the files, so that ExperimentManager falls back to the file's default entry.
DEFAULT_ENTRY_ENV = "MountainCarContinuous-v0"


def _skip_missing_game(env_id: str) -> None:
    if "MPEAdversary" in env_id and not HAS_MPE:
        pytest.skip("mpe2 (the games extra) is not installed")
    if env_id.startswith(("HalfCheetah", "Hopper")) and not HAS_MUJOCO:
        pytest.skip("mujoco (the mujoco extra) is not installed")
    if "Racing" in env_id and not HAS_RACING:
        pytest.skip("sb3_difffp.envs.racing_v0 or highway-env is not available")


def _config_entries() -> list[tuple[str, str]]:
    return [(algo, key) for algo in zoo.CONFIG_ALGOS for key in yaml.safe_load(zoo.config_path(algo).read_text())]


# ---------------------------------------------------------------------------------------------------------------
# Configs and their location


def test_configs_are_package_data_and_at_the_top_of_the_repository():
    for algo in zoo.CONFIG_ALGOS:
        path = zoo.config_path(algo)
        assert path.is_file() and path.parent == Path(zoo.__file__).resolve().parents[1] / "zoo_configs"
        assert (REPO / "zoo_configs" / f"{algo}.yml").samefile(path)
        entries = yaml.safe_load(path.read_text())
        assert "default" in entries and "Pendulum-v1" in entries
        assert set(ENV_IDS) <= set(entries), f"{path.name} lacks entries for {set(ENV_IDS) - set(entries)}"
        assert entries["Pendulum-v1"]["n_timesteps"] == 20000


def test_config_path_of_an_unknown_algo():
    with pytest.raises(ValueError, match="No sb3-difffp zoo config for algo 'ppo'"):
        zoo.config_path("ppo")


def test_default_config_without_conf_file(tmp_path):
    assert zoo.default_config("diffusion_ql", "AnyEnv-v0") == str(zoo.config_path("diffusion_ql"))
    assert zoo.default_config("qsm", "Pendulum-v1") == str(zoo.config_path("qsm"))
    assert zoo.default_config("sac", "sb3_difffp/Saddle-v0") == str(zoo.config_path("sac"))
    # Ids we do not list keep rl-zoo3's own tuned file, and so do rl-zoo3's other algorithms.
    assert zoo.default_config("td3", "HalfCheetah-v4") is None
    assert zoo.default_config("ppo", "Pendulum-v1") is None

    manager = zoo.ZooExperimentManager(argparse.Namespace(), "qsm", "Pendulum-v1", str(tmp_path))
    assert manager.config == str(zoo.config_path("qsm"))
    assert zoo.ZooExperimentManager(argparse.Namespace(), "sac", "HalfCheetah-v4", str(tmp_path)).config.endswith(
        str(Path("rl_zoo3", "hyperparams", "sac.yml"))
    )
    custom = tmp_path / "mine.yml"
    assert zoo.ZooExperimentManager(argparse.Namespace(), "qsm", "Pendulum-v1", str(tmp_path), config=str(custom)).config == (
        str(custom)
    )


@pytest.mark.parametrize(("algo", "key"), _config_entries())
def test_every_config_entry_builds_its_model(algo, key, tmp_path):
    env_id = DEFAULT_ENTRY_ENV if key == "default" else key
    _skip_missing_game(env_id)
    zoo.register()
    entry = yaml.safe_load(zoo.config_path(algo).read_text())[key]
    manager = ExperimentManager(
        argparse.Namespace(),
        algo,
        env_id,
        str(tmp_path),
        n_timesteps=10,
        eval_freq=-1,
        config=str(zoo.config_path(algo)),
        seed=0,
        verbose=0,
        device="cpu",
    )
    model, saved = manager.setup_experiment()
    try:
        assert type(model) is ALGOS[algo]
        assert dict(saved) == entry
        # rl-zoo3 turns these into objects (schedules, noise, classes); every other key is a constructor argument.
        converted = {"n_timesteps", "policy", "policy_kwargs", "learning_rate", "noise_type", "noise_std", "train_freq"}
        for name, value in entry.items():
            if name not in converted:
                assert getattr(model, name) == value, name
        if "train_freq" in entry:
            assert model.train_freq.frequency == entry["train_freq"]
        if "policy_kwargs" in entry:
            assert model.policy_kwargs["net_arch"] == eval(entry["policy_kwargs"])["net_arch"]
        if "learning_rate" in entry:
            assert model.lr_schedule(1.0) == pytest.approx(entry["learning_rate"])
        if "noise_std" in entry:
            assert model.action_noise._sigma == pytest.approx(np.full(model.action_space.shape, entry["noise_std"]))
    finally:
        model.env.close()


# ---------------------------------------------------------------------------------------------------------------
# Registration


def test_register_is_idempotent():
    zoo.register()
    algos, samplers, converters = (
        dict(ALGOS),
        dict(hyperparams_opt.HYPERPARAMS_SAMPLER),
        dict(hyperparams_opt.HYPERPARAMS_CONVERTER),
    )
    registry = {env_id: gym.registry[env_id] for env_id in ENV_IDS}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is registered over
        zoo.register()
        assert register_envs() == list(ENV_IDS)
    assert algos == ALGOS and ALGOS["diffusion_ql"] is DiffusionQL and ALGOS["qsm"] is QSM
    assert samplers == hyperparams_opt.HYPERPARAMS_SAMPLER and converters == hyperparams_opt.HYPERPARAMS_CONVERTER
    assert {"diffusion_ql", "qsm"} <= set(samplers) & set(converters)
    assert all(gym.registry[env_id] is spec for env_id, spec in registry.items())


@pytest.mark.slow
def test_importing_sb3_difffp_does_not_import_rl_zoo3_and_registration_registers():
    code = (
        "import sys, gymnasium, sb3_difffp, sb3_difffp.envs.registration, sb3_difffp.zoo\n"
        "assert sb3_difffp.zoo.config_path('qsm').is_file()\n"
        "assert 'rl_zoo3' not in sys.modules, 'rl_zoo3 imported'\n"
        "assert 'sb3_difffp/Saddle-v0' in gymnasium.registry, 'not registered on import'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


@pytest.mark.parametrize("use", [zoo.register, lambda: zoo.train([]), lambda: zoo.ZooExperimentManager])
def test_missing_rl_zoo3_names_the_extra(use, monkeypatch):
    for name in [name for name in sys.modules if name == "rl_zoo3" or name.startswith("rl_zoo3.")]:
        monkeypatch.setitem(sys.modules, name, None)  # makes importing it fail
    monkeypatch.setattr(zoo, "_zoo_experiment_manager", functools.cache(zoo._zoo_experiment_manager.__wrapped__))
    with pytest.raises(ImportError, match=r"pip install 'sb3-difffp\[zoo\]'"):
        use()


@pytest.mark.slow
def test_enjoy_without_requests_says_what_to_install():
    # In a fresh interpreter: in this one, modules imported by other tests (Ray's) can hold on to requests.
    code = "import sys; sys.modules['requests'] = None\nfrom sb3_difffp import zoo\nzoo.enjoy(['--algo', 'diffusion_ql'])\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert "ImportError" in result.stderr and "pip install requests" in result.stderr


@pytest.mark.parametrize(("algo", "model_class"), [("diffusion_ql", DiffusionQL), ("qsm", QSM)])
def test_samplers_give_constructor_arguments(algo, model_class):
    zoo.register()
    sampler = hyperparams_opt.HYPERPARAMS_SAMPLER[algo]
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    kwargs = sampler(trial, 1, 1, {"using_her_replay_buffer": False, "her_kwargs": {}})
    common = {"learning_rate", "batch_size", "buffer_size", "tau", "gamma", "train_freq", "gradient_steps", "policy_kwargs"}
    own = (
        {"n_diffusion_steps", "action_lr", "action_gradient_steps"}
        if model_class is DiffusionQL
        else {"n_diffusion_steps", "q_score_scale"}
    )
    assert set(kwargs) == common | own
    assert isinstance(kwargs["policy_kwargs"], dict) and isinstance(kwargs["policy_kwargs"]["net_arch"], list)
    assert trial.user_attrs == {"gamma": kwargs["gamma"], "batch_size": kwargs["batch_size"]}
    # A stored trial converts back to the same arguments (--storage ... --trial-id).
    assert hyperparams_opt.HYPERPARAMS_CONVERTER[algo](trial.params) == kwargs
    model = model_class("MlpPolicy", "Pendulum-v1", **kwargs)
    for name in own | {"batch_size", "buffer_size", "tau", "gamma"}:
        assert getattr(model, name) == kwargs[name]


# ---------------------------------------------------------------------------------------------------------------
# The game ids


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_game_id_makes_a_checked_env(env_id):
    _skip_missing_game(env_id)
    entry = ENV_IDS[env_id]
    env = gym.make(env_id)
    try:
        assert env.spec.max_episode_steps == entry.max_episode_steps
        assert env.unwrapped.learner == entry.learner
        check_env(env)
        env.reset(seed=0)
        steps = 0
        while True:
            _, reward, terminated, truncated, info = env.step(env.action_space.sample())
            steps += 1
            assert np.isfinite(reward) and "opponent_id" in info
            if terminated or truncated:
                break
        assert steps <= entry.max_episode_steps
        if entry.max_episode_steps == 1:
            assert terminated  # the one-shot games end with their only step
    finally:
        env.close()


class FixedAction:
    """An opponent that always plays one action."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.tile(self.action, (len(observation), 1)), state


def test_single_agent_env_pays_the_learner_against_its_opponent():
    env = single_agent_env("saddle", "player_0", opponent=FixedAction([0.5]))
    env.reset(seed=0)
    _, reward, terminated, _, _ = env.step(np.array([0.3], dtype=np.float32))
    # u(a, b) = -(a - 0.3)^2 + (b + 0.2)^2 + a b at a = 0.3, b = 0.5
    assert reward == pytest.approx(0.49 + 0.15) and terminated
    seeker = single_agent_env("hide_and_seek", "player_1", opponent=FixedAction([1.0]))
    seeker.reset(seed=0)
    assert seeker.step(np.array([-1.0], dtype=np.float32))[1] == pytest.approx(-2.0)


def test_game_ids_pass_kwargs_to_the_game():
    env = gym.make("sb3_difffp/HideAndSeek-v0", grid_size=11)
    assert env.unwrapped.env.grid_size == 11
    if HAS_MPE:
        env = gym.make("sb3_difffp/MPEAdversaryEgo-v0", max_cycles=5, max_episode_steps=5)
        assert env.unwrapped.env.max_cycles == 5 and env.spec.max_episode_steps == 5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"game": "chess", "learner": "white"}, "Unknown game 'chess'"),
        ({"game": "saddle", "learner": "player_0", "opponent": "best"}, "Unknown opponent 'best'"),
        ({"game": "saddle", "learner": "player_0", "render_mode": "human"}, "does not render.*--no-render"),
        ({"game": "saddle", "learner": "player_9"}, "Unknown learner 'player_9'"),
    ],
)
def test_single_agent_env_refuses(kwargs, message):
    with pytest.raises(ValueError, match=message):
        single_agent_env(**kwargs)


# ---------------------------------------------------------------------------------------------------------------
# The entry point


@pytest.mark.parametrize("argv", [[], ["plot_train"], ["--algo", "diffusion_ql"]])
def test_unknown_command(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "choose one of 'train', 'enjoy'" in err and "usage: python -m sb3_difffp.zoo" in err


def test_unknown_algo_is_refused_by_rl_zoo3(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--algo", "diffusion_qll", "--env", "Pendulum-v1"])
    err = capsys.readouterr().err
    assert "invalid choice: 'diffusion_qll'" in err and "'diffusion_ql'" in err and "'qsm'" in err


@pytest.fixture(scope="module")
def trained_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("zoo_logs")
    command = [sys.executable, "-m", "sb3_difffp.zoo", "train", "--algo", "diffusion_ql", "--env", "Pendulum-v1"]
    command += ["-n", "300", "-f", str(folder), "--eval-freq", "-1", "--seed", "0", "--num-threads", "1"]
    command += ["-params", "learning_starts:100", "policy_kwargs:dict(net_arch=[16])"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=folder)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"Loading hyperparameters from: {zoo.config_path('diffusion_ql')}" in result.stdout
    return folder


@pytest.mark.slow
def test_train_saves_a_loadable_model(trained_folder):
    run = trained_folder / "diffusion_ql" / "Pendulum-v1_1"
    model = DiffusionQL.load(run / "Pendulum-v1.zip")
    assert model.num_timesteps == 300
    assert model.n_diffusion_steps == 10 and model.action_lr == 0.03  # from zoo_configs/diffusion_ql.yml
    assert model.policy_kwargs["net_arch"] == [16] and model.learning_starts == 100  # from -params
    # rl-zoo3 saves an OrderedDict, which only its own (unsafe) loader reads back.
    saved = yaml.load((run / "Pendulum-v1" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert saved["policy_improvement"] == "action_gradient"


@pytest.mark.slow  # trained_folder's rl-zoo3 training: 12 s on 2 loaded cores
def test_enjoy_runs_the_trained_model(trained_folder, capsys):
    pytest.importorskip("requests", reason="rl-zoo3's enjoy imports requests, which rl-zoo3 does not declare")
    assert (
        main(["enjoy", "--algo", "diffusion_ql", "--env", "Pendulum-v1", "-f", str(trained_folder), "-n", "50", "--no-render"])
        == 0
    )
    assert f"Loading {trained_folder / 'diffusion_ql' / 'Pendulum-v1_1' / 'Pendulum-v1.zip'}" in capsys.readouterr().out


@pytest.mark.slow
def test_optimize_runs_two_trials(tmp_path, capsys):
    argv = ["train", "--algo", "diffusion_ql", "--env", "sb3_difffp/Saddle-v0", "-n", "150", "-f", str(tmp_path)]
    argv += ["-optimize", "--n-trials", "2", "--n-startup-trials", "2", "--sampler", "random", "--pruner", "none"]
    argv += ["--eval-episodes", "2", "--no-optim-plots", "--seed", "0", "-params", "learning_starts:100"]
    assert main(argv) == 0
    (report,) = (tmp_path / "diffusion_ql").glob("report_sb3_difffp-Saddle-v0_2-trials-150-*.csv")
    with report.open() as f:
        trials = list(csv.DictReader(f))
    assert [trial["state"] for trial in trials] == ["COMPLETE", "COMPLETE"]
    assert {"params_n_diffusion_steps", "params_action_lr", "params_action_gradient_steps"} <= set(trials[0])
    assert "Number of finished trials:  2" in capsys.readouterr().out
