"""The run folder's layout, its records, and the atomic writes behind them."""

import json
import os

import pytest

from sb3_difffp.common.io import save_model_atomically, write_atomically, write_json_atomically
from sb3_difffp.fictitious_play.run_directory import ExperimentDirectory, RunDirectory


def test_paths(tmp_path):
    run = RunDirectory(tmp_path / "seed0")
    assert not run.path.exists()  # a reader makes no folder
    run.create()
    assert run.staging.is_dir()
    assert run.pool("ego") == tmp_path / "seed0" / "pools" / "ego"
    assert run.staged(0, "ego", ".zip") == tmp_path / "seed0" / "staging" / "iteration_0001_ego.zip"
    assert run.buffer("ego") == tmp_path / "seed0" / "buffers" / "ego.pkl"
    assert run.scores("sac_40steps") == tmp_path / "seed0" / "scores" / "sac_40steps"
    assert os.fspath(run) == str(tmp_path / "seed0")


def test_records_round_trip(tmp_path):
    run = RunDirectory(tmp_path).create()
    assert run.read_run() is None and run.read_history() == []
    run.write_run({"seed": 3, "agents": ["a", "b"]})
    assert run.read_run() == {"seed": 3, "agents": ["a", "b"]}
    history = [{"iteration": 1, "exploitability": 0.5, "a/x": 1.0}, {"iteration": 2, "exploitability": 0.25, "b/y": 2}]
    run.write_history(history)
    assert run.read_history() == history
    assert run.progress_file.read_text().splitlines() == [
        "iteration,a/x,b/y,exploitability",
        "1,1.0,,0.5",
        "2,,2,0.25",
    ]


def test_staged_files_of_one_iteration(tmp_path):
    run = RunDirectory(tmp_path).create()
    for name in ("iteration_0001_ego.zip", "iteration_0001_profile.json", "iteration_0002_ego.zip"):
        (run.staging / name).write_bytes(b"")
    assert [path.name for path in run.staged_files(0)] == ["iteration_0001_ego.zip", "iteration_0001_profile.json"]


def test_experiment_folder(tmp_path):
    experiment = ExperimentDirectory(tmp_path)
    assert ExperimentDirectory.of(tmp_path) is None  # no config.yml
    experiment.config_file.write_text("game: saddle\n")
    (experiment.run(1).pool("player_0")).mkdir(parents=True)
    (tmp_path / "seed0").mkdir()  # not started: no pools
    found, runs = ExperimentDirectory.of(tmp_path)
    assert found.path == tmp_path and [run.path.name for run in runs] == ["seed1"]
    found, runs = ExperimentDirectory.of(tmp_path / "seed1")
    assert found.path == tmp_path and [run.path.name for run in runs] == ["seed1"]
    assert ExperimentDirectory.of(tmp_path / "seed0") is None


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "file.json"
    write_json_atomically(path, {"a": 1})
    write_json_atomically(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["file.json"]


def test_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "file.bin"
    write_atomically(path, b"old")

    class Unwritable:
        def save(self, buffer):
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        save_model_atomically(Unwritable(), path)
    with pytest.raises(TypeError):
        write_atomically(path, "not bytes")  # type: ignore[arg-type]
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.bin"]
