"""
Runs killed at chosen stages resume as an uninterrupted run ends; two writers on one folder; a changed folder refused.

A run is started in a child process (this file run as a script) that SIGKILLs itself at a chosen call of a function of
the package: after a best response is staged, between the two players' pool additions, after the pools' update and
before the history's write, inside an atomic rename (the temporary file written, not renamed), while the staged
files are removed. A fresh process (this one: a new FictitiousPlay, nothing kept from the killed run) resumes it, and
the folder must hold what an uninterrupted run's does: the histories without their seconds, the pools' manifests
(weights, parameter hashes, file digests), progress.csv, run.json, an empty staging folder, no temporary file.
"""

import csv
import functools
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from conftest import TINY_SAC_CONFIG, make_fictitious_play, tiny_sac_kwargs

HERE = Path(__file__).resolve()
AGENTS = ["player_0", "player_1"]


def make_run(save_dir: Path, **overrides: Any) -> Any:
    """
    Two iterations of tiny SAC best responses on hide and seek (``reference_learner="sac"``: a tiny SAC too, of 40 steps
    unless the options say otherwise; ``grid_size``: hide and seek on that grid; ``firms``: a Cournot market of that many
    firms instead).
    """
    kwargs: dict[str, Any] = {"algo_kwargs": tiny_sac_kwargs(), "br_timesteps": 40, "eval_episodes": 4, **overrides}
    if "firms" in kwargs:
        from sb3_difffp.envs.general_sum_games import cournot

        kwargs["env_fn"] = functools.partial(cournot, n_firms=kwargs.pop("firms"))
    # By name: the options travel to the child process as JSON.
    if "grid_size" in kwargs:
        from sb3_difffp.envs.one_shot import hide_and_seek

        kwargs["env_fn"] = functools.partial(hide_and_seek, grid_size=kwargs.pop("grid_size"))
    if kwargs.get("reference_learner") == "sac":
        from stable_baselines3 import SAC

        kwargs = {"reference_kwargs": tiny_sac_kwargs(), "reference_timesteps": 40, **kwargs, "reference_learner": SAC}
    return make_fictitious_play(save_dir, **kwargs)  # SAC, two iterations, seed 0


TINY_FIT = {"episodes": 40, "gradient_steps": 30, "batch_size": 16, "policy_kwargs": {"net_arch": {"pi": [16], "qf": [4]}}}
# The options that write beside the pools, in two runs: the learners' kept state (with its replay buffer) and the
# distilled averages; and a warm start without a buffer, with alternating updates, the profile scored by games
# (evaluation="episodes") and by a reference learner, whose best responses are staged as well.
WARM_DISTILLED = dict(warm_start=True, keep_replay_buffer=True, average="distilled", distill_kwargs=TINY_FIT)
WARM_EPISODES = dict(warm_start=True, evaluation="episodes", update="alternating", reference_learner="sac")


# -- the child process ----------------------------------------------------------------------------------------------


def kill_self(where: str = "") -> None:
    if where:
        os.write(2, f"killed {where}\n".encode())
    os.kill(os.getpid(), signal.SIGKILL)


def install_kill(stage: str, n: int, name: str = "", save_dir: Path | None = None) -> None:
    """Make this process SIGKILL itself at the ``n``-th call of the stage's function (before or after it)."""
    from sb3_difffp.fictitious_play import executors, pool
    from sb3_difffp.store import run_directory

    calls = [0]

    def wrap(owner: Any, attribute: str, after: bool, counts: Any = lambda *args, **kwargs: True) -> None:
        original = getattr(owner, attribute)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            hit = False
            if counts(*args, **kwargs):
                calls[0] += 1
                hit = calls[0] == n
            if hit and not after:
                kill_self(f"before {attribute}{args!r}")
            result = original(*args, **kwargs)
            if hit and after:
                kill_self(f"after {attribute}{args!r}")
            return result

        setattr(owner, attribute, wrapper)

    def in_run(path: Any, dir_fd: int | None = None) -> bool:
        # The clean-ups remove files through a descriptor of their folder, and only in the run folder.
        return dir_fd is not None or (save_dir is not None and Path(path).is_relative_to(save_dir))

    if stage == "staged":  # after the n-th best response's files and record are staged
        wrap(executors.BestResponseJob, "save_trained", after=True)
    elif stage == "add":  # before the n-th pool addition (n even: between the two players' additions)
        wrap(pool.CheckpointPool, "add", after=False)
    elif stage == "history":  # after the pools' update, before the history's write
        wrap(run_directory.RunDirectory, "write_history", after=False)
    elif stage == "rename":  # inside the n-th atomic rename onto a file called `name`: written, not renamed
        wrap(os, "replace", after=False, counts=lambda source, destination: Path(destination).name == name)
    elif stage == "unlink":  # before the n-th removal of a staged file
        wrap(os, "unlink", after=False, counts=lambda path, dir_fd=None: dir_fd is not None and path.startswith("iteration_"))
    elif stage == "write":  # before the n-th rename or removal in the run folder: every write, one at a time
        wrap(os, "replace", after=False, counts=lambda source, destination: in_run(destination))
        wrap(os, "unlink", after=False, counts=lambda path, dir_fd=None: in_run(path, dir_fd))
    else:
        raise ValueError(stage)


def child(argv: list[str]) -> None:
    import torch as th

    th.set_num_threads(1)
    save_dir, stage, n, name = Path(argv[0]), argv[1], int(argv[2]), argv[3] if len(argv) > 3 else ""
    options = json.loads(argv[4]) if len(argv) > 4 else {}
    install_kill(stage, n, name, save_dir)
    make_run(save_dir, **options).learn()


def run_child(*args: Any, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, str(HERE), *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout
    )


def run_forked(save_dir: Path, stage: str, n: int, name: str = "", **options: Any) -> tuple[int, str]:
    """
    :func:`child` in a forked copy of this process, which has imported everything already (a fresh interpreter
    spends seconds on imports): its exit status as ``subprocess`` gives it (``-9``: killed), and what it said.
    Nothing of the run is shared: the child builds its own FictitiousPlay, as a separate process would.
    """
    said = save_dir.with_name(save_dir.name + ".said")
    pid = os.fork()
    if pid == 0:  # the child: never back into pytest
        status = 1
        try:
            fd = os.open(said, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 2)
            os.dup2(fd, 1)
            install_kill(stage, n, name, save_dir)
            make_run(save_dir, **options).learn()
            status = 0
        finally:
            os._exit(status)
    _, status = os.waitpid(pid, 0)
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status), said.read_text()


# -- what a run folder holds ------------------------------------------------------------------------------------------


def folder_state(save_dir: Path) -> dict[str, Any]:
    """What must not depend on where a run was killed (wall-clock seconds left out): every other byte of its files."""
    history = json.loads((save_dir / "history.json").read_text())
    agents = sorted(path.name for path in (save_dir / "pools").iterdir())
    progress = list(csv.DictReader(io.StringIO((save_dir / "progress.csv").read_text())))
    return {
        "history": [{key: value for key, value in record.items() if key != "seconds"} for record in history],
        "progress": [{key: value for key, value in row.items() if key != "seconds"} for row in progress],
        "manifests": {agent: json.loads((save_dir / "pools" / agent / "manifest.json").read_text()) for agent in agents},
        "run": json.loads((save_dir / "run.json").read_text()),
        "payoffs": json.loads((save_dir / "payoffs.json").read_text()),
        "files": sorted(
            str(path.relative_to(save_dir)) for path in save_dir.rglob("*") if path.is_file() and path.name != "run.lock"
        ),
        "bytes": {
            str(path.relative_to(save_dir)): hashlib.sha256(path.read_bytes()).hexdigest()
            for path in sorted(save_dir.rglob("*"))
            # run.json as a value: its config's keys keep the order the config was given in
            if path.is_file() and path.name not in ("run.lock", "history.json", "progress.csv", "run.json")
        },
        "staging": sorted(path.name for path in (save_dir / "staging").iterdir()),
    }


UNINTERRUPTED: dict[str, dict[str, Any]] = {}


def uninterrupted_state(tmp_path_factory: Any, **options: Any) -> dict[str, Any]:
    """The folder of an uninterrupted run of these options, made once per test session."""
    key = json.dumps(options, sort_keys=True)
    if key not in UNINTERRUPTED:
        save_dir = tmp_path_factory.mktemp("uninterrupted")
        make_run(save_dir, **options).learn()
        UNINTERRUPTED[key] = folder_state(save_dir)
    return UNINTERRUPTED[key]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> dict[str, Any]:
    state = uninterrupted_state(tmp_path_factory)
    assert state["files"] == sorted(
        ["history.json", "payoffs.json", "progress.csv", "run.json"]
        + [f"pools/{agent}/manifest.json" for agent in AGENTS]
        + [f"pools/{agent}/iteration_000{k}.{ext}" for agent in AGENTS for k in (1, 2) for ext in ("json", "safetensors")]
    )
    return state


def kill_and_resume(save_dir: Path, uninterrupted: dict[str, Any], stage: str, n: int, name: str = "", **options: Any) -> None:
    killed = run_child(save_dir, stage, n, name, json.dumps(options))
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    owner = json.loads((save_dir / "run.lock.owner").read_text())  # the dead holder's sidecar is left behind
    assert owner["pid"] != os.getpid()
    resumed = make_run(save_dir, **options).learn()  # the lock of the killed process was released by its death
    assert resumed.iteration == 2
    assert not (save_dir / "run.lock.owner").exists()
    assert folder_state(save_dir) == uninterrupted


FAST_STAGES = [
    ("add", 4, ""),  # between the two players' pool additions of iteration 2
    ("history", 2, ""),  # after iteration 2's pools' update, before its history write
    ("rename", 5, "manifest.json"),  # inside the rename of player_0's manifest of iteration 2: files written, not listed
    ("rename", 3, "payoffs.json"),  # inside the payoff table's rename of iteration 2: its new pairs played, not kept
]
SLOW_STAGES = [
    ("staged", 1, ""),  # after player_0's first best response is staged
    ("staged", 4, ""),  # after both best responses of iteration 2 are staged, before the evaluation
    ("rename", 1, "iteration_0001_profile.json"),  # inside the evaluation's rename
    ("add", 1, ""),  # after iteration 1's evaluation, before the first pool addition
    ("add", 2, ""),  # between the two players' pool additions of iteration 1
    ("rename", 1, "history.json"),  # inside the history's rename of iteration 1
    ("rename", 2, "progress.csv"),  # between history.json and progress.csv of the last iteration
    ("unlink", 2, ""),  # while iteration 1's staged files are removed
]


@pytest.mark.slow
@pytest.mark.parametrize("stage, n, name", FAST_STAGES)
def test_a_run_killed_resumes_as_an_uninterrupted_run(tmp_path, uninterrupted, stage, n, name):
    kill_and_resume(tmp_path, uninterrupted, stage, n, name)


@pytest.mark.slow
@pytest.mark.parametrize("stage, n, name", SLOW_STAGES)
def test_a_run_killed_at_any_stage_resumes_as_an_uninterrupted_run(tmp_path, uninterrupted, stage, n, name):
    kill_and_resume(tmp_path, uninterrupted, stage, n, name)


@pytest.fixture(scope="module")
def uninterrupted_nash(tmp_path_factory) -> dict[str, Any]:
    return uninterrupted_state(tmp_path_factory, weighting="nash")


@pytest.mark.slow
@pytest.mark.parametrize(
    "stage, n, name",
    [
        ("add", 4, ""),  # between the two players' pool additions of iteration 2: player_1's weights not yet rewritten
        ("rename", 3, "payoffs.json"),  # inside the table's rename of iteration 2: its best responses listed, not kept
    ],
)
def test_a_nash_run_killed_resumes_as_an_uninterrupted_run(tmp_path, uninterrupted_nash, stage, n, name):
    kill_and_resume(tmp_path, uninterrupted_nash, stage, n, name, weighting="nash")


THREE_FIRMS = dict(firms=3, weighting="cce")
"""A run of three players: a Cournot market of three firms under the CCE rule, its table of profiles of three members."""


@pytest.mark.slow
@pytest.mark.parametrize(
    "stage, n, name",
    [
        ("add", 5, ""),  # between player_0's and player_1's pool additions of iteration 2 (player_2's not made either)
        ("rename", 3, "payoffs.json"),  # inside the table's first save of iteration 2: 16 of its 19 new profiles played
        ("history", 2, ""),  # after iteration 2's pools' update, before its history write
    ],
)
def test_a_three_player_run_killed_resumes_as_an_uninterrupted_run(tmp_path, tmp_path_factory, stage, n, name):
    uninterrupted = uninterrupted_state(tmp_path_factory, **THREE_FIRMS)
    assert sorted(uninterrupted["manifests"]) == ["player_0", "player_1", "player_2"]
    assert len(uninterrupted["payoffs"]["pairs"]) == 3**3 and uninterrupted["payoffs"]["version"] == 2
    assert all("nash_conv" in record and "cce_gap" in record for record in uninterrupted["history"])
    kill_and_resume(tmp_path, uninterrupted, stage, n, name, **THREE_FIRMS)


# -- every write, warm starts included ------------------------------------------------------------------------------


def kill_forked_and_resume(
    save_dir: Path, uninterrupted: dict[str, Any], stage: str, n: int, name: str = "", **options: Any
) -> bool:
    """
    :func:`kill_and_resume` with the killed run forked from this process; False if the run ended before the kill
    (fewer than ``n`` such calls), after checking that it ended as the uninterrupted run.
    """
    status, said = run_forked(save_dir, stage, n, name, **options)
    if status == 0:
        assert folder_state(save_dir) == uninterrupted
        return False
    assert status == -signal.SIGKILL, said
    resumed = make_run(save_dir, **options).learn()
    assert resumed.iteration == 2, said
    state = folder_state(save_dir)
    assert state == uninterrupted, f"{said}: {differences(state, uninterrupted)}"
    return True


def differences(state: dict[str, Any], expected: dict[str, Any]) -> list[str]:
    """The keys of a folder state (and the files) in which it differs from the expected one, for a message."""
    keys = [key for key in expected if state.get(key) != expected[key]]
    files = sorted(set(state["bytes"]) ^ set(expected["bytes"]))
    files += [path for path in expected["bytes"] if path in state["bytes"] and state["bytes"][path] != expected["bytes"][path]]
    return keys + files


# Around the history record of iteration 2, where the learners' kept states change: the history renamed (the
# states the iteration started from still kept), then player_0's state and player_1's record kept after it, and the
# first removal of a staged file.
FAST_WRITES = [
    ("rename", 2, "history.json", WARM_DISTILLED),
    ("rename", 3, "state.safetensors", WARM_DISTILLED),
    ("rename", 4, "state.record.json", WARM_DISTILLED),
    ("unlink", 18, "", WARM_EPISODES),  # the first of iteration 2 (17 staged files each)
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "stage, n, name, options", FAST_WRITES, ids=[f"{stage}-{n}-{name}" for stage, n, name, _ in FAST_WRITES]
)
def test_a_warm_started_run_killed_around_its_history_resumes_as_an_uninterrupted_run(
    tmp_path, tmp_path_factory, stage, n, name, options
):
    expected = uninterrupted_state(tmp_path_factory, **options)
    assert kill_forked_and_resume(tmp_path / "run", expected, stage, n, name, **options)


# The kills at every write run on cheaper settings than make_run's: best responses (and reference learners) of 8 steps
# that train from the 5th, shorter distillation fits, and hide and seek on a coarser grid for the exact NashConv. Which
# files a run writes, and in which order, does not depend on them (the test checks that a run of make_run's own settings
# writes as often), so every kill point is still there, at a fraction of the cost.
CHEAP_SAC = dict(policy_kwargs=dict(net_arch=[8]), learning_starts=4, batch_size=16, buffer_size=200)
CHEAPER = dict(algo_kwargs=CHEAP_SAC, br_timesteps=8, grid_size=51)
CHEAP_FIT = dict(TINY_FIT, episodes=10, gradient_steps=5)
EVERY_WRITE = [
    ({}, CHEAPER),
    (WARM_DISTILLED, dict(CHEAPER, distill_kwargs=CHEAP_FIT)),
    (WARM_EPISODES, dict(CHEAPER, reference_kwargs=CHEAP_SAC, reference_timesteps=8)),
]


@pytest.mark.slow
@pytest.mark.parametrize("options, cheaper", EVERY_WRITE, ids=["plain", "warm-distilled", "warm-episodes"])
def test_a_run_killed_at_every_write_resumes_as_an_uninterrupted_run(tmp_path, tmp_path_factory, options, cheaper):
    # Every rename and removal in the run folder, one kill each, until the run ends before the kill.
    cheap = {**options, **cheaper}
    expected = uninterrupted_state(tmp_path_factory, **cheap)
    n = 1
    while kill_forked_and_resume(tmp_path / f"write_{n:03d}", expected, "write", n, **cheap):
        n += 1
    assert n > 40  # every write of both iterations was a kill point
    # make_run's own settings make as many writes: a run of them is killed at the last, and ends before one more.
    status, said = run_forked(tmp_path / "last", "write", n - 1, **options)
    assert status == -signal.SIGKILL, said
    status, said = run_forked(tmp_path / "after_the_last", "write", n, **options)
    assert status == 0, said


# -- two writers ----------------------------------------------------------------------------------------------------

CONFIG = dict(TINY_SAC_CONFIG, n_iterations=2)  # make_run's settings, as a config

WAITING_CHILD = """
import sys, time
from pathlib import Path
from sb3_difffp import cli
from sb3_difffp.fictitious_play import pool

ready, go = Path(sys.argv[3]), Path(sys.argv[4])
add = pool.CheckpointPool.add

def waiting_add(self, *args, **kwargs):  # the first pool addition waits for the test's signal, the lock held
    if not ready.exists():
        ready.write_text("")
        while not go.exists():
            time.sleep(0.05)
    return add(self, *args, **kwargs)

pool.CheckpointPool.add = waiting_add
sys.exit(cli.main(["fp", sys.argv[1], "--out", sys.argv[2]]))
"""


@pytest.mark.slow
def test_a_second_writer_is_refused_at_once_and_the_first_ends_as_alone(tmp_path, capsys):
    from sb3_difffp import cli
    from sb3_difffp.experiments import run_experiment

    config = tmp_path / "config.yml"
    config.write_text(yaml.safe_dump(CONFIG))
    out, ready, go = tmp_path / "out", tmp_path / "ready", tmp_path / "go"
    first = subprocess.Popen(
        [sys.executable, "-c", WAITING_CHILD, str(config), str(out), str(ready), str(go)],
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()
            time.sleep(0.05)
        capsys.readouterr()
        start = time.monotonic()
        assert cli.main(["fp", str(config), "--out", str(out)]) == 2
        assert time.monotonic() - start < 30  # at once: it does not wait for the first writer
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1, err
        assert err.startswith(f"sb3-difffp fp: {out / 'seed0'} is in use: process {first.pid} on ")
        assert "run.lock" in err
    finally:
        go.write_text("")
        _, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    alone = tmp_path / "alone"
    run_experiment(CONFIG, alone)
    assert folder_state(out / "seed0") == folder_state(alone / "seed0"), differences(
        folder_state(out / "seed0"), folder_state(alone / "seed0")
    )


@pytest.mark.slow
def test_a_killed_holder_leaves_the_folder_usable(tmp_path):
    from sb3_difffp.store.run_directory import RunDirectory

    script = "import os, signal, sys\nfrom sb3_difffp.store.run_directory import RunDirectory\n"
    script += "with RunDirectory(sys.argv[1]).lock():\n    os.kill(os.getpid(), signal.SIGKILL)\n"
    killed = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, timeout=60)
    assert killed.returncode == -signal.SIGKILL
    assert (tmp_path / "run.lock.owner").exists()
    with RunDirectory(tmp_path).lock():
        assert json.loads((tmp_path / "run.lock.owner").read_text())["pid"] == os.getpid()
    assert not (tmp_path / "run.lock.owner").exists()


# -- a changed folder is refused --------------------------------------------------------------------------------------


@pytest.fixture
def finished(tmp_path) -> Path:
    """A finished run of one iteration of the uninterrupted run's settings."""
    save_dir = tmp_path / "run"
    make_run(save_dir, n_iterations=1).learn()
    return save_dir


def test_a_deleted_manifest_is_refused(finished):
    (finished / "pools" / "player_1" / "manifest.json").unlink()
    with pytest.raises(ValueError, match=r"manifest .*player_1.manifest\.json is missing, but .*history\.json records 1"):
        make_run(finished)
    assert not (finished / "pools" / "player_1" / "manifest.json").exists()  # no new pool written in its place


def test_an_edited_weight_is_refused(finished):
    from sb3_difffp.store import ManifestError

    path = finished / "pools" / "player_0" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["members"][1]["weight"] = 50.0
    path.write_text(json.dumps(manifest))
    with pytest.raises(ManifestError, match=rf"{path}.* not those of the weighting rule fictitious"):
        make_run(finished)


def test_a_dropped_member_is_refused(finished):
    make_run(finished).learn()  # two iterations
    path = finished / "pools" / "player_0" / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["members"][1]
    manifest["members"][1]["weight"] = 1.0  # the weights of one best response, so that the count is what is refused
    path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=rf"{path} lists the iterations \[0, 2\]"):
        make_run(finished)


def test_other_settings_are_refused_by_name(finished):
    with pytest.raises(ValueError, match=r"other settings: eval_episodes 4 \(this run: 5\)\. Resume"):
        make_run(finished, eval_episodes=5)
    kwargs = dict(policy_kwargs=dict(net_arch=[8]), learning_starts=10, batch_size=16, buffer_size=200)
    with pytest.raises(ValueError, match=r"algo_kwargs of 'player_0': learning_starts 20 \(this run: 10\); .*player_1"):
        make_run(finished, algo_kwargs=kwargs)
    with pytest.raises(ValueError, match=r"br_timesteps 40 \(this run: 'test_fault_injection:budget'\)"):
        make_run(finished, br_timesteps=budget)
    with pytest.raises(ValueError, match=r"opponent_sampling 'episode' \(this run: 'step'\)"):
        make_run(finished, opponent_sampling="step")
    # What does not decide the results may change, and n_iterations may grow.
    make_run(finished, n_iterations=2, verbose=0, torch_threads=None, progress_bar=False).learn()


def test_a_fingerprint_without_a_setting_is_refused_naming_it(finished):
    """No setting is assumed at a default: a fingerprint that lacks one was changed, or made by other code."""
    make_run(finished, n_iterations=1).learn()
    run_file = finished / "run.json"
    settings = json.loads(run_file.read_text())
    for key in ("opponent_sampling", "random_prefill"):
        del settings["fingerprint"][key]
    run_file.write_text(json.dumps(settings))
    with pytest.raises(ValueError, match=r"opponent_sampling '<unset>' \(this run: 'episode'\); random_prefill '<unset>'"):
        make_run(finished).learn()


def budget(k: int) -> int:
    return 40


class Opaque:
    def __init__(self, rate: float):
        self.rate = rate


def test_the_fingerprint_renders_settings_stably():
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import LinearSchedule
    from torch import nn

    from sb3_difffp.store.fingerprint import stable

    kwargs = {
        "policy_kwargs": {"net_arch": (8, 8), "activation_fn": nn.ReLU},
        "learning_rate": LinearSchedule(3e-4, 0.0, 1.0),
        "action_noise": NormalActionNoise(np.zeros(2), 0.1 * np.ones(2)),
        "gamma": np.float32(0.5),
        "schedule": budget,
        "opaque": Opaque(0.25),
        "train_freq": (1, "step"),
    }
    assert stable(kwargs) == {
        "action_noise": "NormalActionNoise(mu=[0. 0.], sigma=[0.1 0.1])",
        "gamma": 0.5,
        "learning_rate": "LinearSchedule(start=0.0003, end=0.0, end_fraction=1.0)",
        "opaque": {"class": "test_fault_injection:Opaque", "attributes": {"rate": 0.25}},
        "policy_kwargs": {"activation_fn": "torch.nn.modules.activation:ReLU", "net_arch": [8, 8]},
        "schedule": "test_fault_injection:budget",
        "train_freq": [1, "step"],
    }
    assert stable(object()) == "<object object>"  # no memory address: the same in every process


def test_a_run_file_without_its_fingerprint_is_refused_naming_it(finished):
    run_file = finished / "run.json"
    settings = json.loads(run_file.read_text())
    settings.pop("fingerprint")
    run_file.write_text(json.dumps(settings))
    with pytest.raises(ValueError, match=rf"{run_file} has no fingerprint"):
        make_run(finished)


@pytest.mark.slow
def test_readers_take_the_last_completed_iteration_and_never_staging(tmp_path, uninterrupted):
    from sb3_difffp.experiments.runs import Run

    killed = run_child(tmp_path, "add", 4)  # player_0's pool holds iteration 2, the history does not
    assert killed.returncode == -signal.SIGKILL
    copy = tmp_path.parent / (tmp_path.name + "_copy")
    shutil.copytree(tmp_path, copy)
    for path in (copy / "staging").iterdir():
        path.write_bytes(b"not what a reader may read")
    from sb3_difffp.experiments import load_config

    config = load_config({"game": "hide_and_seek", "algo": "sac", "n_iterations": 2, "br_timesteps": 40})  # its rule
    run = Run("killed", config, [copy])
    for agent in AGENTS:
        assert run.average_policy(copy, agent, seed=0).member_ids.tolist() == [1]  # iteration 1's best response alone
    assert len(run.histories()[0]) == 1


if __name__ == "__main__":
    child(sys.argv[1:])


def test_config_yml_is_compared_and_written_under_a_lock(tmp_path, monkeypatch, capsys):
    # Another start holds config.lock (writing config.yml): this one waits, then refuses in one line, writing nothing.
    import filelock

    from sb3_difffp import cli
    from sb3_difffp.store import experiment_directory

    monkeypatch.setattr(experiment_directory, "CONFIG_LOCK_TIMEOUT", 0.2)
    config = tmp_path / "config.yml"
    config.write_text(yaml.safe_dump(CONFIG))
    out = tmp_path / "out"
    out.mkdir()
    holder = filelock.FileLock(out / "config.lock")
    with holder:
        assert cli.main(["fp", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "config.lock" in err and "another start is writing" in err, err
    assert not (out / "config.yml").exists() and not (out / "seed0").exists()
