"""Fictitious-play experiments from YAML: config checks, `sb3-difffp fp` end to end and resumed, tournaments, scores, plots."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import TINY_CONFIG
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import LinearSchedule

from sb3_difffp.cli import main
from sb3_difffp.experiments import (
    ConfigError,
    load_config,
    load_run,
    load_runs,
    run_experiment,
    score_runs,
    tournament,
    tournament_markdown,
)
from sb3_difffp.experiments.config import preprocess_hyperparams
from sb3_difffp.experiments.running import learner_kwargs
from sb3_difffp.experiments.runs import split_run_spec

TINY = dict(TINY_CONFIG, n_iterations=2)


def write(path: Path, config: dict) -> Path:
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.fixture(scope="module")
def mpe_runs(tmp_path_factory):
    """Two one-iteration runs on MPE-adversary with different learners: the tournament's players."""
    root = tmp_path_factory.mktemp("mpe")
    runs = []
    for algo in ("td3", "sac"):
        config = dict(TINY, game="mpe_adversary", algo=algo, n_iterations=1, br_timesteps=40, eval_episodes=2)
        run_experiment(config, root / algo)
        runs.append(root / algo)
    return runs


def test_fp_command_runs_and_resumes(tmp_path, capsys):
    config = write(tmp_path / "tiny.yml", TINY)
    out = tmp_path / "results"
    assert main(["fp", str(config), "--out", str(out), "--no-progress-bar"]) == 0
    history = json.loads((out / "seed0" / "history.json").read_text())
    assert [record["iteration"] for record in history] == [1, 2]
    assert "exact NashConv" in capsys.readouterr().out
    assert load_config(out / "config.yml").as_dict() == load_config(config).as_dict()

    # Started again with more iterations, it goes on from iteration 2, the first two records unchanged.
    write(config, dict(TINY, n_iterations=3))
    assert main(["fp", str(config), "--out", str(out), "--no-progress-bar", "--verbose", "0"]) == 0
    resumed = json.loads((out / "seed0" / "history.json").read_text())
    assert len(resumed) == 3 and resumed[:2] == history

    # Another config on the same folder is refused before any training.
    write(config, dict(TINY, br_timesteps=60))
    assert main(["fp", str(config), "--out", str(out)]) == 2
    assert "br_timesteps" in capsys.readouterr().err
    assert len(json.loads((out / "seed0" / "history.json").read_text())) == 3


def test_config_defaults_and_per_player_learners():
    config = load_config(
        dict(
            TINY,
            game="mpe_adversary",
            env_kwargs={"max_cycles": 10},
            algo={"ego": "diffusion_ql", "adversary": "sac"},
            hyperparams={"ego": {"n_diffusion_steps": 3}, "adversary": {"noise_type": "normal", "noise_std": 0.2}},
        )
    )
    assert config.weighting == "fictitious" and config.n_envs == 1 and config.warm_start is False
    assert config.env_fn()().max_cycles == 10
    algos, kwargs = learner_kwargs(config)
    assert {agent: cls.__name__ for agent, cls in algos.items()} == {"ego": "DiffusionQL", "adversary": "SAC"}
    assert kwargs["ego"] == {"n_diffusion_steps": 3}
    noise = kwargs["adversary"]["action_noise"]
    assert isinstance(noise, NormalActionNoise) and noise._sigma.shape == (2,) and np.all(noise._sigma == 0.2)


def test_rl_zoo_style_hyperparams():
    kwargs = preprocess_hyperparams(
        {
            "policy_kwargs": "dict(net_arch=[64, 64], activation_fn=nn.ReLU)",
            "learning_rate": "lin_0.001",
            "train_freq": [1, "step"],
            "n_timesteps": 1000,
            "policy": "MlpPolicy",
        },
        "sac",
        "test",
    )
    from torch import nn

    assert kwargs["policy_kwargs"] == {"net_arch": [64, 64], "activation_fn": nn.ReLU}
    assert isinstance(kwargs["learning_rate"], LinearSchedule) and kwargs["learning_rate"](1.0) == pytest.approx(0.001)
    assert kwargs["train_freq"] == (1, "step")
    assert "n_timesteps" not in kwargs and "policy" not in kwargs


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"gamee": "x"}, r"unknown key\(s\) \['gamee'\]: allowed keys are"),
        ({"game": "chess"}, "'game' is 'chess': choose one of hide_and_seek, saddle, sum_game_2d, .*racing"),
        ({"algo": "ppo"}, "unknown algo 'ppo': choose one of diffusion_ql, qsm, sac, td3"),
        ({"algo": "stable_baselines3:PPO"}, "algo 'stable_baselines3:PPO' is not a registered learner"),
        ({"algo": {"player_0": "sac"}}, r"per player must name exactly the game's players \['player_0', 'player_1'\]"),
        ({"weighting": "uniform"}, "'weighting' is 'uniform': choose one of fictitious, linear, self_play, nash"),
        ({"update": "both"}, "'update' is 'both': choose one of simultaneous, alternating"),
        ({"opponent_sampling": "agent"}, "'opponent_sampling' is 'agent': choose one of episode, step"),
        ({"random_prefill": -5}, "'random_prefill' must be an integer >= 0"),
        ({"evaluation": "exact"}, "'evaluation' is 'exact': choose one of payoffs, episodes"),
        ({"n_iterations": -1}, "'n_iterations' must be an integer >= 0 and <= 10000, got -1"),
        ({"br_timesteps": 1.5}, "'br_timesteps' must be an integer >= 1"),
        ({"seeds": [0, 0]}, "'seeds' must be a list of distinct integers >= 0"),
        ({"warm_start": "yes"}, "'warm_start' must be true or false"),
        ({"env_kwargs": {"grid_size": 1}}, "'env_kwargs' are not accepted by game 'hide_and_seek'"),
        ({"hyperparams": {"policy_kwargs": "dict(net_arch="}}, "policy_kwargs .* cannot be read"),
        ({"hyperparams": {"normalize": True}}, r"\['normalize'\] not supported in fictitious play"),
        ({"hyperparams": {"learning_rate": "exp_0.1"}}, "give a number or 'lin_<initial value>'"),
        ({"hyperparams": {"noise_type": "pink"}}, "noise_type 'pink': choose 'normal' or 'ornstein-uhlenbeck'"),
    ],
)
def test_bad_configs_fail_before_training(tmp_path, change, match):
    config = dict(TINY, **change)
    with pytest.raises(ConfigError, match=match):
        load_config(config)
    with pytest.raises(ConfigError, match=match):
        run_experiment(config, tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_bad_config_files(tmp_path):
    with pytest.raises(ConfigError, match="No config file at"):
        load_config(tmp_path / "missing.yml")
    (tmp_path / "broken.yml").write_text("game: [unclosed")
    with pytest.raises(ConfigError, match=r"broken\.yml is not valid YAML"):
        load_config(tmp_path / "broken.yml")
    write(tmp_path / "short.yml", {"game": "saddle"})
    with pytest.raises(ConfigError, match=r"short\.yml: missing key\(s\) \['algo', 'n_iterations', 'br_timesteps'\]"):
        load_config(tmp_path / "short.yml")


@pytest.mark.slow
def test_tournament_counts_add_up_in_both_roles(mpe_runs, tmp_path, capsys):
    runs = [load_run(path) for path in mpe_runs]
    rows = tournament(runs, n_games=6, seed=1)
    assert [(row["first"], row["second"]) for row in rows] == [("td3", "sac"), ("sac", "td3")]
    for row in rows:
        assert row["first_wins"] + row["second_wins"] + row["draws"] == row["games"] == 6
        assert len(row["records"]) == 6 and row["first_win_rate_low"] <= row["first_wins"] / 6 <= row["first_win_rate_high"]
        # The mean returns are the games' own, and MPE-adversary's rewards are zero-sum.
        assert row["first_return"] == pytest.approx(np.mean([record[3] for record in row["records"]]))
        assert row["first_return"] == pytest.approx(-row["second_return"], abs=1e-9)
    assert tournament(runs, n_games=6, seed=1) == rows  # same seed, same games
    assert tournament_markdown(rows).splitlines()[0] == (
        "| ego | adversary | games | ego wins | adversary wins | draws | mean returns (ego / adversary) |"
    )

    assert main(["tournament", *map(str, mpe_runs), "--games", "4", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "tournament.md").read_text()
    # Two pairings, then each run's wins per role over its opponents.
    assert table in capsys.readouterr().out and len(table.splitlines()) == 4 + 1 + 4
    assert "| td3 | " in table.splitlines()[-2] and "wins as ego, over its opponents" in table
    csv_lines = (tmp_path / "tournament.csv").read_text().splitlines()
    assert csv_lines[0].startswith("first,second,") and "records" not in csv_lines[0] and len(csv_lines) == 3
    games = (tmp_path / "games.csv").read_text().splitlines()
    assert games[0] == "first,second,first_seed,second_seed,outcome,first_return,second_return" and len(games) == 1 + 2 * 4

    # These runs' members are stochastic: --members deterministic plays what tournament(deterministic=True) plays,
    # other games than the runs' own mode. An unknown mode is refused by name.
    assert main(["tournament", *map(str, mpe_runs), "--games", "4", "--members", "deterministic", "--out", str(tmp_path)]) == 0
    greedy = tournament(runs, n_games=4, deterministic=True)
    assert (tmp_path / "tournament.md").read_text().startswith(tournament_markdown(greedy))
    assert greedy[0]["first_return"] != tournament(runs, n_games=4)[0]["first_return"]
    with pytest.raises(SystemExit):
        main(["tournament", *map(str, mpe_runs), "--members", "greedy"])
    assert "argument --members: invalid choice: 'greedy'" in capsys.readouterr().err


def test_tournament_on_a_variant_of_the_game(mpe_runs, capsys):
    runs = [load_run(path) for path in mpe_runs]
    # A goal as wide as the field and a capture radius of nothing: ego wins every game at its first step.
    variant = {"goal_radius": 10.0, "capture_radius": 1e-6}
    assert [row["first_wins"] for row in tournament(runs, n_games=4, env_kwargs=variant)] == [4, 4]
    assert [row["first_wins"] for row in tournament(runs, n_games=4)] != [4, 4]
    with pytest.raises(ValueError, match=r"change ego's observation shape from \(20,\)"):
        tournament(runs, n_games=1, env_kwargs={"N": 3})
    with pytest.raises(ValueError, match="do not fit the 'mpe_adversary' game"):
        tournament(runs, n_games=1, env_kwargs={"wheels": 4})

    args = ["tournament", *map(str, mpe_runs), "--games", "2"]
    assert main([*args, "--env-kwargs", "goal_radius:10", "capture_radius:0.000001"]) == 0
    assert "| td3 | sac | 2 | 100 % [100, 100] | 0 % [0, 0] | 0 % |" in capsys.readouterr().out
    assert main([*args, "--env-kwargs", "N:3"]) == 2
    assert "observation shape" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*args, "--env-kwargs", "goal_radius"])
    assert "expected KEY:VALUE" in capsys.readouterr().err


def test_tournament_refuses_different_games_and_one_run(mpe_runs, tmp_path):
    run_experiment(dict(TINY, n_iterations=1), tmp_path / "one_shot")
    with pytest.raises(ValueError, match="same game"):
        tournament([load_run(mpe_runs[0]), load_run(tmp_path / "one_shot")])
    with pytest.raises(ValueError, match="at least two runs"):
        tournament([load_run(mpe_runs[0])])
    assert main(["tournament", str(tmp_path / "nothing"), str(mpe_runs[0])]) == 2


def test_runs_of_one_name_are_refused_unless_named(mpe_runs, tmp_path, capsys):
    # Two studies' runs of one learner share a folder name: here SAC's run copied into a folder named td3.
    twin = tmp_path / "second_study" / "td3"
    shutil.copytree(mpe_runs[1], twin)
    with pytest.raises(ValueError, match=r"Two runs are named 'td3' \(.*second_study.*\): give each its own name"):
        tournament([load_run(mpe_runs[0]), load_run(twin)], n_games=2)
    with pytest.raises(ValueError, match="Two runs are named 'td3'"):
        score_runs([load_run(mpe_runs[0]), load_run(twin)], "td3")
    assert main(["tournament", str(mpe_runs[0]), str(twin), "--games", "2"]) == 2
    assert "Two runs are named 'td3'" in capsys.readouterr().err

    # NAME=PATH names a run; the games are those of the same two runs under their own names.
    out = tmp_path / "named"
    assert main(["tournament", str(mpe_runs[0]), f"sac_copy={twin}", "--games", "2", "--out", str(out)]) == 0
    own = tournament([load_run(mpe_runs[0]), load_run(mpe_runs[1])], n_games=2)
    with open(out / "tournament.csv") as file:
        named = list(csv.DictReader(file))
    assert [(row["first"], row["second"]) for row in named] == [("td3", "sac_copy"), ("sac_copy", "td3")]
    assert [float(row["first_return"]) for row in named] == pytest.approx([row["first_return"] for row in own])
    assert [run.name for run in load_runs([f"a={mpe_runs[0]}", str(mpe_runs[1])])] == ["a", "sac"]
    # A path that exists is a path, though it holds a "=".
    odd = tmp_path / "x=y"
    shutil.copytree(mpe_runs[1], odd)
    assert split_run_spec(str(odd)) == (None, str(odd)) and load_runs([str(odd)])[0].name == "x=y"
    assert split_run_spec("=folder") == (None, "=folder")


@pytest.mark.slow
def test_exploitability_of_runs_on_one_scale(mpe_runs, tmp_path, capsys):
    runs = [load_run(path) for path in mpe_runs]
    hyperparams = {"learning_starts": 10, "batch_size": 16, "policy_kwargs": "dict(net_arch=[16])"}
    rows = score_runs(runs, "td3", hyperparams, timesteps=40, n_best_responses=[0, 1])
    assert [(row["run"], row["seed"], row["n_best_responses"]) for row in rows] == [
        ("td3", 0, 0),
        ("td3", 0, 1),
        ("sac", 0, 0),
        ("sac", 0, 1),
    ]
    # Both runs start from the same uniform profile (same seed): one scoring learner gives it the same score,
    # though the runs' own learners differ.
    assert rows[0]["exploitability"] == rows[2]["exploitability"]
    assert rows[1]["exploitability"] != rows[3]["exploitability"]
    # The profile after 0 iterations is the one the run's iteration 1 evaluated: the same returns.
    history = json.loads((mpe_runs[0] / "seed0" / "history.json").read_text())
    assert rows[0]["ego/average_return"] == history[0]["ego/average_return"]
    with pytest.raises(ConfigError, match="unknown algo 'ppo'"):
        score_runs(runs, "ppo")

    args = ["exploitability", *map(str, mpe_runs), "--learner", "td3", "--timesteps", "40"]
    args += ["--hyperparams", "learning_starts:10", "batch_size:16", "--out", str(tmp_path)]
    assert main(args) == 0
    table = (tmp_path / "exploitability.md").read_text()
    assert table in capsys.readouterr().out
    assert table.splitlines()[0] == "| run | after iteration | seeds | exploitability | ego | adversary |"
    assert [line.split(" | ")[:3] for line in table.splitlines()[2:]] == [["| td3", "1", "1"], ["| sac", "1", "1"]]
    assert (tmp_path / "exploitability.csv").read_text().startswith("run,seed,n_best_responses,")
    assert main([*args[:-2], "--iterations", "2"]) == 2
    assert "n_best_responses must be an integer from 0 to 1" in capsys.readouterr().err


def test_plot_writes_pngs(mpe_runs, tmp_path):
    assert main(["plot", *map(str, mpe_runs), "--out", str(tmp_path)]) == 0
    for name in ("exploitability.png", "returns.png"):
        data = (tmp_path / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 5000


@pytest.mark.slow
def test_racing_trajectories(tmp_path, monkeypatch):
    config = dict(TINY, game="racing", env_kwargs={"max_steps": 15}, n_iterations=2, br_timesteps=30, eval_episodes=2)
    run_experiment(config, tmp_path / "race")
    run = load_run(tmp_path / "race")
    from sb3_difffp.experiments.plots import trajectory

    first, again = trajectory(run, 1, seed=3), trajectory(run, 1, seed=3)
    for agent in ("attacker", "defender"):
        assert first[agent].shape[1] == 2 and 2 <= len(first[agent]) <= 16
        np.testing.assert_array_equal(first[agent], again[agent])  # same seed, same race
    # A run of pure members races them as they played in the run: their deterministic actions.
    run_experiment(dict(config, n_iterations=1, deterministic_members=True), tmp_path / "pure")
    from sb3_difffp.fictitious_play.mixture import MixturePolicy

    modes = []
    original = MixturePolicy.predict

    def recording(self, *args, deterministic=False, **kwargs):
        modes.append(deterministic)
        return original(self, *args, deterministic=deterministic, **kwargs)

    monkeypatch.setattr(MixturePolicy, "predict", recording)
    trajectory(load_run(tmp_path / "pure"), 1, seed=3)
    trajectory(run, 1, seed=3)
    monkeypatch.undo()
    assert modes and modes[0] is True and modes[-1] is False and set(modes) == {True, False}
    assert main(["plot", str(tmp_path / "race"), "--trajectories", "0", "2", "--out", str(tmp_path / "png")]) == 0
    assert (tmp_path / "png" / "trajectories_race.png").read_bytes().startswith(b"\x89PNG")
    with pytest.raises(ValueError, match="no positions"):
        trajectory(_one_shot_run(tmp_path), 1)


def _one_shot_run(tmp_path: Path):
    run_experiment(dict(TINY, n_iterations=1), tmp_path / "one_shot")
    return load_run(tmp_path / "one_shot")


CONFIG_DIR = Path(__file__).resolve().parents[1] / "zoo_configs" / "fp"


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.rglob("*.yml")), ids=lambda p: str(p.relative_to(CONFIG_DIR)))
def test_shipped_configs_load_and_build_their_learners(path, tmp_path):
    from sb3_difffp.experiments.running import fictitious_play

    config = load_config(path)
    # Every check of a start, each learner built once on its policy's spaces, and nothing written.
    fp = fictitious_play(config, tmp_path / "run", config.seeds[0], _init_run_folder=False)
    assert not (tmp_path / "run").exists() and set(fp.algos) == set(fp.agents)


def test_configs_are_shipped():
    assert {p.name for p in CONFIG_DIR.glob("*.yml")} >= {"hide_and_seek.yml", "mpe_adversary_diffusion_ql.yml"}


def test_seeds_outside_the_config_are_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"seeds \[7\] are not among the config's seeds \[0\]"):
        run_experiment(TINY, tmp_path / "out", seeds=[0, 7])
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------------------------
# policy_kwargs strings are read as data, never evaluated


def _zoo_policy_kwargs_strings() -> list[str]:
    """Every policy_kwargs string of the shipped zoo files and fp configs, and of rl-zoo3's own files if installed."""
    root = Path(__file__).resolve().parents[1] / "zoo_configs"
    files = sorted(root.glob("*.yml")) + sorted(root.glob("fp/**/*.yml"))
    try:
        import rl_zoo3

        files += sorted((Path(rl_zoo3.__file__).parent / "hyperparams").glob("*.yml"))
    except ImportError:  # pragma: no cover - rl-zoo3 is a test dependency
        pass
    found = set()
    for path in files:
        data = yaml.safe_load(path.read_text()) or {}
        entries = [data.get("hyperparams", {})] if "game" in data else list(data.values())
        for entry in entries:
            if isinstance(entry, dict) and isinstance(entry.get("policy_kwargs"), str):
                found.add(entry["policy_kwargs"])
    return sorted(found)


POLICY_KWARGS_IN_USE = [
    *_zoo_policy_kwargs_strings(),
    "dict(net_arch=[16])",  # the tests and notebooks
    "dict(net_arch=[64, 64], activation_fn=nn.ReLU)",
    "dict(net_arch=[32, 32], activation_fn=th.nn.Mish, optimizer_class=th.optim.AdamW, optimizer_kwargs=dict(eps=1e-5))",
    "{'net_arch': (64, 64), 'activation_fn': nn.Tanh, 'log_std_init': -2.5, 'ortho_init': False, 'x': None}",
]


@pytest.mark.parametrize("text", [t for t in POLICY_KWARGS_IN_USE if "RMSpropTFLike" not in t])
def test_policy_kwargs_in_use_read_as_before(text):
    """Each string reads to what Python's evaluation of it gives (as rl-zoo3 reads them), with no evaluation."""
    import torch as th
    from torch import nn

    from sb3_difffp.experiments.config import parse_policy_kwargs

    expected = eval(text, {"__builtins__": {}, "dict": dict, "nn": nn, "th": th})  # trusted strings of this test
    assert parse_policy_kwargs(text, "test") == expected
    assert preprocess_hyperparams({"policy_kwargs": text}, "sac", "test")["policy_kwargs"] == expected


MALICIOUS = [
    "().__class__.__base__.__subclasses__()",
    "__import__('os').system('touch {marker}')",
    "dict(net_arch=__import__('os').system('touch {marker}'))",
    "[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == 'Popen'][0](['touch', '{marker}'])",
    "(lambda: __import__('os').system('touch {marker}'))()",
    "lambda: 0",
    "nn.ReLU.__init__.__globals__",
    "th.optim.Adam.__init__.__globals__['__builtins__']",
    "th.load('{marker}')",
    "nn.Module",
    "open('{marker}', 'w')",
    "eval('1')",
    "dict(**{{'a': 1}})",
    "dict([('a', 1)])",
    "{{**dict(a=1)}}",
    "dict(net_arch=[64] * 2)",
    "-nn.ReLU",
    "{{1, 2}}",
    "x",
]


@pytest.mark.parametrize("template", MALICIOUS)
def test_policy_kwargs_other_than_data_refused(tmp_path, template, monkeypatch):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "marker"
    text = template.format(marker=marker)
    path = write(tmp_path / "evil.yml", dict(TINY, hyperparams={"policy_kwargs": text}))
    with pytest.raises(ConfigError) as error:
        load_config(path)
    message = str(error.value)
    assert message.startswith(f"{path}: hyperparams: policy_kwargs {text!r}")
    assert "is not allowed" in message and "it may hold numbers, strings" in message and "nn.ReLU" in message
    assert not marker.exists()


def test_results_folder_with_a_malicious_config_is_refused_by_every_reader(mpe_runs, tmp_path, capsys, monkeypatch):
    import shutil

    monkeypatch.chdir(tmp_path)
    shared = tmp_path / "shared"
    shutil.copytree(mpe_runs[0], shared)
    config = yaml.safe_load((shared / "config.yml").read_text())
    config["hyperparams"]["policy_kwargs"] = "__import__('os').system('touch marker')"
    (shared / "config.yml").write_text(yaml.safe_dump(config))
    for argv in (["plot", str(shared)], ["tournament", str(shared), str(mpe_runs[1])], ["exploitability", str(shared)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"sb3-difffp {argv[0]}: {shared / 'config.yml'}: hyperparams: policy_kwargs")
        assert len(err.splitlines()) == 1
    assert not (tmp_path / "marker").exists()


# ------------------------------------------------------------------------------------------------------------------
# hyperparameters are checked before anything is written


@pytest.mark.parametrize(
    ("algo", "hyperparams", "match"),
    [
        ("td3", {"learnin_starts": 20}, "'learnin_starts' is not a hyperparameter of TD3: did you mean 'learning_starts'?"),
        ("diffusion_ql", {"n_diffusion_step": 3}, "'n_diffusion_step' is not a hyperparameter of DiffusionQL: did you mean"),
        ("qsm", {"zzz": 1}, "'zzz' is not a hyperparameter of QSM: it takes action_noise, batch_size"),
        ("sac", {"batch_size": "32"}, "hyperparams: batch_size must be an integer >= 1, got '32'"),
        ("td3", {"learning_rate": -0.001}, "hyperparams: learning_rate must be a number > 0 or a schedule, got -0.001"),
        ("diffusion_ql", {"gamma": 2}, r"gamma must be a number in \[0, 1\], got 2"),
        ("diffusion_ql", {"tau": -0.1}, r"tau must be a number in \[0, 1\], got -0.1"),
        ("qsm", {"train_freq": [1, "stp"]}, r"train_freq must be .*, got \(1, 'stp'\)"),
        ("sac", {"learning_rate": "lin_x"}, "learning_rate 'lin_x': give a number or 'lin_<initial value>'"),
        ("sac", {"noise_type": "normal", "noise_std": "big"}, "noise_std must be a number >= 0, got 'big'"),
    ],
)
def test_hyperparams_checked_against_the_learner(tmp_path, algo, hyperparams, match):
    config = dict(TINY, algo=algo, hyperparams=hyperparams)
    with pytest.raises(ConfigError, match=match):
        load_config(config)
    with pytest.raises(ConfigError, match=match):
        run_experiment(config, tmp_path / "never")
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize(
    ("algo", "hyperparams", "match"),
    [
        ("qsm", {"q_score_scale": "3"}, r"hyperparams of 'player_0' are refused by QSM: q_score_scale \(M_q\) must be > 0"),
        ("diffusion_ql", {"n_diffusion_steps": 0}, "refused by DiffusionQL: n_diffusion_steps must be an integer >= 1"),
        ("sac", {"policy_kwargs": "dict(net_arch=[16], foo=1)"}, "refused by SAC: .*unexpected keyword argument 'foo'"),
        ("diffusion_ql", {"policy_kwargs": {"sample_clip": "x_0"}}, "refused by DiffusionQL: .*sample_clip"),
    ],
)
def test_learners_built_before_anything_is_written(tmp_path, capsys, algo, hyperparams, match):
    """Values of a right name but a wrong type or range: the learner built on the game's spaces refuses them."""
    config = write(tmp_path / "bad.yml", dict(TINY, algo=algo, hyperparams=hyperparams))
    load_config(config)  # the names are right
    with pytest.raises(ConfigError, match=match):
        run_experiment(config, tmp_path / "never")
    assert not (tmp_path / "never").exists()
    assert main(["fp", str(config), "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sb3-difffp fp: {config}: hyperparams of 'player_0' are refused by") and len(err.splitlines()) == 1
    assert not (tmp_path / "never").exists()


def test_learner_outside_the_installed_packages_needs_trust_code(tmp_path, capsys, monkeypatch):
    # A config (say, in a results folder from someone else) naming a module beside it: never imported by default.
    (tmp_path / "their_learners.py").write_text(
        "import pathlib\nfrom stable_baselines3 import SAC\npathlib.Path(__file__).with_name('imported').touch()\n"
        "class TheirSAC(SAC):\n    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    config = write(tmp_path / "theirs.yml", dict(TINY, algo="their_learners:TheirSAC", n_iterations=1, br_timesteps=50))
    with pytest.raises(ConfigError, match=r"'their_learners:TheirSAC' is not a registered learner .*--trust-code"):
        load_config(config)
    assert main(["fp", str(config), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "--trust-code" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "imported").exists() and not (tmp_path / "run").exists()
    assert main(["fp", str(config), "--out", str(tmp_path / "run"), "--trust-code", "--verbose", "0"]) == 0
    assert (tmp_path / "imported").exists()
    # Reading the results folder is refused the same way, and allowed with the flag.
    with pytest.raises(ConfigError, match="--trust-code"):
        load_run(tmp_path / "run")
    assert load_run(tmp_path / "run", trust_code=True).config.algo == "their_learners:TheirSAC"
    assert main(["plot", str(tmp_path / "run")]) == 2


def test_a_configs_opponent_sampling_and_prefill_reach_the_run(tmp_path):
    config = write(tmp_path / "tiny.yml", dict(TINY, n_iterations=1, opponent_sampling="step", random_prefill=20))
    assert load_config(config).opponent_sampling == "step" and load_config(dict(TINY)).opponent_sampling == "episode"
    assert main(["fp", str(config), "--out", str(tmp_path / "run"), "--verbose", "0", "--no-progress-bar"]) == 0
    fingerprint = json.loads((tmp_path / "run" / "seed0" / "run.json").read_text())["fingerprint"]
    assert (fingerprint["opponent_sampling"], fingerprint["random_prefill"]) == ("step", 20)


def test_fp_update_option_overrides_the_config(tmp_path):
    config = write(tmp_path / "tiny.yml", dict(TINY, n_iterations=1))
    assert main(["fp", str(config), "--out", str(tmp_path / "run"), "--update", "alternating", "--verbose", "0"]) == 0
    assert yaml.safe_load((tmp_path / "run" / "config.yml").read_text())["update"] == "alternating"
    assert json.loads((tmp_path / "run" / "seed0" / "run.json").read_text())["fingerprint"]["update"] == "alternating"
    # The same folder with the config's own order is another run.
    assert main(["fp", str(config), "--out", str(tmp_path / "run"), "--verbose", "0"]) == 2


def test_fp_weighting_option_overrides_the_config(tmp_path):
    config = write(tmp_path / "tiny.yml", dict(TINY, n_iterations=1))
    assert main(["fp", str(config), "--out", str(tmp_path / "run"), "--weighting", "nash", "--verbose", "0"]) == 0
    assert yaml.safe_load((tmp_path / "run" / "config.yml").read_text())["weighting"] == "nash"
    manifest = json.loads((tmp_path / "run" / "seed0" / "pools" / "player_0" / "manifest.json").read_text())
    assert manifest["weighting"] == "nash" and (tmp_path / "run" / "seed0" / "payoffs.json").is_file()
    # The option takes the registry's rules only: an unknown one is refused by the parser before anything is written.
    with pytest.raises(SystemExit) as refused:
        main(["fp", str(config), "--out", str(tmp_path / "other"), "--weighting", "uniform", "--verbose", "0"])
    assert refused.value.code == 2 and not (tmp_path / "other").exists()


def test_check_of_the_learners_leaves_the_random_streams_alone(tmp_path):
    import random

    import torch as th

    from sb3_difffp.experiments.running import fictitious_play

    config = load_config(dict(TINY, algo="diffusion_ql"))
    random.seed(1), np.random.seed(1), th.manual_seed(1)
    expected = random.random(), np.random.rand(), th.rand(1).item()
    random.seed(1), np.random.seed(1), th.manual_seed(1)
    fictitious_play(config, tmp_path / "run", seed=0)  # builds each learner once before it opens the folder
    assert (random.random(), np.random.rand(), th.rand(1).item()) == expected


def test_fixed_config_runs_where_the_typo_was_refused(tmp_path, capsys):
    path = write(tmp_path / "typo.yml", dict(TINY, n_iterations=1, hyperparams={"learnin_starts": 20}))
    out = tmp_path / "results"
    assert main(["fp", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    expected = f"{path}: hyperparams: 'learnin_starts' is not a hyperparameter of TD3: did you mean 'learning_starts'?"
    assert err == f"sb3-difffp fp: {expected}\n"
    assert not (out / "config.yml").exists()
    write(path, dict(TINY, n_iterations=1))
    assert main(["fp", str(path), "--out", str(out), "--no-progress-bar", "--verbose", "0"]) == 0


class FakeRun:
    """What the plots read of a run: its name, its game, and the histories of its seeds."""

    def __init__(self, name: str, seeds: list[list[dict]]):
        from sb3_difffp.envs import hide_and_seek

        self.name = name
        self.config = type("Config", (), {"env_fn": staticmethod(lambda: hide_and_seek)})()
        self._histories = seeds

    def histories(self) -> list[list[dict]]:
        return self._histories


def history(offset: float) -> list[dict]:
    records = []
    for k in range(3):
        record = {"iteration": k + 1, "exploitability": 0.5 / (k + 1) + offset}
        for agent in ("player_0", "player_1"):
            record[f"{agent}/average_return"] = -0.969 + 0.1 * k + offset
            record[f"{agent}/best_response_return"] = 0.5 + offset
        records.append(record)
    return records


def figure_texts(figure) -> list[str]:
    return [text.get_text() for text in figure.findobj(lambda artist: hasattr(artist, "get_text")) if text.get_text()]


def test_plots_say_what_they_show():
    pytest.importorskip("matplotlib")
    from matplotlib.collections import PolyCollection

    from sb3_difffp.experiments.plots import exploitability_figure, normalised_returns_figure, seeds_label

    assert seeds_label(1) == "1 seed" and seeds_label(3) == "3 seeds, mean ± s.e."
    runs = [FakeRun("one", [history(0.0)]), FakeRun("three", [history(0.0), history(0.01), history(0.02)])]
    for make in (exploitability_figure, normalised_returns_figure):
        figure = make(runs)
        texts = figure_texts(figure)
        for axis in figure.axes:
            legend = [text.get_text() for text in axis.get_legend().get_texts()]
            assert legend == ["one (1 seed)", "three (3 seeds, mean ± s.e.)"], legend
            # A band for the run of three seeds only.
            assert len([c for c in axis.collections if isinstance(c, PolyCollection)]) == 1
            assert "mean ± s.e." not in axis.get_title()
        assert not any("1 seeds" in text or "- -" in text for text in texts), texts
    labels = [axis.get_ylabel() for axis in normalised_returns_figure(runs).axes]
    # The lowest return seen is -0.969 (both runs' first average return); the highest 0.52 (a best response).
    assert labels == ["normalised return\n(0 = lowest seen, -0.969; 1 = highest, 0.52)"] * 2, labels
    single = exploitability_figure([runs[0]])
    assert not [c for c in single.axes[0].collections if isinstance(c, PolyCollection)]
