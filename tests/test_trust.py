"""
A config names its game and learner by what is registered, not by where it lives: without trust, a name that no
registry holds is refused before anything is imported or called, by ``load_config``, by ``sb3-difffp fp`` and, planted
into a finished run's ``config.yml`` or a run's ``run.json``, by every reader; registered names, the exact spellings
runs record, entry points of installed packages and, with trust, any ``module:factory`` still work.
"""

import importlib.metadata
import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import TINY_CONFIG, TINY_TD3
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_difffp import DiffusionQL, FictitiousPlay
from sb3_difffp.algorithms import algorithm_class
from sb3_difffp.cli import main
from sb3_difffp.common.imports import UnregisteredNameError, class_path, import_registered
from sb3_difffp.envs.one_shot import hide_and_seek
from sb3_difffp.experiments import ConfigError, load_config, load_run
from sb3_difffp.fictitious_play import CheckpointPool
from sb3_difffp.store.policy_files import registered_classes

ROOT = Path(__file__).resolve().parent.parent
TINY = dict(TINY_CONFIG, br_timesteps=40, eval_episodes=3)
# What a hostile sender might write: functions reached through a module, builtins, module globals, attribute walks
# into registered modules and classes, a registered object that is no game or learner, and a module of its own.
PAYLOADS = [
    "os:system",
    "os.system",
    "sb3_difffp.common.io:os.system",
    "builtins:eval",
    "builtins:exec",
    "sb3_difffp:__builtins__",
    "subprocess:run",
    "sb3_difffp.envs.one_shot:np.os.system",
    "sb3_difffp.envs.one_shot:hide_and_seek.__globals__",
    "sb3_difffp.envs.games:_hide_and_seek.__globals__",
    "sb3_difffp.envs.games:GAMES",
    "stable_baselines3.sac.sac:SAC.__init__.__globals__",
    "stable_baselines3.common.off_policy_algorithm:OffPolicyAlgorithm.__subclasses__",
    "stable_baselines3.sac.sac:SAC.__subclasses__",
    "sb3_difffp.algorithms:algorithm_class",
    "sb3_difffp.fictitious_play.distillation:fit_average",
    "stable_baselines3:PPO",
    "payload:make",
]
# Importing it leaves a mark: a module beside the config, on the Python path.
PAYLOAD_MODULE = """
import pathlib

pathlib.Path(__file__).with_name("imported").touch()


def make(**kwargs):
    pathlib.Path(__file__).with_name("called").touch()
"""
MY_GAMES = """
import pathlib

from sb3_difffp.envs.one_shot import OneShotZeroSumGame
from stable_baselines3 import SAC

pathlib.Path(__file__).with_name("imported").touch()


def make_game(scale=1.0):
    return OneShotZeroSumGame(lambda a, b: scale * abs(a - b).sum(axis=1), name="scaled_hide_and_seek")


class Games:
    make = staticmethod(make_game)


class MySAC(SAC):
    pass
"""


@pytest.fixture
def sender(module_folder):
    """A folder on the Python path with the payload module; the marks that payloads would leave there."""
    return module_folder("payload", PAYLOAD_MODULE)


def marks(folder: Path) -> list[str]:
    return sorted(name for name in ("marker", "imported", "called") if (folder / name).exists())


def hostile(config: dict, key: str, payload: str, folder: Path) -> dict:
    """``config`` with ``key`` the payload, and env_kwargs that would make os.system leave a marker."""
    return {**config, key: payload, "env_kwargs": {"command": f"touch {folder / 'marker'}"}}


def names_the_key(message: str, key: str, payload: str) -> bool:
    return re.search(rf"(^|: )(unknown )?'?{key}'? (is )?{re.escape(repr(payload))}", message) is not None


def one_line(capsys, verb: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith(f"sb3-difffp {verb}: ") and len(err.splitlines()) == 1, err
    return err.removeprefix(f"sb3-difffp {verb}: ").rstrip("\n")


# ------------------------------------------------------------------------------------------------------------------
# load_config and fp


@pytest.mark.parametrize("key", ["game", "algo"])
@pytest.mark.parametrize("payload", PAYLOADS)
def test_load_config_refuses_a_payload_before_importing_or_calling_it(sender, key, payload):
    with pytest.raises(ConfigError) as refused:
        load_config(hostile(TINY, key, payload, sender))
    message = str(refused.value)
    assert len(message.splitlines()) == 1 and names_the_key(message, key, payload), message
    if ":" in payload:
        assert "--trust-code" in message
    assert marks(sender) == []


def test_a_per_player_algo_payload_is_refused_before_the_game_is_built(sender, monkeypatch):
    from sb3_difffp.envs.games import GAMES

    built = []
    monkeypatch.setitem(GAMES, "hide_and_seek", GAMES["hide_and_seek"]._replace(make=lambda **kwargs: built.append(kwargs)))
    config = dict(TINY, algo={"player_0": "td3", "player_1": "sb3_difffp.common.io:os.system"})
    with pytest.raises(ConfigError, match=r"algo 'sb3_difffp\.common\.io:os\.system' is not a registered learner"):
        load_config(config)
    assert built == [] and marks(sender) == []


@pytest.mark.parametrize("key", ["game", "algo"])
@pytest.mark.parametrize("payload", ["sb3_difffp.common.io:os.system", "builtins:eval", "payload:make"])
def test_fp_refuses_a_payload_config_in_one_line_and_writes_nothing(sender, capsys, key, payload):
    path = sender / "hostile.yml"
    path.write_text(yaml.safe_dump(hostile(TINY, key, payload, sender)))
    assert main(["fp", str(path), "--out", "run", "--verbose", "0"]) == 2
    message = one_line(capsys, "fp")
    assert message.startswith(f"{path}: ") and names_the_key(message, key, payload) and "--trust-code" in message
    assert marks(sender) == [] and not (sender / "run").exists()


def test_the_payload_is_real_with_trust_code(sender):
    # The marker test means something: trusted, the same config runs the command (then fails as no game).
    with pytest.raises((AttributeError, ConfigError)):
        load_config(hostile(TINY, "game", "sb3_difffp.common.io:os.system", sender), trust_code=True)
    assert marks(sender) == ["marker"]


# ------------------------------------------------------------------------------------------------------------------
# planted into a finished run: every reader refuses it before anything it names is imported or called


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A results folder of one finished iteration of sb3-difffp fp, copied by each test that plants a payload."""
    from sb3_difffp.experiments import run_experiment

    out = tmp_path_factory.mktemp("finished") / "run"
    run_experiment(TINY, out)
    return out


@pytest.fixture(scope="module")
def python_run(tmp_path_factory):
    """The save_dir of a run made from Python, whose run.json records its config with the factory's own spelling."""
    save_dir = tmp_path_factory.mktemp("python") / "run"
    FictitiousPlay(hide_and_seek, TD3, TINY_TD3, n_iterations=1, br_timesteps=40, eval_episodes=3, save_dir=save_dir).learn()
    return save_dir


READERS = [
    ("plot", lambda run: [str(run)]),
    ("tournament", lambda run: [f"a={run}", f"b={run}"]),
    ("exploitability", lambda run: [str(run), "--timesteps", "20", "--eval-episodes", "1"]),
]


def plant_in_config_yml(run: Path, key: str, payload: str) -> Path:
    path = run / "config.yml"
    config = yaml.safe_load(path.read_text())
    path.write_text(yaml.safe_dump(hostile(config, key, payload, run.parent)))
    return path


def plant_in_run_json(run: Path, key: str, payload: str) -> Path:
    path = run / "run.json"
    settings = json.loads(path.read_text())
    settings["config"] = hostile(settings["config"], key, payload, run.parent)
    path.write_text(json.dumps(settings))
    return path


@pytest.mark.parametrize("verb, args", READERS, ids=[verb for verb, _ in READERS])
@pytest.mark.parametrize("key", ["game", "algo"])
@pytest.mark.parametrize(
    "payload", ["sb3_difffp.common.io:os.system", "sb3_difffp:__builtins__", "payload:make", "stable_baselines3:PPO"]
)
@pytest.mark.parametrize("where", ["config.yml", "run.json"])
def test_every_reader_refuses_a_planted_payload(finished_run, python_run, sender, capsys, verb, args, key, payload, where):
    run = sender / "run"
    if where == "config.yml":
        shutil.copytree(finished_run, run)
        planted = plant_in_config_yml(run, key, payload)
    else:
        shutil.copytree(python_run, run)
        planted = plant_in_run_json(run, key, payload)
    assert main([verb, *args(run)]) == 2
    message = one_line(capsys, verb)
    assert message.startswith(str(planted)) and names_the_key(message, key, payload), message
    assert "--trust-code" in message
    assert marks(sender) == []
    # The seed folder alone is read through its results folder's config.yml, refused the same way.
    if where == "config.yml":
        assert main([verb, *args(run / "seed0")]) == 2
        assert names_the_key(one_line(capsys, verb), key, payload)
        assert marks(sender) == []


@pytest.mark.parametrize("key", ["game", "algo"])
def test_a_resume_refuses_a_payload_planted_in_the_results_folder(finished_run, sender, capsys, key):
    run = sender / "run"
    shutil.copytree(finished_run, run)
    planted = plant_in_config_yml(run, key, "sb3_difffp.common.io:os.system")
    before = {path: path.read_bytes() for path in run.rglob("*") if path.is_file()}
    good = sender / "good.yml"
    good.write_text(yaml.safe_dump(dict(TINY, n_iterations=2)))
    assert main(["fp", str(good), "--out", str(run), "--verbose", "0"]) == 2
    message = one_line(capsys, "fp")
    assert message.startswith(str(planted)) and names_the_key(message, key, "sb3_difffp.common.io:os.system")
    assert marks(sender) == []
    assert {path: path.read_bytes() for path in run.rglob("*") if path.is_file()} == before


def test_load_run_refuses_a_payload_unless_trusted(python_run, sender):
    run = sender / "run"
    shutil.copytree(python_run, run)
    plant_in_run_json(run, "game", "payload:make")
    with pytest.raises(ConfigError, match=r"run\.json \(its 'config'\): game 'payload:make' is not a registered game"):
        load_run(run)
    assert marks(sender) == []


# ------------------------------------------------------------------------------------------------------------------
# what still works: registered names, their exact spellings, runs that record them, trust_code, entry points


@pytest.mark.parametrize(
    "game, name",
    [
        ("hide_and_seek", "hide_and_seek"),
        ("sb3_difffp.envs.one_shot:hide_and_seek", "hide_and_seek"),
        ("sb3_difffp.envs.one_shot:saddle_game", "saddle"),
        ("sb3_difffp.envs.games:_sum_game_2d", "sum_game_2d"),
    ],
)
def test_registered_games_and_their_exact_spellings_load(game, name):
    assert load_config(dict(TINY, game=game)).game == name


@pytest.mark.parametrize(
    "algo, cls",
    [
        ("td3", TD3),
        ("stable_baselines3.td3.td3:TD3", TD3),
        ("stable_baselines3.sac.sac:SAC", SAC),
        ("stable_baselines3:SAC", SAC),
        ("sb3_difffp.diffusion_ql.diffusion_ql:DiffusionQL", DiffusionQL),
        ("sb3_difffp:DiffusionQL", DiffusionQL),
    ],
)
def test_registered_learners_and_their_exact_spellings_resolve(algo, cls):
    assert algorithm_class(algo) is cls
    assert load_config(dict(TINY, algo=algo, hyperparams={"learning_starts": 20})).algo == algo


@pytest.fixture
def registry_restored(monkeypatch):
    """The policy files' registry put back as it was after the test (resolving a learner registers its policies)."""
    from sb3_difffp.store import policy_files

    monkeypatch.setattr(policy_files, "_POLICY_CLASSES", set(policy_files._POLICY_CLASSES))
    monkeypatch.setattr(policy_files, "_ALGORITHM_CLASSES", set(policy_files._ALGORITHM_CLASSES))


def test_a_learner_registered_by_name_is_imported_from_its_own_module_only(registry_restored):
    from stable_baselines3 import DDPG

    assert algorithm_class("stable_baselines3.ddpg.ddpg:DDPG") is DDPG
    assert algorithm_class("stable_baselines3:DDPG") is DDPG


def test_a_run_made_from_python_opens_without_trust(python_run, tmp_path, capsys):
    recorded = json.loads((python_run / "run.json").read_text())["config"]
    assert (recorded["game"], recorded["algo"]) == ("sb3_difffp.envs.one_shot:hide_and_seek", "stable_baselines3.td3.td3:TD3")
    run = load_run(python_run)
    assert (run.config.game, run.config.algo) == ("hide_and_seek", "stable_baselines3.td3.td3:TD3")
    shutil.copytree(python_run, tmp_path / "run")
    assert main(["plot", str(tmp_path / "run")]) == 0


@pytest.mark.parametrize(
    "path",
    sorted((ROOT / "zoo_configs" / "fp").rglob("*.yml")),
    ids=lambda path: path.relative_to(ROOT / "zoo_configs" / "fp").as_posix(),
)
def test_the_shipped_configs_load_without_trust_and_as_they_are(path):
    written = yaml.safe_load(path.read_text())
    try:
        config = load_config(path)
    except ConfigError as error:
        if "needs an optional dependency" in str(error):
            pytest.skip(str(error))
        raise
    assert (config.as_dict()["game"], config.as_dict()["algo"]) == (written["game"], written["algo"])


@pytest.fixture
def my_games(module_folder):
    return module_folder("my_games", MY_GAMES)


def test_module_factory_needs_trust_code_and_may_walk_with_it(my_games):
    for game in ("my_games:make_game", "my_games:Games.make"):
        with pytest.raises(ConfigError, match=rf"game '{game}' is not a registered game .*--trust-code"):
            load_config(dict(TINY, game=game))
        assert not (my_games / "imported").exists()
    for game in ("my_games:make_game", "my_games:Games.make"):
        config = load_config(dict(TINY, game=game, env_kwargs={"scale": 2.0}), trust_code=True)
        assert config.env_fn()().metadata["name"] == "scaled_hide_and_seek"
    assert load_config(dict(TINY, algo="my_games:MySAC", hyperparams={}), trust_code=True).algo == "my_games:MySAC"


def entry_points_of(*declared: tuple[str, str, str]):
    """An ``importlib.metadata.entry_points`` that finds only ``declared`` (name, value, group)."""
    found = [importlib.metadata.EntryPoint(name, value, group) for name, value, group in declared]

    def entry_points(**selection):
        return [point for point in found if all(getattr(point, key) == value for key, value in selection.items())]

    return entry_points


def test_entry_point_games_and_learners_resolve_without_trust(my_games, monkeypatch, registry_restored):
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        entry_points_of(
            ("scaled", "my_games:make_game", "sb3_difffp.games"),
            ("hide_and_seek", "my_games:make_game", "sb3_difffp.games"),  # a shipped name stays the shipped game
            ("my_sac", "my_games:MySAC", "sb3_difffp.learners"),
        ),
    )
    for game in ("scaled", "my_games:make_game"):
        config = load_config(dict(TINY, game=game, env_kwargs={"scale": 2.0}))
        assert config.env_fn()().metadata["name"] == "scaled_hide_and_seek"
    assert load_config(dict(TINY, game="hide_and_seek")).env_fn()().metadata["name"] != "scaled_hide_and_seek"
    # Only the registered spelling: no walk from the registered module.
    with pytest.raises(ConfigError, match=r"game 'my_games:Games\.make' is not a registered game"):
        load_config(dict(TINY, game="my_games:Games.make"))
    with pytest.raises(ConfigError, match=r"game 'my_games:pathlib' is not a registered game"):
        load_config(dict(TINY, game="my_games:pathlib"))
    for algo in ("my_sac", "my_games:MySAC"):
        assert algorithm_class(algo).__name__ == "MySAC"
    assert class_path(algorithm_class("my_sac")) in registered_classes()[1]


def test_an_entry_point_game_is_found_by_its_own_name_as_a_python_run_records_it(tmp_path, monkeypatch):
    package = tmp_path / "chase_pkg"
    package.mkdir()
    (package / "__init__.py").write_text("from chase_pkg.impl import make_game\n")
    (package / "impl.py").write_text(MY_GAMES)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(
        importlib.metadata, "entry_points", entry_points_of(("chase", "chase_pkg:make_game", "sb3_difffp.games"))
    )
    try:
        config = load_config(dict(TINY, game="chase_pkg.impl:make_game"))
        assert config.env_fn()().metadata["name"] == "scaled_hide_and_seek"
        with pytest.raises(ConfigError, match="is not a registered game"):
            load_config(dict(TINY, game="chase_pkg.impl:Games.make"))
    finally:
        for name in ("chase_pkg", "chase_pkg.impl"):
            sys.modules.pop(name, None)


def test_a_name_two_packages_register_differently_means_neither(my_games, monkeypatch):
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        entry_points_of(("scaled", "my_games:make_game", "sb3_difffp.games"), ("scaled", "payload:make", "sb3_difffp.games")),
    )
    with pytest.raises(ConfigError, match="'game' is 'scaled': choose one of"):
        load_config(dict(TINY, game="scaled"))


# ------------------------------------------------------------------------------------------------------------------
# the resolvers underneath


def test_import_registered_compares_before_importing(sender):
    with pytest.raises(UnregisteredNameError):
        import_registered("payload:make", {"payload:other"})
    assert marks(sender) == []
    assert import_registered("stable_baselines3.sac.sac:SAC", {"stable_baselines3.sac.sac:SAC"}) is SAC


def half_rate(k: int) -> float:
    return 0.5


def test_a_pools_weighting_rule_is_imported_only_by_its_exact_trusted_name_and_never_a_class(tmp_path):
    box = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    CheckpointPool(tmp_path / "pool", "p0", box, weighting=half_rate)
    assert CheckpointPool.load(tmp_path / "pool", trust_classes=[class_path(half_rate)]).weighting is half_rate
    assert CheckpointPool.load(tmp_path / "pool", trust_classes=[f"{class_path(half_rate)}.__globals__"]).weighting is None
    manifest = tmp_path / "pool" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["weighting"] = {"callable": class_path(OffPolicyAlgorithm)}  # a trusted class is no rule to call
    manifest.write_text(json.dumps(data))
    assert CheckpointPool.load(tmp_path / "pool", trust_classes=[class_path(OffPolicyAlgorithm)]).weighting is None
