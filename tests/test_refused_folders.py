"""
A folder that is not a run folder is refused before anything in it is made or removed, and left byte for byte as
it was (its files' bytes, every entry's mode, size and modification time, and no new entry); a run removes only its
own temporaries, in its own folders; its clean-ups follow no link put in place of a folder while it runs.
"""

import json
import os
from pathlib import Path

import pytest
import yaml
from conftest import RUN_SETTINGS, TINY_SAC_CONFIG, tiny_sac_kwargs, tree

from sb3_difffp.store.experiment_directory import ExperimentDirectory
from sb3_difffp.store.run_directory import ForeignFolderError, RunDirectory, RunFolderLinkError

CONFIG = TINY_SAC_CONFIG


def users_folder(path: Path) -> Path:
    """A folder of someone's own files, temporary-looking ones included at every depth, and a run's names too."""
    (path / "data" / "deep" / "deeper").mkdir(parents=True)
    (path / "staging").mkdir()
    (path / "pools" / "ego").mkdir(parents=True)
    files = {
        "notes.txt": b"my notes",
        ".notes.txt.abcdefgh.tmp": b"an editor's swap file",
        ".history.json.0123abcd.tmp": b"not a run's",
        "data/results.csv": b"1,2,3",
        "data/.results.csv.a1b2c3d4.tmp": b"half written by another program",
        "data/deep/deeper/.manifest.json.qqqqqqqq.tmp": b"deep",
        "staging/iteration_0001_ego.record.json": b"{}",
        "pools/ego/.manifest.json.zzzzzzzz.tmp": b"x",
    }
    for name, data in files.items():
        (path / name).write_bytes(data)
    # Times far from now: a rewritten file, or a folder whose entries changed, would show a new one.
    for entry in [*sorted(path.rglob("*"), reverse=True), path]:
        os.utime(entry, ns=(1_000_000_000_000_000_000, 1_000_000_000_000_000_000))
    return path


@pytest.fixture
def foreign(tmp_path) -> Path:
    return users_folder(tmp_path / "out" / "seed0")


def test_a_foreign_folder_is_refused_before_anything_is_written(foreign):
    before = tree(foreign.parent)
    run = RunDirectory(foreign)
    for attempt in (run.create, run.refuse_foreign, lambda: run.lock().__enter__()):
        with pytest.raises(ForeignFolderError, match=rf"{foreign} is not a run folder: it holds \.notes\.txt\..*data"):
            attempt()
        assert tree(foreign.parent) == before
    with pytest.raises(ForeignFolderError, match=rf"{foreign} is not a run folder"):
        ExperimentDirectory(foreign.parent).config_lock().__enter__()
    assert tree(foreign.parent) == before  # not even config.lock


@pytest.mark.parametrize(
    "run_file",
    [b'{"seed": 0}', b"[]", b"not json", b'{"fingerprint": "a string"}'],
    ids=["without-fingerprint", "a-list", "not-json", "fingerprint-not-an-object"],
)
def test_a_run_file_that_is_not_a_runs_does_not_make_a_run_folder(foreign, run_file):
    (foreign / "run.json").write_bytes(run_file)
    before = tree(foreign)
    with pytest.raises(ForeignFolderError, match=r"no run\.json of a run"):
        RunDirectory(foreign).create()
    assert tree(foreign) == before


def test_a_file_is_not_a_folder(tmp_path):
    path = tmp_path / "seed0"
    path.write_bytes(b"mine")
    with pytest.raises(ForeignFolderError, match=r"seed0 is a file, not a folder"):
        RunDirectory(path).create()
    with pytest.raises(ForeignFolderError, match=r"seed0 is a file, not a folder"):
        ExperimentDirectory(tmp_path).config_lock().__enter__()
    assert path.read_bytes() == b"mine" and sorted(tmp_path.iterdir()) == [path]


def test_new_empty_and_own_folders_are_opened(tmp_path):
    RunDirectory(tmp_path / "new").create()
    (tmp_path / "empty").mkdir()
    RunDirectory(tmp_path / "empty").create()
    # A first start killed before it wrote run.json: its lock, its staging folder and a temporary of run.json.
    killed = tmp_path / "killed"
    (killed / "staging").mkdir(parents=True)
    for name in ("run.lock", "run.lock.owner", ".run.json.abcdefgh.tmp"):
        (killed / name).write_bytes(b"")
    with RunDirectory(killed).lock():
        assert RunDirectory(killed).create().remove_temporaries() == []
    assert not (killed / ".run.json.abcdefgh.tmp").exists()
    # A run's folder, with its run.json, may hold other things beside it (a tensorboard log, notes).
    run = tmp_path / "run"
    (run / "tb").mkdir(parents=True)
    (run / "notes.txt").write_bytes(b"mine")
    (run / "run.json").write_text(json.dumps(RUN_SETTINGS))
    RunDirectory(run).create()
    assert (run / "notes.txt").read_bytes() == b"mine" and (run / "staging").is_dir()


def test_fp_onto_a_foreign_seed_folder_leaves_the_results_folder_as_it_was(tmp_path, foreign, capsys):
    from sb3_difffp import cli

    config = tmp_path / "config.yml"
    config.write_text(yaml.safe_dump(CONFIG))
    before = tree(foreign.parent)
    assert cli.main(["fp", str(config), "--out", str(foreign.parent)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and f"{foreign} is not a run folder" in err, err
    assert tree(foreign.parent) == before


def test_fictitious_play_onto_a_foreign_folder_leaves_it_as_it_was(foreign):
    from stable_baselines3 import SAC

    from sb3_difffp.envs.one_shot import hide_and_seek
    from sb3_difffp.fictitious_play import FictitiousPlay

    before = tree(foreign)
    kwargs = tiny_sac_kwargs()
    with pytest.raises(ForeignFolderError, match=rf"{foreign} is not a run folder"):
        FictitiousPlay(hide_and_seek, SAC, kwargs, n_iterations=1, br_timesteps=40, eval_episodes=4, save_dir=foreign)
    assert tree(foreign) == before
    # Without opening the folder (what `sb3-difffp fp` checks first): refused at construction all the same.
    with pytest.raises(ForeignFolderError, match=rf"{foreign} is not a run folder"):
        FictitiousPlay(hide_and_seek, SAC, kwargs, n_iterations=1, br_timesteps=40, save_dir=foreign, _init_run_folder=False)
    assert tree(foreign) == before


# -- only the run's own temporaries, in its own folders ---------------------------------------------------------------


def test_only_the_runs_own_temporaries_are_removed(tmp_path):
    run = RunDirectory(tmp_path / "seed0").create()
    run.write_run(RUN_SETTINGS)
    folders = {name: run.path / name for name in ("pools/ego", "learners/ego", "distilled/ego", "scores/sac", "tb")}
    for folder in folders.values():
        folder.mkdir(parents=True)
    (folders["pools/ego"] / "old").mkdir()
    leftovers = [
        run.path / ".history.json.0123abcd.tmp",
        run.path / ".run.json.k2_9ab0x.tmp",
        run.path / ".payoffs.json.abcdefgh.tmp",
        run.staging / ".iteration_0003_ego.weights.safetensors.qqqqqqqq.tmp",
        folders["pools/ego"] / ".manifest.json.a1b2c3d4.tmp",
        folders["pools/ego"] / ".iteration_0002.safetensors.x_9kq0zz.tmp",
        folders["learners/ego"] / ".state.record.json.abcdefgh.tmp",
        folders["distilled/ego"] / ".iteration_0001.record.json.abcdefgh.tmp",
        folders["scores/sac"] / ".after_0001.json.abcdefgh.tmp",
    ]
    kept = [
        run.path / "notes.tmp",
        run.path / ".notes.tmp",
        run.path / ".notes.txt.abcdefgh.tmp",  # named as a temporary, but of no file the package writes here
        run.path / ".manifest.json.abcdefgh.tmp",  # the package's name, in another folder
        run.staging / "iteration_0003_ego.tmp.pkl",
        run.staging / ".profile.json.abcdefgh.tmp",
        folders["pools/ego"] / ".state.json.abcdefgh.tmp",
        folders["pools/ego"] / "old" / ".manifest.json.abcdefgh.tmp",  # a folder the package does not write
        folders["tb"] / ".events.abcdefgh.tmp",
        folders["tb"] / ".history.json.abcdefgh.tmp",
    ]
    for path in leftovers + kept:
        path.write_bytes(b"x")
    outside = tmp_path / ".config.yml.abcdefgh.tmp"  # the experiment folder's: another run's business
    outside.write_bytes(b"x")

    assert RunDirectory(run.path).remove_temporaries() == sorted(leftovers)
    assert not any(path.exists() for path in leftovers)
    assert all(path.read_bytes() == b"x" for path in kept)
    assert outside.exists()
    RunDirectory(run.path).create()  # what a start does
    assert RunDirectory(run.path).remove_temporaries() == []


def test_the_clean_ups_follow_no_link_made_after_the_folder_was_opened(tmp_path):
    run = RunDirectory(tmp_path / "seed0").create()
    run.write_run(RUN_SETTINGS)
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "ego").mkdir(parents=True)
    victims = [elsewhere / "iteration_0003_ego.weights.safetensors", elsewhere / ".iteration_0003_ego.json.abcdefgh.tmp"]
    victims += [elsewhere / "ego" / ".manifest.json.abcdefgh.tmp", elsewhere / ".history.json.abcdefgh.tmp"]
    for path in victims:
        path.write_bytes(b"someone else's")

    # A staged file that has become a link: the link goes, what it points to stays.
    (run.staging / "iteration_0003_ego.record.json").symlink_to(victims[0])
    (run.staging / "iteration_0003_ego.json").write_bytes(b"staged")
    assert run.remove_staged(2) == [run.staging / "iteration_0003_ego.json", run.staging / "iteration_0003_ego.record.json"]
    # staging/, then pools/ and one pool, swapped for links while the run goes on.
    run.staging.rmdir()
    run.staging.symlink_to(elsewhere)
    with pytest.raises(RunFolderLinkError, match=r"seed0/staging is a symbolic link"):
        run.remove_staged(2)
    with pytest.raises(RunFolderLinkError, match=r"seed0/staging is a symbolic link"):
        run.remove_temporaries()
    run.staging.unlink()
    (run.path / "pools").mkdir()
    (run.path / "pools" / "ego").symlink_to(elsewhere / "ego")  # a link among the pools is not a pool: skipped
    assert run.remove_temporaries() == []
    (run.path / "pools" / "ego").unlink()
    (run.path / "pools").rmdir()
    (run.path / "pools").symlink_to(elsewhere)
    with pytest.raises(RunFolderLinkError, match=r"seed0/pools is a symbolic link"):
        run.remove_temporaries()
    # The run folder itself.
    (run.path / "pools").unlink()
    moved = tmp_path / "moved"
    run.path.rename(moved)
    run.path.symlink_to(elsewhere)
    with pytest.raises(RunFolderLinkError, match=r"seed0 is a symbolic link"):
        run.remove_staged(2)
    with pytest.raises(RunFolderLinkError, match=r"seed0 is a symbolic link"):
        run.remove_temporaries()
    assert all(path.read_bytes() == b"someone else's" for path in victims)
