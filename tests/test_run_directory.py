"""The run folder's layout, its records, and the atomic writes behind them."""

import errno
import json
import os
import re
import tempfile

import pytest

from sb3_difffp.common.io import (
    DamagedFileError,
    is_temporary,
    remove_temporaries,
    save_model_atomically,
    write_atomically,
    write_json_atomically,
)
from sb3_difffp.store.experiment_directory import ExperimentDirectory
from sb3_difffp.store.layout import RUN_FORMAT
from sb3_difffp.store.run_directory import RunDirectory, RunFolderLinkError


def test_paths(tmp_path):
    run = RunDirectory(tmp_path / "seed0")
    assert not run.path.exists()  # a reader makes no folder
    run.create()
    assert run.staging.is_dir()
    assert run.pool("ego") == tmp_path / "seed0" / "pools" / "ego"
    assert run.staged(0, "ego", ".zip") == tmp_path / "seed0" / "staging" / "iteration_0001_ego.zip"
    assert run.learner_state("ego") == tmp_path / "seed0" / "learners" / "ego"
    assert run.scores("sac_40steps") == tmp_path / "seed0" / "scores" / "sac_40steps"
    assert os.fspath(run) == str(tmp_path / "seed0")


def test_records_round_trip(tmp_path):
    run = RunDirectory(tmp_path).create()
    assert run.read_run() is None and run.read_history() == []
    run.write_run({"format": RUN_FORMAT, "seed": 3, "agents": ["a", "b"]})
    assert run.read_run() == {"format": RUN_FORMAT, "seed": 3, "agents": ["a", "b"]}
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


def test_a_full_disk_names_the_file(tmp_path, monkeypatch):
    path = tmp_path / "history.json"

    def full(fd):  # a full disk shows when the data reach it
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as error:
        write_atomically(path, b"data")
    assert (error.value.errno, error.value.filename) == (errno.ENOSPC, str(path))
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("history.json", '[{"iteration": 1, "exploi', r"history\.json is not valid JSON \(.*\): the file is damaged"),
        ("history.json", "", r"history\.json is not valid JSON"),
        ("history.json", '{"iteration": 1}', r"history\.json must hold a JSON list of records, one per iteration, got dict"),
        ("history.json", "[1, 2]", r"history\.json must hold a JSON list of records \(objects\)"),
        ("run.json", '{"seed": ', r"run\.json is not valid JSON"),
        ("run.json", "[]", r"run\.json must hold a JSON object \(the run's settings\), got list"),
    ],
)
def test_damaged_records_name_their_file(tmp_path, name, text, match):
    run = RunDirectory(tmp_path).create()
    (tmp_path / name).write_text(text)
    read = run.read_history if name == "history.json" else run.read_run
    with pytest.raises(DamagedFileError, match=match) as error:
        read()
    assert str(tmp_path / name) in str(error.value) and isinstance(error.value, ValueError)
    (tmp_path / name).write_bytes(b"\xff\xfe")
    with pytest.raises(DamagedFileError, match="is not valid JSON"):
        read()


def test_temporaries_are_the_names_of_atomic_writes(tmp_path):
    fd, name = tempfile.mkstemp(dir=tmp_path, prefix=".manifest.json.", suffix=".tmp")
    os.close(fd)
    assert is_temporary(tmp_path / os.path.basename(name))
    assert is_temporary(tmp_path / ".iteration_0002.zip.k2_9ab0x.tmp")
    for other in (
        "manifest.json",
        "notes.tmp",
        ".notes.tmp",
        ".manifest.json.tmp",
        "a.manifest.json.abcdefgh.tmp",
        ".x.ABCDEFGH.tmp",
    ):
        assert not is_temporary(tmp_path / other), other


def test_leftover_temporaries_removed_when_a_run_starts(tmp_path):
    """Writes killed between write and rename leave temporaries: the next start removes those, and nothing else."""
    run = RunDirectory(tmp_path / "seed0").create()
    run.write_run({"fingerprint": {}})
    pool = run.pool("ego")
    pool.mkdir(parents=True)
    (run.path / "scores" / "sac_40steps").mkdir(parents=True)
    leftovers = [
        pool / ".manifest.json.a1b2c3d4.tmp",
        pool / ".iteration_0002.zip.x_9kq0zz.tmp",
        run.staging / ".iteration_0003_ego.zip.qqqqqqqq.tmp",
        run.path / ".history.json.0123abcd.tmp",
        run.path / "scores" / "sac_40steps" / ".after_0001.json.abcdefgh.tmp",
    ]
    kept = [
        pool / "manifest.json",
        pool / "iteration_0002.zip",
        run.staging / "iteration_0003_ego.zip",
        run.path / "history.json",
        run.path / "notes.tmp",
        run.path / ".notes.tmp",
        run.staging / "iteration_0003_ego.tmp.pkl",
    ]
    for path in leftovers + kept:
        path.write_bytes(b"x")
    outside = tmp_path / ".config.yml.abcdefgh.tmp"  # the experiment folder's: another run's business
    outside.write_bytes(b"x")

    RunDirectory(run.path).create()
    assert not any(path.exists() for path in leftovers)
    assert all(path.read_bytes() == b"x" for path in kept)
    assert outside.exists()
    assert run.remove_temporaries() == []


def test_a_run_folder_with_links_is_refused_before_anything_is_removed(tmp_path):
    run = RunDirectory(tmp_path / "seed0").create()
    run.write_run({"fingerprint": {}})
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    (folder / ".manifest.json.a1b2c3d4.tmp").write_bytes(b"x")
    (run.path / "linked").symlink_to(folder)
    (run.path / "link").symlink_to(tmp_path / "elsewhere" / ".manifest.json.a1b2c3d4.tmp")
    with pytest.raises(RunFolderLinkError, match=r"seed0 holds symbolic links \(.*seed0/link(ed)?, .*seed0/link(ed)?\)"):
        RunDirectory(run.path).create()
    assert (folder / ".manifest.json.a1b2c3d4.tmp").exists()  # links are not followed, nothing is removed through them
    assert run.remove_temporaries() == []  # nor by the sweep of temporaries, which follows no link either
    assert remove_temporaries(run.path, re.compile(r".+")) == []  # it looks into one folder, and not through a link


def test_reading_a_run_removes_nothing(tmp_path):
    run = RunDirectory(tmp_path).create()
    leftover = tmp_path / ".history.json.abcdefgh.tmp"
    leftover.write_bytes(b"x")
    run.read_history(), run.read_run(), run.has_pools()
    assert leftover.exists()
