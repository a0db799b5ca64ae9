import errno
import json
import os
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import TINY_CONFIG

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.cli import main


@pytest.mark.parametrize(("algo", "model_class"), [("diffusion_ql", DiffusionQL), ("qsm", QSM)])
def test_train_prints_return_and_saves(algo, model_class, tmp_path, capsys):
    path = tmp_path / "model.zip"
    code = main(["train", "--algo", algo, "--timesteps", "150", "--eval-episodes", "1", "--threads", "1", "--save", str(path)])
    assert code == 0
    out = capsys.readouterr().out
    assert f"{algo} on Pendulum-v1: 150 steps" in out
    assert "evaluation return" in out
    assert model_class.load(path).num_timesteps == 150


def test_train_shows_progress(monkeypatch, capsys):
    """SB3's progress bar where rich is installed, else a line every few seconds; nothing with --no-progress-bar."""
    from sb3_difffp.cli import progress

    seen = []
    learn = DiffusionQL.learn

    def spy(self, total_timesteps, callback=None, progress_bar=False, **kwargs):
        seen.append((progress_bar, callback))
        return learn(self, total_timesteps, callback=callback, progress_bar=progress_bar, **kwargs)

    monkeypatch.setattr(DiffusionQL, "learn", spy)
    monkeypatch.setattr(progress, "bar_shows", lambda: True)  # stderr a terminal
    argv = ["train", "--timesteps", "20", "--eval-episodes", "1"]
    assert main(argv) == 0
    assert seen[-1] == (True, None)
    assert capsys.readouterr().out.startswith("training diffusion_ql on Pendulum-v1 for 20 steps")

    monkeypatch.setattr(progress, "bar_shows", lambda: False)  # stderr a file: lines, not a bar of every redraw
    assert main(argv) == 0
    assert seen[-1][0] is False and isinstance(seen[-1][1], progress.ProgressLines)
    capsys.readouterr()
    monkeypatch.setattr(progress, "bar_shows", lambda: True)

    monkeypatch.setattr(progress, "progress_bar_available", lambda: False)
    monkeypatch.setattr(progress, "PROGRESS_SECONDS", 0.0)  # a line every step
    assert main(argv) == 0
    assert seen[-1][0] is False and isinstance(seen[-1][1], progress.ProgressLines)
    lines = capsys.readouterr().out.splitlines()
    assert "20/20 steps, " in "\n".join(lines) and "steps/s" in lines[2]

    assert main([*argv, "--no-progress-bar"]) == 0
    assert seen[-1] == (False, None)


def test_heartbeat_says_a_long_command_is_running(capsys):
    import time

    from sb3_difffp.cli.progress import Heartbeat

    with Heartbeat("sb3-difffp fp", interval=0.05):
        time.sleep(0.3)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) >= 2 and all(line.startswith("sb3-difffp fp: running for ") for line in lines), lines
    time.sleep(0.1)
    assert not capsys.readouterr().err  # stopped with the block
    with Heartbeat("sb3-difffp fp", interval=0.05, enabled=False):  # fp --verbose 0
        time.sleep(0.2)
    assert not capsys.readouterr().err


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "train" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--timesteps", "0"], "--timesteps must be >= 1"),
        (["train", "--algo", "ppo"], "invalid choice: 'ppo'"),
        (["train", "--threads", "0"], "--threads must be >= 1"),
    ],
)
def test_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as exit:
        main(argv)
    err = capsys.readouterr().err
    assert exit.value.code == 2 and len(err.splitlines()) == 1 and message in err, err
    assert err.startswith("sb3-difffp train: ") and err.rstrip().endswith("(see sb3-difffp train --help)")


# ------------------------------------------------------------------------------------------------------------------
# every verb fails in one line on a broken or unreadable folder

# TINY (conftest.TINY_CONFIG) runs in about a second; finished_run, a finished run of it, and run_copy, a copy of that
# for a test to break, are conftest's fixtures.
TINY = TINY_CONFIG


def one_line(capsys, verb: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith(f"sb3-difffp {verb}: ") and err.endswith("\n") and len(err.splitlines()) == 1, err
    return err.removeprefix(f"sb3-difffp {verb}: ").rstrip("\n")


def write_config(path: Path, config: dict) -> Path:
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.mark.parametrize("key", ["exploitability", "seconds", "player_1/average_return_se"])
def test_history_record_without_an_entry(run_copy, capsys, key):
    """A record that lost an entry is refused on resume in one line naming the file and the entry, not a KeyError."""
    history = run_copy / "seed0" / "history.json"
    records = json.loads(history.read_text())
    del records[0][key]
    history.write_text(json.dumps(records))
    assert main(["fp", str(write_config(run_copy.parent / "tiny.yml", TINY)), "--out", str(run_copy)]) == 2
    assert one_line(capsys, "fp").startswith(f"{history} has no {key!r} in iteration 1: every record holds")


def test_truncated_history(run_copy, capsys):
    history = run_copy / "seed0" / "history.json"
    history.write_text(history.read_text()[:25])
    assert main(["plot", str(run_copy)]) == 2
    assert one_line(capsys, "plot").startswith(f"{history} is not valid JSON (")
    config = write_config(run_copy.parent / "tiny.yml", dict(TINY, n_iterations=2))
    assert main(["fp", str(config), "--out", str(run_copy)]) == 2
    assert one_line(capsys, "fp").startswith(f"{history} is not valid JSON (")
    with pytest.raises(ValueError, match="is not valid JSON"):
        main(["--debug", "plot", str(run_copy)])  # the whole traceback


def test_broken_run_file(run_copy, capsys):
    run_file = run_copy / "seed0" / "run.json"
    run_file.write_text('{"agents": ')
    config = write_config(run_copy.parent / "tiny.yml", dict(TINY, n_iterations=2))
    assert main(["fp", str(config), "--out", str(run_copy)]) == 2
    assert one_line(capsys, "fp").startswith(f"{run_file} is not valid JSON (")
    assert main(["exploitability", str(run_copy)]) == 2
    assert one_line(capsys, "exploitability").startswith(f"{run_file} is not valid JSON (")


def test_broken_manifest(run_copy, finished_run, capsys):
    manifest = run_copy / "seed0" / "pools" / "player_0" / "manifest.json"
    manifest.write_text(manifest.read_text()[:40])
    assert main(["tournament", f"copy={run_copy}", str(finished_run)]) == 2
    assert str(manifest) in one_line(capsys, "tournament")
    config = write_config(run_copy.parent / "tiny.yml", dict(TINY, n_iterations=2))
    assert main(["fp", str(config), "--out", str(run_copy)]) == 2
    assert str(manifest) in one_line(capsys, "fp")


def test_missing_and_unknown_folders(tmp_path, capsys):
    assert main(["fp", str(tmp_path / "missing.yml")]) == 2
    assert one_line(capsys, "fp") == f"No config file at {tmp_path / 'missing.yml'}."
    for verb in ("plot", "exploitability"):
        assert main([verb, str(tmp_path)]) == 2
        assert one_line(capsys, verb).startswith(f"{tmp_path} is not a results folder")
    (tmp_path / "config.yml").unlink(missing_ok=True)


def test_missing_config_of_a_results_folder(run_copy, capsys):
    (run_copy / "config.yml").unlink()
    assert main(["plot", str(run_copy)]) == 2
    assert one_line(capsys, "plot").startswith(f"{run_copy} is not a results folder: no config.yml")


def test_plot_of_a_run_with_no_finished_iteration(run_copy, capsys):
    (run_copy / "seed0" / "history.json").unlink()
    assert main(["plot", str(run_copy)]) == 2
    assert one_line(capsys, "plot").startswith("run: no finished iteration yet in ")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder(tmp_path, capsys):
    config = write_config(tmp_path / "tiny.yml", TINY)
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert main(["fp", str(config), "--out", str(folder)]) == 2
        assert one_line(capsys, "fp") == f"Permission denied: {folder / 'config.yml'}"
    finally:
        folder.chmod(0o755)


def test_unwritable_folder_names_the_file(tmp_path, capsys, monkeypatch):
    """What a read-only folder does, for a test run as root: the write is refused."""
    import tempfile

    def refused(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", "the temporary's own name")

    monkeypatch.setattr(tempfile, "mkstemp", refused)
    config = write_config(tmp_path / "tiny.yml", TINY)
    assert main(["fp", str(config), "--out", str(tmp_path / "out")]) == 2
    assert one_line(capsys, "fp") == f"Permission denied: {tmp_path / 'out' / 'config.yml'}"


def test_errors_in_one_line():
    from sb3_difffp.cli import error_line

    assert (
        error_line(FileNotFoundError(errno.ENOENT, "No such file or directory", "/x/y")) == "No such file or directory: /x/y"
    )
    assert (
        error_line(OSError(errno.EXDEV, "Invalid cross-device link", "/a", None, "/b"))
        == "Invalid cross-device link: /a -> /b"
    )
    assert error_line(ValueError("two\nlines")) == "two lines"
    assert error_line(json.JSONDecodeError("Expecting value", "", 0)).startswith("a file is not valid JSON (Expecting value")


def test_leftover_temporaries_removed_on_resume(run_copy, capsys):
    seed = run_copy / "seed0"
    leftovers = [
        seed / "pools" / "player_0" / ".manifest.json.abcd1234.tmp",
        seed / "pools" / "player_1" / ".iteration_0002.zip.x_9kq0zz.tmp",
        seed / "staging" / ".iteration_0002_player_0.zip.qqqqqqqq.tmp",
        seed / ".history.json.0123abcd.tmp",
    ]
    for path in leftovers:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"half a file")
    others = {path: path.read_bytes() for path in (seed / "pools").rglob("*") if path.is_file() and path not in leftovers}
    config = write_config(run_copy.parent / "tiny.yml", dict(TINY, n_iterations=2))
    assert main(["fp", str(config), "--out", str(run_copy), "--no-progress-bar", "--verbose", "0"]) == 0
    assert not any(path.exists() for path in leftovers)
    assert all(path.read_bytes() == data for path, data in others.items() if path.name != "manifest.json")
    assert [record["iteration"] for record in json.loads((seed / "history.json").read_text())] == [1, 2]


@pytest.mark.parametrize("name", ["history.json", "run.json", "payoffs.json", "pools/player_0/manifest.json"])
def test_a_run_file_nested_far_too_deep_is_one_line_naming_it(run_copy, capsys, name):
    path = run_copy / "seed0" / name
    path.write_text("[" * 100_000 + "]" * 100_000)  # json.loads would raise RecursionError
    for verb in ("plot", "tournament", "exploitability"):
        args = [verb, f"a={run_copy}", f"b={run_copy}"] if verb == "tournament" else [verb, str(run_copy)]
        if verb == "plot" and name != "history.json":
            continue  # plot reads the history only
        if verb == "tournament" and name in ("run.json", "payoffs.json"):
            continue  # the tournament reads no run.json, and a "nash"-free run's pools need no payoff table
        assert main(args) == 2
        line = one_line(capsys, verb)
        assert str(path) in line and "100000 levels deep" in line, line


def test_a_config_with_yaml_aliases_is_refused_at_once(run_copy, tmp_path, capsys):
    # A few hundred bytes that expand to 9**9 list items: refused before any value is used.
    laughs = ["a: &a [x, x, x, x, x, x, x, x, x]"] + [
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]" for i in range(8)
    ]
    config = tmp_path / "laughs.yml"
    config.write_text("\n".join([*laughs, f"seeds: *{chr(97 + 8)}"]) + "\n")
    assert main(["fp", str(config), "--out", str(tmp_path / "out")]) == 2
    assert one_line(capsys, "fp") == f"{config} uses a YAML alias (line 2): aliases are not accepted here."
    assert not (tmp_path / "out").exists()
    (run_copy / "config.yml").write_text(config.read_text())  # a results folder's config, read by plot and tournament
    for verb in ("plot", "tournament"):
        assert main([verb, f"a={run_copy}", f"b={run_copy}"] if verb == "tournament" else [verb, str(run_copy)]) == 2
        assert "uses a YAML alias" in one_line(capsys, verb)


def test_a_refused_value_is_quoted_short(tmp_path, capsys):
    config = write_config(
        tmp_path / "long.yml", dict(TINY, hyperparams={"policy_kwargs": "dict(net_arch=[" + "1, " * 15_000 + "])" + " + x"})
    )
    assert main(["fp", str(config), "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys, "fp")
    assert len(line) < 1_000 and "characters)" in line, line[:300]


def test_a_link_in_a_run_folder_is_refused_and_nothing_outside_it_is_touched(run_copy, tmp_path, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "iteration_0002_player_0.json").write_text("someone else's file")
    staging = run_copy / "seed0" / "staging"
    shutil.rmtree(staging, ignore_errors=True)
    staging.symlink_to(outside, target_is_directory=True)
    config = write_config(tmp_path / "tiny.yml", dict(TINY, n_iterations=2))
    for verb, args in [
        ("fp", [str(config), "--out", str(run_copy)]),
        ("exploitability", [str(run_copy)]),
        ("plot", [str(run_copy)]),
    ]:
        assert main([verb, *args]) == 2
        assert one_line(capsys, verb).startswith(f"{run_copy / 'seed0'} holds symbolic links ({staging})")
    assert (outside / "iteration_0002_player_0.json").read_text() == "someone else's file"


def test_a_linked_manifest_is_not_read(run_copy, tmp_path, capsys):
    manifest = run_copy / "seed0" / "pools" / "player_0" / "manifest.json"
    moved = tmp_path / "manifest.json"
    manifest.rename(moved)
    manifest.symlink_to(moved)
    assert main(["tournament", f"a={run_copy}", f"b={run_copy}"]) == 2
    assert f"holds symbolic links ({manifest})" in one_line(capsys, "tournament")


def test_a_tampered_mixture_is_refused_by_every_reader(run_copy, capsys):
    manifest = run_copy / "seed0" / "pools" / "player_0" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["weighting"] = {"callable": "x:y"}  # a rule no reader can check, and weights that pick the first member
    for position, member in enumerate(data["members"]):
        member["weight"] = 1.0 if position == 0 else 0.0
    manifest.write_text(json.dumps(data))
    for verb, args in [("tournament", [f"a={run_copy}", f"b={run_copy}"]), ("exploitability", [str(run_copy)])]:
        assert main([verb, *args]) == 2
        assert f"{manifest} has the weighting" in one_line(capsys, verb)
