"""
A run folder's writes stay inside it, and its readers name the file they refuse (issue 50's last items):

- the reader of a kept learner state (``learners/<player>/state.json``, ``state.safetensors``) names the file whose
  content it refuses, not the record that lists it;
- a write into ``staging/`` or ``pools/<player>/`` goes through folders opened without following links: one swapped
  for a link after the run opened its folder is refused, naming it, and the folder it points to is left as it was; a
  file replaced by a link is replaced itself, and what it points to is never written;
- ``sb3-difffp fp --out`` onto someone's own folder is refused in one line, and leaves it byte for byte as it was.
"""

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml
from conftest import RUN_SETTINGS, TINY_SAC_CONFIG, tiny_sac_kwargs, tree
from stable_baselines3 import SAC

from sb3_difffp.common.io import make_folders, write_atomically, write_json_atomically
from sb3_difffp.store.experiment_directory import ExperimentDirectory
from sb3_difffp.store.inert import CheckpointIntegrityError
from sb3_difffp.store.learner_state import keep_learner_state, kept_learner_state, load_learner_state, save_learner_state
from sb3_difffp.store.run_directory import ForeignFolderError, RunDirectory, RunFolderLinkError

CONFIG = TINY_SAC_CONFIG


def one_line_naming(error: BaseException, path: Path) -> str:
    """The message of ``error``, checked to be one line that names ``path``."""
    message = str(error)
    assert "\n" not in message and str(path) in message, message
    return message


def outside_folder(path: Path) -> Path:
    """Someone's folder outside the run, with a file in it and times far from now (a new entry would show a new one)."""
    (path / "player_0").mkdir(parents=True)
    (path / "notes.txt").write_bytes(b"someone else's")
    (path / "player_0" / "manifest.json").write_bytes(b"someone else's manifest")
    for entry in [*sorted(path.rglob("*"), reverse=True), path]:
        os.utime(entry, ns=(1_000_000_000_000_000_000, 1_000_000_000_000_000_000))
    return path


def swap_for_link(folder: Path, target: Path) -> None:
    """Replace the folder ``folder`` (what it holds gone with it) by a link to ``target``."""
    shutil.rmtree(folder)
    folder.symlink_to(target, target_is_directory=True)


# -- the kept learner state names the file it refuses -----------------------------------------------------------------


def tiny_sac(net_arch: list[int]) -> SAC:
    return SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=net_arch), buffer_size=100, seed=0)


@pytest.fixture(scope="module")
def kept_state(tmp_path_factory) -> Path:
    """A run folder's ``learners/player_0/`` as a warm start keeps it (copied by each test that breaks it)."""
    model = tiny_sac([8])
    model.learn(120)  # past learning_starts (100): the optimizers have a state
    run = tmp_path_factory.mktemp("kept")
    staging, target = run / "staging", run / "learners" / "player_0"
    staging.mkdir()
    files = save_learner_state(model, staging, "iteration_0001_player_0", replay_buffer=True)
    keep_learner_state(staging, files, target, 1, "0" * 64)
    return target


@pytest.fixture
def learners(kept_state, tmp_path) -> Path:
    return Path(shutil.copytree(kept_state, tmp_path / "learners" / "player_0"))


def rewrite(learners: Path, name: str, data: bytes) -> None:
    """Replace ``learners/<name>`` by ``data`` and record its digest: only the content is wrong, not the bytes' digest."""
    (learners / name).write_bytes(data)
    record = json.loads((learners / "state.record.json").read_text())
    key = "state_sha256" if name == "state.safetensors" else "state_arguments_sha256"
    record[key] = hashlib.sha256(data).hexdigest()
    (learners / "state.record.json").write_text(json.dumps(record))


def load(learners: Path, model: SAC | None = None) -> None:
    files = kept_learner_state(learners, 1, "0" * 64)
    load_learner_state(model or tiny_sac([8]), learners, files, str(learners / "state.record.json"))


def edit_arguments(learners: Path, change: Any) -> None:
    """Rewrite ``state.json`` as ``change`` makes its JSON, its digest recorded."""
    arguments = json.loads((learners / "state.json").read_bytes())
    change(arguments)
    rewrite(learners, "state.json", json.dumps(arguments).encode())


def test_the_kept_state_loads_as_it_was_kept(learners):
    load(learners)


@pytest.mark.parametrize(
    "damage, expected",
    [
        (lambda path: rewrite(path, "state.json", b'{"format": "sb3_difffp.LearnerState", "vers'), r"is not valid JSON"),
        (lambda path: rewrite(path, "state.json", b"[1, 2]"), r"is not a sb3_difffp\.LearnerState of version 1"),
        (lambda path: edit_arguments(path, lambda a: a.update(algorithm="x:Y")), r"is the state of 'x:Y'"),
        (lambda path: edit_arguments(path, lambda a: a.update(variables=["other"])), r"holds the variables \['other'\]"),
        (lambda path: edit_arguments(path, lambda a: a.pop("optimizers")), r"is incomplete or invalid \(.*optimizers"),
        (lambda path: edit_arguments(path, lambda a: a["replay_buffer"].update(pos=-1)), r"position -1"),
        (lambda path: (path / "state.json").write_bytes(b"{}"), r"is not the file recorded in .*state\.record\.json"),
        (lambda path: (path / "state.json").unlink(), r"is missing \(listed in .*state\.record\.json\)"),
    ],
    ids=["not-json", "not-a-state", "other-algorithm", "other-variables", "incomplete", "bad-buffer", "modified", "missing"],
)
def test_a_damaged_state_json_is_named_not_the_record(learners, damage, expected):
    damage(learners)
    with pytest.raises(CheckpointIntegrityError, match=expected) as error:
        load(learners)
    message = one_line_naming(error.value, learners / "state.json")
    assert message.startswith(str(learners / "state.json")), message  # the file refused comes first, then its record


@pytest.mark.parametrize(
    "damage, model, expected",
    [
        (lambda path: rewrite(path, "state.safetensors", b"\x08\x00\x00\x00\x00\x00\x00\x00{}"), [8], r"cannot be decoded"),
        (lambda path: None, [16], r"does not fit the learner: .* has shape"),  # a learner of other layers
    ],
    ids=["not-safetensors", "other-shapes"],
)
def test_a_state_safetensors_that_does_not_fit_is_named(learners, damage, model, expected):
    damage(learners)
    with pytest.raises(CheckpointIntegrityError, match=expected) as error:
        load(learners, tiny_sac(model))
    message = one_line_naming(error.value, learners / "state.safetensors")
    assert message.startswith(str(learners / "state.safetensors")), message


def test_an_array_the_tensors_file_lacks_is_named_there(learners):
    edit_arguments(learners, lambda a: a["replay_buffer"]["arrays"].append("extra"))
    with pytest.raises(CheckpointIntegrityError) as error:
        load(learners)
    one_line_naming(error.value, learners / "state.json")  # the buffer's arrays are the learner's: state.json is wrong
    arguments = json.loads((learners / "state.json").read_bytes())
    arguments["optimizers"]["actor.optimizer"]["state"]["0"].append("extra")
    rewrite(learners, "state.json", json.dumps(arguments).encode())
    with pytest.raises(CheckpointIntegrityError, match=r"holds no array 'optimizer/actor\.optimizer/0/extra'") as error:
        load(learners)
    one_line_naming(error.value, learners / "state.safetensors")


# -- writes into staging/ and pools/<player>/ stay inside the run folder ----------------------------------------------


@pytest.fixture
def run(tmp_path) -> RunDirectory:
    """An opened run folder with its run.json, staging/ and a pool folder."""
    run = RunDirectory(tmp_path / "seed0").create()
    run.write_run(RUN_SETTINGS)
    make_folders(run.pool("player_0"))
    return run


@pytest.mark.parametrize("folder", ["staging", "pools", "pools/player_0", "learners/player_0"])
def test_a_folder_swapped_for_a_link_is_refused_and_what_it_points_to_is_left(run, tmp_path, folder):
    elsewhere = outside_folder(tmp_path / "elsewhere")
    make_folders(run.learner_state("player_0"))
    (run.learner_state("player_0") / "state.json").write_bytes(b"kept")
    swapped = run.path / folder
    swap_for_link(swapped, elsewhere)
    before = tree(elsewhere)
    targets = {
        "staging": [run.staged(0, "player_0", ".json"), run.staged_evaluation(0)],
        "pools": [run.pool("player_0") / "manifest.json", run.pool("player_1") / "manifest.json"],
        "pools/player_0": [run.pool("player_0") / "manifest.json", run.pool("player_0") / "iteration_0001.json"],
        "learners/player_0": [run.learner_state("player_0") / "state.json"],
    }[folder]
    for target in targets:
        for write in (lambda t=target: write_atomically(t, b"new"), lambda t=target: write_json_atomically(t, {"a": 1})):
            with pytest.raises(RunFolderLinkError, match=rf"{swapped} is a symbolic link \(or not a folder\)") as error:
                write()
            assert f"nothing was written to {target}" in one_line_naming(error.value, swapped)
        with pytest.raises(RunFolderLinkError, match=rf"{swapped} is a symbolic link"):
            make_folders(target.parent)
    assert tree(elsewhere) == before
    assert os.readlink(swapped) == str(elsewhere)


def test_a_pool_made_or_grown_through_a_swapped_folder_is_refused(run, tmp_path):
    from gymnasium import spaces

    from sb3_difffp.store.pool import StoredPool

    elsewhere = outside_folder(tmp_path / "elsewhere")
    box = spaces.Box(-1.0, 1.0, (1,))
    pool = StoredPool(run.pool("player_0"), "player_0", box, "fictitious", 0, box)
    pool.create()
    swap_for_link(run.path / "pools" / "player_0", elsewhere / "player_0")
    (run.path / "pools" / "player_1").mkdir()
    swap_for_link(run.path / "pools", elsewhere)
    before = tree(elsewhere)
    with pytest.raises(RunFolderLinkError, match=rf"{run.path / 'pools'} is a symbolic link"):
        StoredPool(run.pool("player_2"), "player_2", box, "fictitious", 0, box).create()
    with pytest.raises(RunFolderLinkError, match=rf"{run.path / 'pools'} is a symbolic link"):
        pool.write_weights([0.5])  # a weight other than the manifest's: the manifest is written again
    assert tree(elsewhere) == before


def test_a_folder_swapped_while_a_file_is_written_gets_no_rename(run, tmp_path, monkeypatch):
    """Swapped after the temporary was made in it, before the rename: the rename's path is checked right before it."""
    from sb3_difffp.common import io

    elsewhere = outside_folder(tmp_path / "elsewhere")
    before = tree(elsewhere)
    moved = run.path / "staging.moved"
    fsync = os.fsync

    def fsync_then_swap(fd: int) -> None:
        fsync(fd)
        run.staging.rename(moved)
        run.staging.symlink_to(elsewhere, target_is_directory=True)

    monkeypatch.setattr(io.os, "fsync", fsync_then_swap)
    target = run.staged(0, "player_0", ".record.json")
    with pytest.raises(RunFolderLinkError, match=rf"{run.staging} is a symbolic link") as error:
        write_json_atomically(target, {"format": "staged"})
    assert f"nothing was written to {target}" in one_line_naming(error.value, run.staging)
    assert tree(elsewhere) == before
    assert list(moved.iterdir()) == []  # the temporary was removed from the folder it was made in


def test_a_staged_file_replaced_by_a_link_is_replaced_itself(run, tmp_path):
    elsewhere = outside_folder(tmp_path / "elsewhere")
    before = tree(elsewhere)
    staged = run.staged(0, "player_0", ".record.json")
    staged.symlink_to(elsewhere / "notes.txt")
    manifest = run.pool("player_0") / "manifest.json"
    manifest.symlink_to(elsewhere / "player_0" / "manifest.json")
    write_json_atomically(staged, {"format": "staged"})
    write_atomically(manifest, b"{}")
    assert not staged.is_symlink() and json.loads(staged.read_bytes()) == {"format": "staged"}
    assert not manifest.is_symlink() and manifest.read_bytes() == b"{}"
    assert tree(elsewhere) == before
    # The writes left no temporary behind, and their temporaries are named as a start removes them.
    assert sorted(path.name for path in run.staging.iterdir()) == [staged.name]


def test_a_missing_own_folder_is_made_inside_the_run(run):
    target = run.learner_state("player_1") / "state.json"
    write_atomically(target, b"kept")
    assert target.read_bytes() == b"kept" and not (run.path / "learners").is_symlink()
    make_folders(run.distilled("player_0"))
    assert run.distilled("player_0").is_dir()


def test_a_folder_that_is_no_runs_is_written_by_its_path(tmp_path):
    """A link named as a run's folder, in a folder without a run.json (someone's own output folder), is followed."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "staging").symlink_to(elsewhere)
    write_atomically(tmp_path / "out" / "staging" / "table.md", b"| a |")
    assert (elsewhere / "table.md").read_bytes() == b"| a |"


def swap_once_opened(monkeypatch, folder: Path, target: Path) -> None:
    """Swap ``folder`` for a link to ``target`` once the run has opened its folder (checked it for links, tidied it)."""
    tidy = RunDirectory.remove_temporaries

    def tidy_then_swap(self: RunDirectory) -> list[Path]:
        removed = tidy(self)
        if not folder.is_symlink():
            swap_for_link(folder, target)
        return removed

    monkeypatch.setattr(RunDirectory, "remove_temporaries", tidy_then_swap)


def tiny_fictitious_play(save_dir: Path) -> Any:
    from sb3_difffp.envs.one_shot import hide_and_seek
    from sb3_difffp.fictitious_play import FictitiousPlay

    return FictitiousPlay(
        hide_and_seek, SAC, tiny_sac_kwargs(), n_iterations=1, br_timesteps=40, eval_episodes=4, save_dir=save_dir
    )


def test_a_run_whose_staging_is_swapped_after_it_opened_writes_nothing_there(tmp_path, monkeypatch):
    """The trainer's own writes: a best response's staged files, after the folder was opened and checked."""
    fp = tiny_fictitious_play(tmp_path / "run")
    staging = tmp_path / "run" / "staging"
    elsewhere = outside_folder(tmp_path / "elsewhere")
    before = tree(elsewhere)
    swap_once_opened(monkeypatch, staging, elsewhere)
    with pytest.raises(RunFolderLinkError, match=rf"{staging} is a symbolic link") as error:
        fp.learn()
    assert f"nothing was written to {staging}/iteration_0001_player_0" in one_line_naming(error.value, staging)
    assert staging.is_symlink() and tree(elsewhere) == before


def test_a_run_whose_pool_is_swapped_after_it_opened_writes_nothing_there(tmp_path, monkeypatch):
    """A pool folder swapped for a link to a copy of it: the run reads the copy, and writes nothing into it."""
    fp = tiny_fictitious_play(tmp_path / "run")
    pool = tmp_path / "run" / "pools" / "player_0"
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(pool, elsewhere)
    before = tree(elsewhere)
    swap_once_opened(monkeypatch, pool, elsewhere)
    with pytest.raises(RunFolderLinkError, match=rf"{pool} is a symbolic link") as error:
        fp.learn()
    assert f"nothing was written to {pool}/" in one_line_naming(error.value, pool)
    assert pool.is_symlink() and tree(elsewhere) == before


# -- sb3-difffp fp onto someone's own folder --------------------------------------------------------------------------


def users_folder(path: Path) -> Path:
    """Someone's folder of files, none of them an experiment's, with times far from now."""
    (path / "data").mkdir(parents=True)
    for name, data in {"notes.txt": b"my notes", "data/results.csv": b"1,2,3", ".config.yml.swp": b"vim"}.items():
        (path / name).write_bytes(data)
    for entry in [*sorted(path.rglob("*"), reverse=True), path]:
        os.utime(entry, ns=(1_000_000_000_000_000_000, 1_000_000_000_000_000_000))
    return path


def test_fp_onto_a_users_folder_is_refused_and_leaves_it_as_it_was(tmp_path, capsys):
    from sb3_difffp import cli
    from sb3_difffp.experiments import run_experiment

    config = tmp_path / "config.yml"
    config.write_text(yaml.safe_dump(CONFIG))
    out = users_folder(tmp_path / "mine")
    before = tree(out)
    assert cli.main(["fp", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and f"{out} is not an experiment folder: it holds .config.yml.swp, data" in err, err
    assert tree(out) == before  # no config.yml, no config.lock, no seed folder
    with pytest.raises(ForeignFolderError, match=rf"{out} is not an experiment folder") as error:
        run_experiment(CONFIG, out)
    one_line_naming(error.value, out)
    with pytest.raises(ForeignFolderError, match=rf"{out} is not an experiment folder"):
        ExperimentDirectory(out).config_lock().__enter__()
    assert tree(out) == before


def test_an_experiments_own_folders_are_opened(tmp_path):
    # New, empty, and a start killed while it held the lock and wrote config.yml.
    for name in ("new", "empty", "killed"):
        if name != "new":
            (tmp_path / name).mkdir()
        if name == "killed":
            (tmp_path / name / "config.lock").write_bytes(b"")
            (tmp_path / name / ".config.yml.abcdefgh.tmp").write_bytes(b"game: ")
        with ExperimentDirectory(tmp_path / name).config_lock():
            pass
    # An experiment's folder, with its config.yml, may hold other things beside it (the plots).
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "config.yml").write_text(yaml.safe_dump(CONFIG))
    (tmp_path / "experiment" / "exploitability.png").write_bytes(b"png")
    ExperimentDirectory(tmp_path / "experiment").refuse_foreign()
    # So may one whose config.yml was lost, while a seed folder holds a run.
    (tmp_path / "experiment" / "config.yml").unlink()
    (tmp_path / "experiment" / "seed0").mkdir()
    (tmp_path / "experiment" / "seed0" / "run.json").write_text(json.dumps(RUN_SETTINGS))
    ExperimentDirectory(tmp_path / "experiment").refuse_foreign()
    (tmp_path / "file").write_bytes(b"mine")
    with pytest.raises(ForeignFolderError, match=r"file is a file, not a folder"):
        ExperimentDirectory(tmp_path / "file").refuse_foreign()
