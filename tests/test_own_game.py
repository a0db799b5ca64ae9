"""
Your own game, end to end: a config's ``game: module:factory`` (with --trust-code, as ``algo:``), a run made from
Python opened by ``tournament``, ``exploitability`` and ``plot``, a clear line for a run they cannot rebuild, and
tournaments that say when they rank by return.
"""

import functools
import json
import re

import pytest
import yaml
from conftest import TINY_CONFIG, TINY_TD3
from stable_baselines3 import TD3
from torch import nn

from sb3_difffp import FictitiousPlay
from sb3_difffp.cli import main
from sb3_difffp.envs.one_shot import hide_and_seek
from sb3_difffp.experiments import ConfigError, load_config, load_run, tournament, tournament_markdown
from sb3_difffp.fictitious_play.description import describe_run

TINY = dict(TINY_CONFIG, br_timesteps=40, eval_episodes=3)
TD3_KWARGS = TINY_TD3
# A game the package does not ship: hide-and-seek's payoff scaled, without outcomes; importing it leaves a mark.
MY_GAMES = """
import pathlib

from sb3_difffp.envs.one_shot import OneShotZeroSumGame

pathlib.Path(__file__).with_name("imported").touch()


def make_game(scale=1.0):
    return OneShotZeroSumGame(lambda a, b: scale * abs(a - b).sum(axis=1), name="scaled_hide_and_seek")
"""


@pytest.fixture
def my_games(module_folder):
    return module_folder("my_games", MY_GAMES)


def api_run(save_dir, env_fn=hide_and_seek, algo_kwargs=TD3_KWARGS, **overrides):
    kwargs = {**dict(n_iterations=1, br_timesteps=40, eval_episodes=3, save_dir=save_dir, seed=0), **overrides}
    return FictitiousPlay(env_fn, TD3, algo_kwargs, **kwargs)


def test_a_config_game_of_module_factory_is_imported_only_with_trust_code(my_games, capsys):
    config = dict(TINY, game="my_games:make_game", env_kwargs={"scale": 2.0})
    with pytest.raises(ConfigError, match=r"game 'my_games:make_game' is not a registered game"):
        load_config(config)
    path = my_games / "mine.yml"
    path.write_text(yaml.safe_dump(config))
    assert main(["fp", str(path), "--out", "run", "--verbose", "0"]) == 2
    err = capsys.readouterr().err
    assert "--trust-code" in err and len(err.splitlines()) == 1
    assert not (my_games / "imported").exists() and not (my_games / "run").exists()
    assert main(["fp", str(path), "--out", "run", "--verbose", "0", "--no-progress-bar", "--trust-code"]) == 0
    assert yaml.safe_load((my_games / "run" / "config.yml").read_text())["game"] == "my_games:make_game"
    assert load_run(my_games / "run", trust_code=True).config.env_fn()().metadata["name"] == "scaled_hide_and_seek"


@pytest.mark.parametrize(
    "game, message",
    [
        ("my_games:no_such_factory", r"cannot import game 'my_games:no_such_factory' \(.*\): is its module on the Python"),
        ("my_games:pathlib", r"game 'my_games:pathlib' is not callable: name a function or class that builds"),
        ("chess", r"'game' is 'chess': choose one of hide_and_seek, .*, or give 'module:factory' \(your own game\)"),
    ],
)
def test_a_config_game_that_cannot_be_built_is_refused_in_one_line(my_games, game, message):
    with pytest.raises(ConfigError, match=message) as refused:
        load_config(dict(TINY, game=game), trust_code=True)
    assert len(str(refused.value).splitlines()) == 1


def test_a_shipped_games_factory_reads_as_its_name():
    assert load_config(dict(TINY, game="sb3_difffp.envs.one_shot:hide_and_seek")).game == "hide_and_seek"
    assert load_config(dict(TINY, game="sb3_difffp.envs.games:_saddle")).game == "saddle"


@pytest.mark.slow
def test_runs_made_from_python_open_in_the_analysis_commands(my_games, capsys):
    from my_games import make_game

    for name in ("td3_a", "td3_b"):
        api_run(my_games / name, functools.partial(make_game, scale=2.0), weighting="nash").learn()
    recorded = json.loads((my_games / "td3_a" / "run.json").read_text())["config"]
    assert recorded["game"] == "my_games:make_game" and recorded["env_kwargs"] == {"scale": 2.0}
    assert recorded["algo"] == "stable_baselines3.td3.td3:TD3" and recorded["hyperparams"] == TD3_KWARGS
    assert (recorded["weighting"], recorded["seeds"], recorded["br_timesteps"]) == ("nash", [0], 40)
    with pytest.raises(
        ConfigError, match=r"td3_a/run\.json \(its 'config'\): game 'my_games:make_game' is not a registered game"
    ):
        load_run(my_games / "td3_a")
    assert load_run(my_games / "td3_a", trust_code=True).config.env_kwargs == {"scale": 2.0}
    capsys.readouterr()

    assert main(["tournament", "td3_a", "td3_b", "--games", "4", "--resamples", "50", "--trust-code"]) == 0
    assert capsys.readouterr().out.startswith("Ranked by return: 8 of 8 games reported no info['outcome']")
    assert main(["plot", "td3_a", "td3_b", "--trust-code"]) == 0
    assert (my_games / "td3_a" / "exploitability.png").is_file()
    argv = ["exploitability", "td3_a", "--timesteps", "30", "--eval-episodes", "2", "--hyperparams", "learning_starts:10"]
    assert main([*argv, "--trust-code"]) == 0
    assert "| td3_a | 1 | 1 |" in capsys.readouterr().out
    # A shipped game needs no trust: its factory reads as its name.
    api_run(my_games / "shipped").learn()
    assert load_run(my_games / "shipped").config.game == "hide_and_seek"


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"env_fn": lambda: hide_and_seek()}, r"env_fn, which builds the game, is '.*<lambda>', a lambda or a function"),
        ({"env_fn": functools.partial(hide_and_seek, 401)}, r"env_fn is a functools.partial with positional arguments"),
        (
            {"algo_kwargs": dict(learning_starts=20, policy_kwargs=dict(activation_fn=nn.Tanh))},
            r"algo_kwargs of 'player_0', 'policy_kwargs', 'activation_fn' hold <class 'torch.nn.modules.activation.Tanh'>",
        ),
        ({"br_timesteps": lambda k: 40}, r"br_timesteps is a Python object .*: give a number of steps"),
        ({"reference_learner": TD3}, r"reference_learner is set, and a config has no key for it"),
    ],
)
def test_a_run_that_a_config_cannot_describe_records_why(tmp_path, overrides, message):
    env_fn = overrides.pop("env_fn", hide_and_seek)
    fp = api_run(tmp_path / "run", env_fn, _init_run_folder=False, **overrides)
    description = describe_run(fp.env_fn, fp.settings, fp.agents, fp.algos, fp.algo_kwargs, fp.seed)
    assert list(description) == ["config_unavailable"]
    assert re.search(message, description["config_unavailable"]), description


def test_the_analysis_commands_say_in_one_line_what_to_do_with_a_run_they_cannot_rebuild(tmp_path, capsys):
    api_run(tmp_path / "lambda", lambda: hide_and_seek()).learn()
    assert main(["plot", str(tmp_path / "lambda")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert "was made from Python with settings a config cannot describe" in err
    assert "define the game's class or factory at the top of a module of its own" in err


def test_a_tournament_of_a_game_without_outcomes_says_it_ranks_by_return(tmp_path):
    runs = []
    for name in ("a", "b"):
        api_run(tmp_path / name, seed=0 if name == "a" else 1).learn()
        runs.append(load_run(tmp_path / name))
    rows = tournament(runs, n_games=3, n_resamples=20)
    assert [row["decided_by_return"] for row in rows] == [3, 3]
    assert tournament_markdown(rows).startswith("Ranked by return: 6 of 6 games reported no info['outcome']")
