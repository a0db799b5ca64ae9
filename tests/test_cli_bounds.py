"""
The command's edges: a run stopped by Ctrl-C or SIGTERM says how to resume it and resumes; every integer option has a
stated range; a config's n_iterations is bounded; plot refuses a history it cannot draw; the rl-zoo3 route reads
policy_kwargs strings as data.
"""

import argparse
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from conftest import TINY_CONFIG as TINY

from sb3_difffp.cli import build_parser, main
from sb3_difffp.cli.arguments import MAX_GAMES, MAX_SEED, MAX_THREADS, MAX_TIMESTEPS
from sb3_difffp.common.validation import MAX_ITERATIONS
from sb3_difffp.fictitious_play.settings import FPSettings


def write_config(path: Path, config: dict) -> Path:
    path.write_text(yaml.safe_dump(config))
    return path


def one_line(capsys, prefix: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith(prefix) and err.endswith("\n") and len(err.splitlines()) == 1, err
    return err.rstrip("\n")


# ------------------------------------------------------------------------------------------------------------------
# Ctrl-C and SIGTERM


def _default_sigint() -> None:
    # A child inherits an ignored SIGINT (a background job's), and Python then installs no KeyboardInterrupt handler.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_until(command: list[str], cwd: Path, stderr: Path, signum: int | None, after: str, timeout: float = 300) -> int:
    """
    Run ``command``; once its stdout has a line starting with ``after``, send it ``signum`` (None: let it finish).

    :return: its exit status
    """
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with stderr.open("w") as errors:
        process = subprocess.Popen(
            command, cwd=cwd, stdout=subprocess.PIPE, stderr=errors, text=True, env=environment, preexec_fn=_default_sigint
        )
        watchdog = threading.Timer(timeout, process.kill)
        watchdog.start()
        try:
            signalled = False
            for line in process.stdout:
                if signum is not None and not signalled and line.startswith(after):
                    process.send_signal(signum)
                    signalled = True
            process.wait()
        finally:
            watchdog.cancel()
    assert signum is None or signalled, f"no line starting with {after!r}"
    return process.returncode


@pytest.mark.slow
def test_ctrl_c_and_sigterm_stop_fp_in_one_line_and_it_resumes(tmp_path):
    config = write_config(tmp_path / "tiny.yml", dict(TINY, n_iterations=3, br_timesteps=300))
    out = tmp_path / "out"
    argv = ["fp", str(config), "--out", str(out), "--no-progress-bar"]
    command = [sys.executable, "-m", "sb3_difffp.cli", *argv]
    stderr = tmp_path / "stderr.txt"
    same = shlex.join(["sb3-difffp", *argv])

    # Stopped while the second iteration trains: one line, 130; then the same command, stopped during the third: 143.
    for signum, name, status, after in (
        (signal.SIGINT, "SIGINT", 130, "iteration 1:"),
        (signal.SIGTERM, "SIGTERM", 143, "iteration 2:"),
    ):
        assert run_until(command, tmp_path, stderr, signum, after) == status, stderr.read_text()[-3000:]
        assert stderr.read_text().splitlines() == [
            f"sb3-difffp fp: stopped by {name}; to resume it, run the same command: {same}"
        ]
        history = json.loads((out / "seed0" / "history.json").read_text())
        assert [record["iteration"] for record in history] == list(range(1, len(history) + 1))
        assert 1 <= len(history) < 3

    # The same command again finishes the run; nothing of the stopped writes is left.
    assert run_until(command, tmp_path, stderr, None, "") == 0, stderr.read_text()[-3000:]
    assert "Traceback" not in stderr.read_text()
    history = json.loads((out / "seed0" / "history.json").read_text())
    assert [record["iteration"] for record in history] == [1, 2, 3]
    assert not [path for path in out.rglob("*") if path.name.endswith(".tmp")]


VERB_ARGUMENTS = {
    "train": [],
    "fp": [],
    "sweep": ["sweep.yml"],
    "tournament": ["a", "b"],
    "exploitability": ["a"],
    "plot": ["a"],
}
VERB_FUNCTIONS = {
    "train": ("train", "_train"),
    "fp": ("fp", "_fp"),
    "sweep": ("fp", "_sweep"),
    "tournament": ("tournament", "_tournament"),
    "exploitability": ("exploitability", "_exploitability"),
    "plot": ("plot", "_plot"),
}


@pytest.mark.parametrize("verb", sorted(VERB_ARGUMENTS))
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_every_verb_stopped_by_a_signal_says_how_to_go_on(verb, name, monkeypatch, capsys):
    import importlib

    module, function = VERB_FUNCTIONS[verb]
    before = signal.getsignal(signal.SIGTERM)

    def stopped(args: argparse.Namespace) -> int:
        if name == "SIGINT":
            raise KeyboardInterrupt
        # Never kill the test process: the verb must have a handler installed by then.
        assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN, None)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)
        raise AssertionError("SIGTERM did not stop the verb")

    monkeypatch.setattr(importlib.import_module(f"sb3_difffp.cli.{module}"), function, stopped)
    argv = [verb, *VERB_ARGUMENTS[verb]]
    assert main(argv) == {"SIGINT": 130, "SIGTERM": 143}[name]
    again = "resume it" if verb in ("fp", "sweep", "exploitability") else "start it again"
    assert one_line(capsys, f"sb3-difffp {verb}: ") == (
        f"sb3-difffp {verb}: stopped by {name}; to {again}, run the same command: {shlex.join(['sb3-difffp', *argv])}"
    )
    assert signal.getsignal(signal.SIGTERM) == before


# ------------------------------------------------------------------------------------------------------------------
# integer options: a stated range, the option named


BOUNDED_OPTIONS = [
    ("train", "--timesteps", 1, MAX_TIMESTEPS),
    ("train", "--eval-episodes", 1, 10**6),
    ("train", "--seed", 0, MAX_SEED),
    ("train", "--threads", 1, MAX_THREADS),
    ("train", "--verbose", 0, 2),
    ("fp", "--seeds", 0, MAX_SEED),
    ("fp", "--threads", 1, MAX_THREADS),
    ("fp", "--verbose", 0, 2),
    ("sweep", "--threads", 1, MAX_THREADS),
    ("tournament", "--games", 1, MAX_GAMES),
    ("tournament", "--seed", 0, MAX_SEED),
    ("tournament", "--resamples", 1, 10**6),
    ("tournament", "--threads", 1, MAX_THREADS),
    ("exploitability", "--timesteps", 1, MAX_TIMESTEPS),
    ("exploitability", "--iterations", 0, MAX_ITERATIONS),
    ("exploitability", "--eval-episodes", 1, 10**6),
    ("exploitability", "--threads", 1, MAX_THREADS),
    ("plot", "--trajectories", 0, MAX_ITERATIONS),
    ("plot", "--seed", 0, MAX_SEED),
    # fp's option of each integer setting, with its setting's range
    *(
        ("fp", "--" + name.replace("_", "-"), *cli)
        for name, cli, _ in FPSettings.options()
        if isinstance(cli, tuple) and isinstance(cli[0], int)
    ),
]


def test_every_integer_option_is_bounded():
    parser = build_parser()
    (verbs,) = [action for action in parser._actions if isinstance(action, argparse._SubParsersAction)]
    listed = {(verb, option) for verb, option, _, _ in BOUNDED_OPTIONS}
    for verb, subparser in verbs.choices.items():
        for action in subparser._actions:
            assert action.type is not int, f"sb3-difffp {verb} {action.option_strings}: an int option with no range"
            if getattr(action.type, "__name__", "").startswith("integer from "):
                assert (verb, action.option_strings[0]) in listed, (verb, action.option_strings)


@pytest.mark.parametrize(("verb", "option", "low", "high"), BOUNDED_OPTIONS)
@pytest.mark.parametrize("where", ["above", "below", "huge", "negative"])
def test_an_integer_option_out_of_range_is_refused_naming_it(verb, option, low, high, where, capsys):
    value = {"above": high + 1, "below": low - 1, "huge": 99999999999999999999, "negative": -5}[where]
    with pytest.raises(SystemExit) as exit:
        main([verb, *VERB_ARGUMENTS[verb], option, str(value)])
    line = one_line(capsys, f"sb3-difffp {verb}: ")
    assert exit.value.code == 2
    assert line == f"sb3-difffp {verb}: {option} must be >= {low} and <= {high}, got {value} (see sb3-difffp {verb} --help)"


def test_an_integer_option_that_is_no_integer_is_refused_naming_it(capsys):
    for text in ("1.5", "9" * 5000, "many"):
        with pytest.raises(SystemExit):
            main(["tournament", "a", "b", "--games", text])
        line = one_line(capsys, "sb3-difffp tournament: ")
        assert line.startswith(f"sb3-difffp tournament: --games must be an integer >= 1 and <= {MAX_GAMES}, got ")
        assert len(line) < 400


@pytest.mark.parametrize("verb", ["train", "fp"])
@pytest.mark.parametrize("value", ["-5", "3"])
def test_verbose_is_one_of_sb3s_levels(verb, value, capsys):
    with pytest.raises(SystemExit):
        main([verb, "--verbose", value])
    assert f"--verbose must be >= 0 and <= 2, got {value}" in one_line(capsys, f"sb3-difffp {verb}: ")


def test_n_iterations_is_bounded(tmp_path, capsys):
    config = write_config(tmp_path / "long.yml", dict(TINY, n_iterations=10**9))
    assert main(["fp", str(config), "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys, "sb3-difffp fp: ")
    assert "'n_iterations'" in line and f"<= {MAX_ITERATIONS}" in line and str(10**9) in line and str(config) in line
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------------------------
# plot refuses a history it cannot draw


def test_plot_draws_a_finished_run(finished_run, tmp_path, capsys):
    assert main(["plot", str(finished_run), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "exploitability.png").is_file() and (tmp_path / "returns.png").is_file()


@pytest.mark.parametrize(
    ("key", "value", "entry"),
    [
        ("exploitability", float("nan"), "NaN"),
        ("exploitability", float("inf"), "inf"),
        ("player_0/average_return", float("-inf"), "-inf"),
        ("player_1/best_response_return", "0.5", "'0.5'"),
        ("iteration", 1.5, "1.5"),
        ("iteration", True, "True"),
    ],
)
def test_plot_refuses_a_history_it_cannot_draw(finished_run, tmp_path, key, value, entry, capsys):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    path = run / "seed0" / "history.json"
    history = json.loads(path.read_text())
    history[0][key] = value
    path.write_text(json.dumps(history))  # NaN and Infinity as Python's json writes and reads them
    assert main(["plot", str(run), "--out", str(tmp_path / "plots")]) == 2
    line = one_line(capsys, "sb3-difffp plot: ")
    assert str(path) in line and "record 1" in line and key in line and entry.lower() in line.lower(), line
    assert not (tmp_path / "plots").exists()


# ------------------------------------------------------------------------------------------------------------------
# the rl-zoo3 route reads policy_kwargs strings as data


def zoo_conf(path: Path, policy_kwargs: str) -> Path:
    entry = {"n_timesteps": 60, "policy": "MlpPolicy", "learning_starts": 10, "policy_kwargs": policy_kwargs}
    return write_config(path, {"Pendulum-v1": entry})


def zoo_train(conf: Path, logs: Path) -> int:
    from sb3_difffp.zoo.__main__ import main as zoo_main

    argv = ["train", "--algo", "diffusion_ql", "--env", "Pendulum-v1", "--conf-file", str(conf), "-f", str(logs)]
    return zoo_main([*argv, "--eval-freq", "-1", "--seed", "0", "--num-threads", "1"])


def test_zoo_refuses_a_policy_kwargs_string_that_would_run_code(tmp_path, monkeypatch, capsys):
    pytest.importorskip("rl_zoo3")
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "X"
    conf = zoo_conf(tmp_path / "conf.yml", f"dict(net_arch=__import__('os').system('touch {marker}'))")
    assert zoo_train(conf, tmp_path / "logs") == 2
    line = one_line(capsys, "python -m sb3_difffp.zoo train: ")
    assert str(conf) in line and "policy_kwargs" in line and "is not allowed" in line
    assert not marker.exists() and not (tmp_path / "logs").exists()
    assert sorted(path.name for path in tmp_path.iterdir()) == ["conf.yml"]


def test_zoo_reads_a_policy_kwargs_string_as_data(tmp_path, monkeypatch):
    pytest.importorskip("rl_zoo3")
    from sb3_difffp import DiffusionQL

    monkeypatch.chdir(tmp_path)
    assert zoo_train(zoo_conf(tmp_path / "conf.yml", "dict(net_arch=[64, 64])"), tmp_path / "logs") == 0
    model = DiffusionQL.load(tmp_path / "logs" / "diffusion_ql" / "Pendulum-v1_1" / "Pendulum-v1.zip")
    assert model.policy_kwargs["net_arch"] == [64, 64] and model.num_timesteps == 60


def test_zoo_reads_the_other_evaluated_strings_as_data():
    rl_zoo3 = pytest.importorskip("rl_zoo3")
    from stable_baselines3 import HerReplayBuffer

    from sb3_difffp import zoo
    from sb3_difffp.experiments.hyperparams import ConfigError

    data = zoo.read_as_data(
        {
            "normalize": "dict(norm_obs=True, norm_reward=False)",
            "monitor_kwargs": "{'info_keywords': ('is_success',)}",
            "replay_buffer_class": "HerReplayBuffer",
            "replay_buffer_kwargs": "dict(n_sampled_goal=4, goal_selection_strategy='future')",
            "learning_rate": "lin_0.001",
        },
        "conf.yml (Pendulum-v1)",
    )
    assert data["normalize"] == {"norm_obs": True, "norm_reward": False}
    assert data["monitor_kwargs"] == {"info_keywords": ("is_success",)}
    assert data["replay_buffer_class"] is HerReplayBuffer
    assert data["replay_buffer_kwargs"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    assert data["learning_rate"] == "lin_0.001"  # rl-zoo3's own schedules: not evaluated, left to it
    for key, text in [
        ("normalize", "__import__('os').getcwd()"),
        ("monitor_kwargs", "dict(x=open('f'))"),
        ("replay_buffer_kwargs", "[x for x in ()]"),
        ("replay_buffer_class", "os.system"),
    ]:
        with pytest.raises(ConfigError, match=rf"^conf\.yml \(Pendulum-v1\): {key} .* is not allowed"):
            zoo.read_as_data({key: text}, "conf.yml (Pendulum-v1)")
    # rl-zoo3's own files are part of its code: rl-zoo3 evaluates them as it always has.
    assert zoo.shipped_with_rl_zoo3(str(Path(rl_zoo3.__file__).parent / "hyperparams" / "a2c.yml"))
    assert not zoo.shipped_with_rl_zoo3(str(zoo.config_path("diffusion_ql")))
