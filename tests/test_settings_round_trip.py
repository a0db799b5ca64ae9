"""
Every setting of fictitious play survives the way from the Python API to every command: a run made by
``FictitiousPlay(...)`` with a value other than the default, its folder opened by ``sb3-difffp fp`` (resumed with the
config its ``run.json`` records), ``exploitability``, ``tournament`` and ``plot``, each of which must open the run and
see that value. A setting a config cannot hold is recorded as such (``config_unavailable``) and every command says so.

The settings are walked from ``FictitiousPlay``'s signature and the config's keys: a new one fails here until it is
given a value below, or listed among those a config cannot hold or those that do not decide a run's results.
"""

import functools
import inspect
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from stable_baselines3 import SAC, TD3
from stable_baselines3.sac.policies import SACPolicy

from sb3_difffp.cli import main
from sb3_difffp.common.imports import class_path
from sb3_difffp.envs.games import game_named_by
from sb3_difffp.envs.one_shot import hide_and_seek, saddle_game
from sb3_difffp.experiments import running as running_module
from sb3_difffp.experiments import runs as runs_module
from sb3_difffp.experiments.config import OPTIONAL_KEYS, REQUIRED_KEYS, ExperimentConfig
from sb3_difffp.experiments.running import learner_kwargs
from sb3_difffp.fictitious_play import FictitiousPlay

TINY_SAC = dict(policy_kwargs=dict(net_arch=[8]), learning_starts=20, batch_size=16, buffer_size=200)
TINY_TD3 = dict(policy_kwargs=dict(net_arch=[4]), learning_starts=10, batch_size=8, buffer_size=100)
TINY_FIT = {"episodes": 20, "gradient_steps": 10, "batch_size": 16, "policy_kwargs": {"net_arch": {"pi": [8], "qf": [4]}}}
# What every run below starts from: tiny SAC best responses on hide and seek (itself a run setting, env_fn).
BASE: dict[str, Any] = dict(
    env_fn=hide_and_seek, algo=SAC, algo_kwargs=TINY_SAC, n_iterations=1, br_timesteps=40, eval_episodes=4, seed=0
)


def _same(key: str) -> Callable[[ExperimentConfig, Any], bool]:
    return lambda config, value: getattr(config, key) == value


# Each setting a config holds: its value other than FictitiousPlay's default, and how an opened run's config shows it.
DESCRIBED: dict[str, tuple[Any, Callable[[ExperimentConfig, Any], bool]]] = {
    "env_fn": (
        functools.partial(hide_and_seek, grid_size=51),
        # The shipped game's factory is recorded by its module path, and read back as the game's name.
        lambda config, value: config.game == game_named_by(class_path(value.func)) and config.env_kwargs == value.keywords,
    ),
    "algo": ({"player_0": SAC, "player_1": TD3}, lambda config, value: learner_kwargs(config)[0] == value),
    "algo_kwargs": ({"player_0": TINY_SAC, "player_1": TINY_TD3}, lambda config, value: learner_kwargs(config)[1] == value),
    "n_iterations": (1, _same("n_iterations")),
    "br_timesteps": (30, _same("br_timesteps")),
    "weighting": ("linear", _same("weighting")),
    "update": ("alternating", _same("update")),
    "seed": (3, lambda config, value: config.seeds == [value]),
    "eval_episodes": (3, _same("eval_episodes")),
    "n_envs": (2, _same("n_envs")),
    "warm_start": (True, _same("warm_start")),
    "keep_replay_buffer": (True, _same("keep_replay_buffer")),
    "deterministic_members": (True, _same("deterministic_members")),
    "opponent_sampling": ("step", _same("opponent_sampling")),
    "random_prefill": (10, _same("random_prefill")),
    "evaluation": ("episodes", _same("evaluation")),
    "average": ("distilled", _same("average")),
    "opponent": ("distilled", _same("opponent")),
    # The config records the fit with its defaults filled in: what was given is part of it.
    "distill_kwargs": (TINY_FIT, lambda config, value: value.items() <= config.distill_kwargs.items()),
}
# The config keys each API argument becomes (the others keep their names).
CONFIG_KEYS = {"env_fn": ("game", "env_kwargs"), "algo_kwargs": ("hyperparams",), "seed": ("seeds",)}


def _steps(k: int) -> int:
    return 40


def _rate(k: int) -> float:
    return 1 / (k + 2)


# Settings whose other values a config cannot hold (a Python object, or a key it has not): the run records why.
# ``policy`` is among them: the aliases other than "MlpPolicy" are for dict and image observations, which fictitious
# play's games do not have, and a config names no policy class.
UNDESCRIBED: dict[str, dict[str, Any]] = {
    "br_timesteps": {"br_timesteps": _steps},
    "weighting": {"weighting": _rate},
    "policy": {"policy": SACPolicy},
    "reference_learner": {"reference_learner": TD3, "reference_kwargs": TINY_TD3, "reference_timesteps": 20},
    "reference_kwargs": {"reference_kwargs": TINY_TD3},
    "reference_timesteps": {"reference_timesteps": 20},
}
# Arguments that do not decide a run's results: neither in its fingerprint nor in its config.
NOT_RUN_SETTINGS = {
    "save_dir",
    "torch_threads",
    "progress_bar",
    "verbose",
    "executor",
    "ray_address",
    "tensorboard_log",
    "_init_run_folder",
}
# The runs made: the settings each one gives its DESCRIBED value (the others are BASE's, or the default).
RUNS = {
    "distilled": ("average", "opponent", "distill_kwargs", "weighting", "update", "seed", "deterministic_members"),
    "learners": (
        "env_fn",
        "algo",
        "algo_kwargs",
        "n_iterations",
        "br_timesteps",
        "eval_episodes",
        "n_envs",
        "warm_start",
        "keep_replay_buffer",
        "opponent_sampling",
        "random_prefill",
        "evaluation",
    ),
}
# Each setting alone in a run of its own, for the slow campaign, with the settings it needs: a replay buffer is kept
# only by warm starts, and a distilled average is fitted with the tiny fit (the default one takes minutes).
NEEDS = {"keep_replay_buffer": ("warm_start",), "opponent": ("average", "distill_kwargs"), "average": ("distill_kwargs",)}
ALONE = {name: (*NEEDS.get(name, ()), name) for name in DESCRIBED if name != "distill_kwargs"}
SCORER = ["--timesteps", "30", "--eval-episodes", "2", "--hyperparams", "learning_starts:10", "batch_size:8"]


def test_every_setting_is_covered():
    """Every argument of FictitiousPlay and every config key is given a value here, or said to decide nothing."""
    arguments = set(inspect.signature(FictitiousPlay.__init__).parameters) - {"self"}
    listed = set(DESCRIBED) | set(UNDESCRIBED) | NOT_RUN_SETTINGS
    assert arguments == listed, f"not covered: {sorted(arguments - listed)}; not arguments: {sorted(listed - arguments)}"
    keys = {key for name in DESCRIBED for key in CONFIG_KEYS.get(name, (name,))} | {"policy"}
    assert keys == {*REQUIRED_KEYS, *OPTIONAL_KEYS}, sorted(keys ^ {*REQUIRED_KEYS, *OPTIONAL_KEYS})
    for names in (RUNS, ALONE):
        assert {name for group in names.values() for name in group} == set(DESCRIBED)
    for name, (value, _) in DESCRIBED.items():
        default = inspect.signature(FictitiousPlay.__init__).parameters[name].default
        assert value != default, f"{name}: {value!r} is its default"


def spy(monkeypatch: pytest.MonkeyPatch, module: Any, name: str, pick: Callable[[tuple, Any], Any]) -> list[Any]:
    """``module.name`` wrapped: the list fills with ``pick(arguments, result)`` of each call."""
    seen: list[Any] = []
    original = getattr(module, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        result = original(*args, **kwargs)
        seen.append(pick(args, result))
        return result

    monkeypatch.setattr(module, name, wrapper)
    return seen


def make_run(save_dir: Path, settings: tuple[str, ...]) -> FictitiousPlay:
    fp = FictitiousPlay(**{**BASE, **{name: DESCRIBED[name][0] for name in settings}, "save_dir": save_dir})
    return fp.learn()


def check_every_verb(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any, settings: tuple[str, ...]) -> None:
    """A run with ``settings`` made from Python; every command opens it, and sees each value."""
    save_dir = tmp_path / "run"
    fp = make_run(save_dir, settings)
    recorded = json.loads((save_dir / "run.json").read_text())
    assert "config" in recorded, recorded.get("config_unavailable")

    # fp: the run as a seed folder of a results folder started with the recorded config, resumed one iteration on.
    out = tmp_path / "results"
    shutil.copytree(save_dir, out / f"seed{fp.seed}")
    config_file = tmp_path / "recorded.yml"
    config_file.write_text(yaml.safe_dump({**recorded["config"], "n_iterations": fp.n_iterations + 1}))
    opened = {"fp": spy(monkeypatch, running_module, "fictitious_play", lambda args, result: args[0])}
    assert main(["fp", str(config_file), "--out", str(out), "--no-progress-bar", "--verbose", "0"]) == 0, capsys.readouterr()
    assert len(runs_module.RunDirectory(out / f"seed{fp.seed}").read_history()) == fp.n_iterations + 1

    average = "distilled" if fp.average == "distilled" else "mixture"
    commands = {
        "exploitability": ["exploitability", str(save_dir), *SCORER],
        "tournament": ["tournament", f"a={save_dir}", f"b={save_dir}", "--games", "2", "--resamples", "5"],
        "plot": ["plot", str(save_dir), "--out", str(tmp_path / "plots")],
    }
    commands["tournament"] += ["--average", average, "mixture"]
    for verb, argv in commands.items():
        opened[verb] = spy(monkeypatch, runs_module, "load_run", lambda args, result: result.config)
        assert main(argv) == 0, (verb, capsys.readouterr())
        monkeypatch.undo()
    for verb, configs in opened.items():
        assert configs, f"{verb} opened no run"
        for config in configs:
            for name in settings:
                value, seen = DESCRIBED[name]
                if verb == "fp" and name == "n_iterations":  # resumed one iteration on
                    value += 1
                assert seen(config, value), f"{verb} sees {name} other than {value!r}"


@pytest.mark.parametrize("settings", list(RUNS.values()), ids=list(RUNS))
def test_every_verb_opens_a_python_run_with_its_settings(tmp_path, monkeypatch, capsys, settings):
    check_every_verb(tmp_path, monkeypatch, capsys, settings)


@pytest.mark.slow
@pytest.mark.parametrize("settings", list(ALONE.values()), ids=list(ALONE))
def test_every_verb_opens_a_python_run_of_one_setting(tmp_path, monkeypatch, capsys, settings):
    check_every_verb(tmp_path, monkeypatch, capsys, settings)


@pytest.mark.parametrize("name", list(UNDESCRIBED))
def test_every_verb_says_why_a_run_has_no_config(tmp_path, capsys, name):
    """A setting a config cannot hold is recorded as the reason, which each command gives in one line."""
    save_dir = tmp_path / "run"
    FictitiousPlay(**{**BASE, **UNDESCRIBED[name], "save_dir": save_dir})
    why = json.loads((save_dir / "run.json").read_text()).get("config_unavailable", "")
    assert why.startswith(name), why
    for argv in (
        ["exploitability", str(save_dir), *SCORER],
        ["tournament", f"a={save_dir}", f"b={save_dir}"],
        ["plot", str(save_dir)],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and why in err, err


@pytest.mark.parametrize("name", [name for name in ALONE if name != "n_iterations"])  # a run may go on
def test_a_resume_with_another_value_is_refused(tmp_path, name):
    """What ``run.json`` compares on a resume (the run's identity and fingerprint) tells each setting's value apart."""
    from sb3_difffp.fictitious_play.description import game_identity
    from sb3_difffp.fictitious_play.settings import run_settings

    def settings(names: tuple[str, ...]) -> dict[str, Any]:
        values = {**BASE, **{other: DESCRIBED[other][0] for other in names}, "save_dir": tmp_path}
        fp = FictitiousPlay(**values, _init_run_folder=False)
        return run_settings(fp.agents, fp.seed, fp.algos, fp.settings, fp.algo_kwargs, game_identity(fp.env_fn))

    # Against the same run with the setting at its default: with average's, the fit goes too (it would fit nothing).
    assert settings(ALONE[name]) != settings(() if name == "average" else NEEDS.get(name, ()))


@pytest.mark.parametrize("stored", [None, 1, 2, 4, "3"])
def test_a_run_folder_of_another_format_is_refused_by_every_verb(tmp_path, capsys, stored):
    """No reader of other layouts: a ``run.json`` of another format is refused in one line naming both versions."""
    from sb3_difffp.store.layout import RUN_FORMAT

    save_dir = tmp_path / "run"
    FictitiousPlay(**{**BASE, "n_iterations": 0, "save_dir": save_dir})
    run_file = save_dir / "run.json"
    recorded = json.loads(run_file.read_text())
    assert recorded["format"] == RUN_FORMAT
    if stored is None:
        del recorded["format"]  # a folder of the releases before the format was recorded
    else:
        recorded["format"] = stored
    run_file.write_text(json.dumps(recorded))
    before = run_file.read_bytes()
    shown = 1 if stored is None else repr(stored) if isinstance(stored, str) else stored
    message = f"{run_file} is a run folder of format {shown}, and this version of sb3-difffp reads format {RUN_FORMAT}"
    with pytest.raises(ValueError, match=re.escape(message)):
        FictitiousPlay(**{**BASE, "save_dir": save_dir})
    for argv in (["exploitability", str(save_dir), *SCORER], ["plot", str(save_dir)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and message in err, err
    assert run_file.read_bytes() == before


def test_the_settings_are_declared_once():
    """Each setting's default, check and doc is its field's; the API, the config and the fingerprint follow them."""
    import dataclasses

    from sb3_difffp.experiments.config import ExperimentConfig
    from sb3_difffp.fictitious_play import FPSettings, SettingError

    parameters = inspect.signature(FictitiousPlay.__init__).parameters
    for item in dataclasses.fields(FPSettings):
        assert parameters[item.name].default == (None if item.name == "reference_kwargs" else item.default), item.name
        assert FPSettings.doc(item.name)
    assert set(FPSettings.names(config=True)) <= {*REQUIRED_KEYS, *OPTIONAL_KEYS}
    assert ExperimentConfig(game="hide_and_seek", algo="sac").settings() == FPSettings()
    assert set(FPSettings().fingerprint({"p": {}})) == {"algo_kwargs", *FPSettings.names()} - {"n_iterations"}
    with pytest.raises(SettingError, match="eval_episodes must be an integer >= 1 and <= 1000000, got 0") as refused:
        FPSettings(eval_episodes=0)
    assert (refused.value.name, refused.value.reason) == ("eval_episodes", "must be an integer >= 1 and <= 1000000, got 0.")
    with pytest.raises(dataclasses.FrozenInstanceError):
        FPSettings().eval_episodes = 3  # type: ignore[misc]
    assert FPSettings().replace(update="alternating").update == "alternating"
    with pytest.raises(SettingError, match="update is 'both'"):
        FPSettings().replace(update="both")


@pytest.mark.parametrize(
    "option, value, setting",
    [
        ("--deterministic-members", None, ("deterministic_members", True)),
        ("--eval-episodes", "3", ("eval_episodes", 3)),
        ("--n-iterations", "2", ("n_iterations", 2)),
        ("--opponent-sampling", "step", ("opponent_sampling", "step")),
    ],
)
def test_each_scalar_setting_has_an_option_of_fp(tmp_path, monkeypatch, option, value, setting):
    """``sb3-difffp fp --<setting>`` replaces the config's value, and the run is made with it."""
    config = tmp_path / "tiny.yml"
    config.write_text(yaml.safe_dump({"game": "hide_and_seek", "algo": "td3", "n_iterations": 1, "br_timesteps": 30}))
    made = spy(monkeypatch, running_module, "fictitious_play", lambda args, result: args[0])
    monkeypatch.setattr(running_module, "run_experiment", lambda config, out, **kwargs: made.append(config) or [])
    argv = ["fp", str(config), "--out", str(tmp_path / "out"), option, *([value] if value else [])]
    assert main(argv) == 0
    name, expected = setting
    assert getattr(made[-1], name) == expected


def test_the_game_is_compared_on_a_resume(tmp_path):
    """A run resumed on another game (or the same game with other keyword arguments) is refused, naming the game."""
    FictitiousPlay(**{**BASE, "n_iterations": 0, "save_dir": tmp_path})
    for other in (saddle_game, functools.partial(hide_and_seek, grid_size=51)):
        with pytest.raises(ValueError, match=r"run\.json was written by a run with game=.*hide_and_seek"):
            FictitiousPlay(**{**BASE, "env_fn": other, "n_iterations": 0, "save_dir": tmp_path})


def test_a_config_and_the_api_give_one_game_identity():
    """The config's game builds the run by the factory the API passes: one identity, so either resumes the other."""
    from sb3_difffp.experiments.config import game_factory
    from sb3_difffp.fictitious_play.description import game_identity

    shipped = game_identity(hide_and_seek)
    assert game_identity(game_factory("hide_and_seek")) == shipped == game_identity(lambda: hide_and_seek())
    assert game_identity(functools.partial(hide_and_seek, grid_size=51))["env_kwargs"] == {"grid_size": 51}
    assert game_identity(saddle_game) != game_identity(hide_and_seek)  # one class, two games: told apart by name
