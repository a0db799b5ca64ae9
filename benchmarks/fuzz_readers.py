"""
Fuzzing of every reader of a config or a run folder, and of every value of a config.

Each reader is handed files mutated from those of a finished run (cut short, bits flipped, bytes and tokens inserted,
spans deleted or repeated, two files spliced, numbers made huge, values nested deeply, any JSON value replaced by one
of another kind, invalid UTF-8, NUL bytes): it must load the file or refuse it with one of the package's errors, in
one line that names the file, within :data:`CPU_LIMIT` seconds of CPU (and :data:`WALL_LIMIT` of wall time, on a
shared machine). Each key and hyperparameter of the shipped fictitious-play configs (``zoo_configs/fp/*.yml``), and
each keyword argument of the learners' constructors, is given values of the wrong kind: ``sb3-difffp fp`` must
refuse the config in one line before it writes anything, or run it (on a tiny budget).

    nice -n 10 python benchmarks/fuzz_readers.py --seconds 600 --out benchmarks/results/fuzz_readers.json

runs as many cases as fit in ``--seconds`` of its own CPU time (one core; on a shared machine the wall time is longer),
prints the cases per reader, the exceptions seen and the time, and exits with status 1 if a case failed (the first
failures are printed, each with the input that made it). ``tests/test_fuzz.py`` runs some thousands of these cases by
default, and the campaign under the ``slow`` marker.
"""

import argparse
import contextlib
import copy
import hashlib
import io
import json
import os
import random
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
FP_CONFIGS = ROOT / "zoo_configs" / "fp"

CPU_LIMIT = 1.0
"""The most seconds of CPU a reader may take on one case."""
GAME_CPU_LIMIT = 5.0
"""The most seconds of CPU a config's reader may take: it builds the config's game once (racing's takes about 1 s)."""
WALL_LIMIT = 20.0
"""Seconds of wall time after which a case is taken for a hang (the machine is shared: CPU time is the bound)."""
CONFIG_CPU_LIMIT = 120.0
"""Seconds of CPU after which ``sb3-difffp fp`` on a tiny budget is taken for a hang (it takes a few, 30 at most)."""
CONFIG_WALL_LIMIT = 1200.0
"""Seconds of wall time after which it is taken for a blocked one: ten times its CPU bound, since a loaded machine
gives a case a fifth of a core or less (the CPU bound is what says it runs too long)."""
MEMORY_HEADROOM = 6 * 2**30
"""The address space a config case may take beyond the process's own: a value that asks for more fails at once."""

# -- mutations -------------------------------------------------------------------------------------------------------

JSON_TOKENS = (
    b'"',
    b"\\",
    b'\\"',
    b"[",
    b"]",
    b"{",
    b"}",
    b",",
    b":",
    b"null",
    b"true",
    b"false",
    b"-",
    b"-0",
    b"1e999",
    b"-1e999",
    b"1e-999",
    b"NaN",
    b"Infinity",
    b"-Infinity",
    b"9" * 400,
    b"1" * 4301,
    b"0.5",
    b"\\u0000",
    b"\\ud800",
    b"\\udfff",
    b"\\u",
    b"\n",
    b"\t",
    b"\r",
    b" ",
    b"/",
    b"../",
    b'"__class__"',
    b'"__tuple__"',
    b'{"__class__": "os:system"}',
    b'"format": 1, ',
)
YAML_TOKENS = (
    b"&a ",
    b"*a",
    b"&a [1, 2]\nb: *a",
    b"!!python/object/apply:os.system ['true']",
    b"!!python/name:os.system",
    b"!!binary ",
    b"!!float ",
    b"!!int ",
    b"!!str ",
    b"!!set ",
    b"!!timestamp 2001-13-45",
    b"2001-02-30",
    b"<<: ",
    b"<<: {n_iterations: 3}",
    b"? ",
    b"- ",
    b"---\n",
    b"...\n",
    b"%YAML 1.1\n",
    b"%TAG ! tag:x,2000:\n",
    b"~",
    b"|\n",
    b">\n",
    b"#",
    b"!",
    b"@",
    b"`",
    b"'",
    b": ",
    b"\n  ",
    b"\n- ",
    b"0x",
    b"0o",
    b"1_000",
    b".inf",
    b"-.inf",
    b".nan",
    b"yes",
    b"off",
    b"1e6",
    b"1.0e+30",
    b"9" * 5000,
    b"n_iterations: 5\n",
    b"game: mpe_adversary\n",
    b"game: sb3_difffp.common.io:os.system\n",
    b"algo: os:system\n",
    *JSON_TOKENS,
)
INVALID_UTF8 = (
    b"\xff",
    b"\xfe",
    b"\x80",
    b"\xc3",
    b"\xc3\x28",
    b"\xed\xa0\x80",
    b"\xc0\xaf",
    b"\xf8\x88\x80\x80\x80",
    b"\xe2\x82",
)
WRONG_VALUES: tuple[Any, ...] = (
    None,
    True,
    False,
    0,
    -1,
    1,
    2.5,
    -2.5,
    1e308,
    float("nan"),
    float("inf"),
    -float("inf"),
    10**400,
    -(10**30),
    "",
    "x",
    "\x00",
    "../x",
    "a" * 5000,
    "0" * 64,
    "uniform:0",
    "os:system",
    [],
    {},
    [None],
    [1, 2, 3],
    {"": None},
    {"__class__": "os:system"},
    {"__tuple__": [1]},
    [[[[]]]],
)
"""Values of every JSON kind, and the edges of each: what a key is given in place of its own value."""


def deeply_nested(depth: int, kind: str = "list") -> bytes:
    """A JSON (and YAML flow) document nested ``depth`` levels deep."""
    if kind == "list":
        return b"[" * depth + b"]" * depth
    return b'{"a": ' * depth + b"0" + b"}" * depth


def _positions(rng: random.Random, data: bytes) -> int:
    return rng.randrange(len(data) + 1)


def _span(rng: random.Random, data: bytes) -> tuple[int, int]:
    start = rng.randrange(len(data) + 1)
    return start, min(len(data), start + rng.choice((1, 2, 4, 16, 64, 1024)))


def mutate_bytes(rng: random.Random, data: bytes, others: list[bytes], tokens: tuple[bytes, ...] = JSON_TOKENS) -> bytes:
    """One byte-level mutation of ``data``: ``others`` are valid files to splice in, ``tokens`` what to insert."""
    roll = rng.randrange(14)
    if not data:
        return rng.choice(tokens)
    if roll == 0:  # cut short
        return data[: rng.randrange(len(data))]
    if roll == 1:  # bits flipped
        out = bytearray(data)
        for _ in range(rng.choice((1, 1, 2, 8))):
            out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
        return bytes(out)
    if roll == 2:  # a byte set to anything
        out = bytearray(data)
        out[rng.randrange(len(out))] = rng.randrange(256)
        return bytes(out)
    if roll in (3, 4, 5):  # a token inserted, or put in place of a span
        at, end = _span(rng, data) if roll == 5 else (_positions(rng, data),) * 2
        return data[:at] + rng.choice(tokens) + data[end:]
    if roll == 6:  # random bytes inserted
        at = _positions(rng, data)
        return data[:at] + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 17))) + data[at:]
    if roll == 7:  # a span deleted
        start, end = _span(rng, data)
        return data[:start] + data[end:]
    if roll == 8:  # a span repeated
        start, end = _span(rng, data)
        at = _positions(rng, data)
        return data[:at] + data[start:end] * rng.choice((1, 2, 100)) + data[at:]
    if roll == 9:  # two valid files spliced
        other = rng.choice(others) if others else data
        return data[: _positions(rng, data)] + other[rng.randrange(len(other) + 1) :]
    if roll == 10:  # a huge number in place of a digit
        digits = [i for i, byte in enumerate(data) if 48 <= byte <= 57]
        at = rng.choice(digits) if digits else _positions(rng, data)
        huge = rng.choice((b"9" * 20, b"9" * 400, b"9" * 4300, b"1" * 5000, b"1e999", b"1e308", b"-0", b"1.0e+400"))
        return data[:at] + huge + data[at + 1 :]
    if roll == 11:  # deep nesting
        at = _positions(rng, data)
        depth = rng.choice((63, 64, 65, 200, 10_000, 100_000))
        return (
            data[:at]
            + (deeply_nested(depth, rng.choice(("list", "object"))) if rng.random() < 0.5 else b"[" * depth)
            + data[at:]
        )
    if roll == 12:  # invalid UTF-8
        at = _positions(rng, data)
        return data[:at] + rng.choice(INVALID_UTF8) + data[at:]
    at = _positions(rng, data)  # NUL bytes
    return data[:at] + b"\x00" * rng.choice((1, 1, 8)) + data[at + rng.randrange(2) :]


def _paths(value: Any, prefix: tuple = ()) -> Iterator[tuple]:
    """Every path of a JSON value (keys and indices from the root), the root first."""
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _paths(item, (*prefix, index))


def _get(value: Any, path: tuple) -> Any:
    for part in path:
        value = value[part]
    return value


def replaced(value: Any, path: tuple, new: Any) -> Any:
    """A deep copy of ``value`` with the value at ``path`` replaced by ``new`` (``...``: removed)."""
    return _put(copy.deepcopy(value), path, copy.deepcopy(new))


def _put(tree: Any, path: tuple, new: Any) -> Any:
    """``tree`` with the value at ``path`` replaced by ``new`` (``...``: removed), in place; the new root."""
    if not path:
        return new
    parent = _get(tree, path[:-1])
    if new is ...:
        del parent[path[-1]]
    else:
        parent[path[-1]] = new
    return tree


def leaf_paths(value: Any) -> list[tuple]:
    """Every path of a JSON value but the root's."""
    return list(_paths(value))[1:]


def mutate_tree(rng: random.Random, tree: Any, paths: list[tuple]) -> Any:
    """
    One structural mutation of a parsed JSON or YAML value, in place: the value at one of ``paths`` replaced by one of
    another kind, removed, nested deeply, repeated, another node put there, a key added beside it, a number pushed to an
    edge. A path that an earlier mutation removed changes nothing.

    :return: the new root
    """
    try:
        return _mutated(rng, tree, paths)
    except (KeyError, IndexError, TypeError, OverflowError):  # a path an earlier mutation removed; a number too large
        return tree


def _mutated(rng: random.Random, tree: Any, paths: list[tuple]) -> Any:
    path = rng.choice(paths)
    current = _get(tree, path)
    roll = rng.randrange(8)
    if roll <= 2 or not path:
        return _put(tree, path, copy.deepcopy(rng.choice(WRONG_VALUES)))
    if roll == 3:
        return _put(tree, path, ...)
    if roll == 4:  # another node of the same document in its place (values of plausible shapes, wrong places)
        return _put(tree, path, copy.deepcopy(_get(tree, rng.choice(paths))))
    if roll == 5:
        for _ in range(rng.choice((10, 62, 63, 64, 70))):
            current = [current]
        return _put(tree, path, current)
    if roll == 6:  # a key added beside it, or the value repeated
        parent = _get(tree, path[:-1])
        if isinstance(parent, dict):
            key = rng.choice(("x", "__class__", "__tuple__", "", "format", "version", f"{path[-1]}_"))
            return _put(tree, (*path[:-1], key), copy.deepcopy(rng.choice(WRONG_VALUES)))
        return _put(tree, path, [current] * rng.choice((2, 1000)))
    if isinstance(current, (int, float)) and not isinstance(current, bool):  # a number pushed to an edge
        edge = rng.choice((-current, current * 10**30, current + 0.5, 10**4000, 2**63, 2**64, -(2**63) - 1, 1e-320))
        return _put(tree, path, edge)
    return _put(tree, path, copy.deepcopy(rng.choice(WRONG_VALUES)))


def dump_json(value: Any, rng: random.Random | None = None) -> bytes:
    """JSON as the package writes it (``NaN`` and ``Infinity`` included, as Python's json does)."""
    indent = 2 if rng is None or rng.random() < 0.5 else None
    return json.dumps(value, indent=indent).encode()


def dump_yaml(value: Any) -> bytes:
    """YAML as ``yaml.safe_dump`` writes it (with libyaml's emitter where PyYAML has it: a tenth of the time)."""
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(value, Dumper=dumper, sort_keys=False).encode()


class Mutator:
    """
    Seeded mutations of valid files: byte-level ones (:func:`mutate_bytes`, stacked one to three deep) for any file, and
    for a JSON or YAML file structural ones too (:func:`mutate_tree`).

    :param seed: the seed of every choice
    :param originals: the valid files, by kind, that splices take their second part from
    """

    def __init__(self, seed: int, originals: dict[str, list[bytes]]):
        self.rng = random.Random(seed)
        self.originals = originals
        self._parsed: dict[bytes, tuple[str, list[tuple]]] = {}

    def _tree(self, data: bytes, kind: str) -> tuple[Any, list[tuple]]:
        """A fresh copy of the document ``data`` holds, and its paths (the document parsed once, copied through JSON)."""
        if data not in self._parsed:
            tree = json.loads(data) if kind == "json" else yaml.safe_load(data)
            self._parsed[data] = (json.dumps(tree), list(_paths(tree)))
        text, paths = self._parsed[data]
        return json.loads(text), paths

    def __call__(self, data: bytes, kind: str) -> bytes:
        rng = self.rng
        if kind in ("json", "yaml") and rng.random() < 0.4:
            tree, paths = self._tree(data, kind)
            for _ in range(rng.choice((1, 1, 2, 3))):
                tree = mutate_tree(rng, tree, paths)
            try:
                out = dump_json(tree, rng) if kind == "json" else dump_yaml(tree)
            except (ValueError, TypeError, RecursionError, yaml.YAMLError):
                out = data
            return out if rng.random() < 0.7 else mutate_bytes(rng, out, self.originals.get(kind, []), self._tokens(kind))
        out = data
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            out = mutate_bytes(rng, out, self.originals.get(kind, []), self._tokens(kind))
        return out

    @staticmethod
    def _tokens(kind: str) -> tuple[bytes, ...]:
        return YAML_TOKENS if kind in ("yaml", "text") else JSON_TOKENS


# -- the run folders --------------------------------------------------------------------------------------------------

FIXTURE_CONFIG: dict[str, Any] = {
    "game": "hide_and_seek",
    "algo": "td3",
    "hyperparams": {"learning_starts": 20, "buffer_size": 200, "policy_kwargs": "dict(net_arch=[8])"},
    "n_iterations": 2,
    "br_timesteps": 40,
    "eval_episodes": 3,
    "warm_start": True,
    "keep_replay_buffer": True,
    "average": "distilled",
    "distill_kwargs": {
        "episodes": 4,
        "gradient_steps": 2,
        "batch_size": 8,
        "policy_kwargs": {"net_arch": {"pi": [8], "qf": [4]}, "n_diffusion_steps": 2},
    },
    "seeds": [0],
}
"""A run that writes every kind of file a run folder holds (warm starts with the replay buffer, a distilled average)."""


def make_fixture(folder: Path) -> Path:
    """
    ``folder/results``, the results folder of :data:`FIXTURE_CONFIG` (two iterations), ``folder/pyrun``, its seed
    folder alone, as the ``save_dir`` of a run made from Python (its config read from ``run.json``), and
    ``folder/staged``, a best response of the third iteration as a run stages it (its files and record, with its
    learner state).

    :return: ``folder``
    """
    from sb3_difffp.experiments import run_experiment

    run_experiment(FIXTURE_CONFIG, folder / "results")
    shutil.copytree(folder / "results" / "seed0", folder / "pyrun")
    (folder / "staged").mkdir()
    job = staged_job(folder)
    job.save_trained(_learner(folder), job._opponent_hashes())
    return folder


def staged_job(work: Path) -> Any:
    """The job of ``work/staged``'s best response: player 1's of iteration 3, against player 0's pool of the results."""
    from sb3_difffp.fictitious_play.executors import BestResponseJob

    algo = type(_learner(work))
    return BestResponseJob(
        env_fn=None,  # type: ignore[arg-type]
        agent="player_1",
        algo=algo,
        policy="MlpPolicy",
        algo_kwargs={},
        seed=11,
        timesteps=40,
        opponent_pool=work / POOL,
        n_envs=1,
        path=work / "staged" / "iteration_0003_player_1",
        iteration=2,
        save_state=True,
        keep_replay_buffer=True,
    )


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _record_digest(record: str, locate: Callable[[Any], dict[str, Any]], key: str) -> Callable[[Path, bytes], None]:
    """After a file is written: put its digest under ``key`` of the JSON ``record`` (where ``locate`` finds it)."""

    def fix(work: Path, data: bytes) -> None:
        path = work / record
        document = json.loads(path.read_bytes())
        locate(document)[key] = _digest(data)
        path.write_text(json.dumps(document, indent=2))

    return fix


# -- the readers ------------------------------------------------------------------------------------------------------

SEED = "results/seed0"
POOL = f"{SEED}/pools/player_0"
KEPT = f"{SEED}/learners/player_0"
DISTILLED = f"{SEED}/distilled/player_0"


@dataclass
class Reader:
    """
    A reader of one file of a run folder or a config, and what it may raise.

    :param name: how the report names it
    :param target: the file mutated, relative to the work folder
    :param kind: what the file is (``json``, ``yaml``, ``safetensors``, ``text``): which mutations apply
    :param read: reads the work folder's files (anything it returns is a load)
    :param expensive: rebuilds policies or runs the command: fewer cases
    :param after_write: called with the mutated bytes once the file is written (a digest recorded where the file is
        listed, so that the file's content is read rather than refused by its digest)
    :param names: the files (relative to the work folder) an error may name in place of ``target``
    :param errors: the exception types it may raise (each one line, naming the file)
    :param fresh: the reader writes in the folder (a resume): the work folder is copied again for each case
    :param phrases: texts an error may hold in place of a file's name (a run named by its folder's name)
    """

    name: str
    target: str
    kind: str
    read: Callable[[Path], Any]
    expensive: bool = False
    after_write: Callable[[Path, bytes], None] | None = None
    names: tuple[str, ...] = ()
    errors: tuple[type[BaseException], ...] = (ValueError, OSError)
    fresh: bool = False
    phrases: tuple[str, ...] = ()


def _pool_read(work: Path) -> Any:
    from sb3_difffp.fictitious_play import CheckpointPool
    from sb3_difffp.store import StoredPool

    StoredPool.read(work / POOL)
    return CheckpointPool.load(work / POOL, weighting="fictitious")


def _history_read(work: Path) -> Any:
    from sb3_difffp.experiments.plots import check_drawable
    from sb3_difffp.store import RunDirectory, StoredPool
    from sb3_difffp.store.checks import check_progress

    run = RunDirectory(work / SEED)
    history = run.read_history()
    check_drawable(history, str(run.history_file))
    pools = {agent: StoredPool.read(run.pool(agent)) for agent in ("player_0", "player_1")}
    check_progress(run, ["player_0", "player_1"], None, pools, history)
    return history


def _plot_read(work: Path) -> Any:
    from sb3_difffp.experiments import load_runs
    from sb3_difffp.experiments.plots import check_finished, curves

    runs = load_runs([str(work / "results")])
    check_finished(runs)
    return [curves(run, "exploitability") for run in runs]


def _run_file_read(work: Path) -> Any:
    from sb3_difffp.experiments.runs import load_run
    from sb3_difffp.store import RunDirectory

    run = RunDirectory(work / "pyrun")
    run.read_run()
    run.refuse_foreign()
    return load_run(work / "pyrun")


def _payoffs_read(work: Path) -> Any:
    from sb3_difffp.fictitious_play.payoffs import PayoffTable
    from sb3_difffp.store import StoredPayoffs, StoredPool

    path = work / SEED / "payoffs.json"
    StoredPayoffs.load(path)
    table = PayoffTable.open(path, ["player_0", "player_1"], 3, 0, False)
    for agent in ("player_0", "player_1"):
        pool = StoredPool.read(work / SEED / "pools" / agent)
        table.check_pool(agent, pool.member_ids())
        table.block(agent, len(pool), len(pool))
    return table.missing()


def _member_read(work: Path) -> Any:
    from sb3_difffp.store import StoredPool

    return StoredPool.read(work / POOL).policy(1)


def _members_of(document: Any) -> dict[str, Any]:
    return document["members"][1]


def _kept_hash(work: Path) -> str:
    return json.loads((work / POOL / "manifest.json").read_bytes())["members"][2]["param_hash"]


def _kept_record_read(work: Path) -> Any:
    from sb3_difffp.store.learner_state import kept_learner_state

    return kept_learner_state(work / KEPT, 2, _KEPT_HASH.setdefault(str(work), _kept_hash(work)))


_KEPT_HASH: dict[str, str] = {}
_LEARNERS: dict[str, Any] = {}


def _learner(work: Path) -> Any:
    """A learner of the fixture's player 0, as a warm start builds it (rebuilt every 200 loads: a load may change it)."""
    key = str(work)
    model, uses = _LEARNERS.get(key, (None, 0))
    if model is None or uses >= 200:
        from sb3_difffp.experiments import load_config
        from sb3_difffp.experiments.running import learner_kwargs
        from sb3_difffp.fictitious_play.preflight import SpacesEnv
        from sb3_difffp.fictitious_play.sharing import policy_spaces

        config = load_config(FIXTURE_CONFIG)
        algos, kwargs = learner_kwargs(config)
        env = SpacesEnv(*policy_spaces(config.env_fn()(), "player_0"))
        model, uses = algos["player_0"]("MlpPolicy", env, seed=0, **kwargs["player_0"]), 0
    _LEARNERS[key] = (model, uses + 1)
    return model


def _kept_state_read(work: Path) -> Any:
    from sb3_difffp.store.learner_state import KEPT_STATE_RECORD, kept_learner_state, load_learner_state

    files = kept_learner_state(work / KEPT, 2, _KEPT_HASH.setdefault(str(work), _kept_hash(work)))
    return load_learner_state(_learner(work), work / KEPT, files, str(work / KEPT / KEPT_STATE_RECORD))


def _staged_read(work: Path) -> Any:
    """A resumed iteration's read of a staged best response: its record, its policy, then its learner state's files."""
    from sb3_difffp.fictitious_play.executors import staged_learner_state

    job = staged_job(work)
    policy = job.load_trained()
    return policy, staged_learner_state(job.path)


def _distilled_record_read(work: Path) -> Any:
    from sb3_difffp.store.distilled import read_distilled_record

    return read_distilled_record(work / DISTILLED, 1)


def _distilled_read(work: Path) -> Any:
    from sb3_difffp.store.distilled import load_distilled

    return load_distilled(work / DISTILLED, 1)


def _average_read(work: Path) -> Any:
    from sb3_difffp.experiments.runs import load_run

    run = load_run(work / "results")
    mixture = run.average_policy(run.seed_dirs[0], "player_0", 0)
    distilled = run.average_policy(run.seed_dirs[0], "player_0", 0, average="distilled")
    return mixture, distilled


def _config_read(work: Path) -> Any:
    from sb3_difffp.experiments import load_config
    from sb3_difffp.experiments.runs import load_run

    load_config(work / "results" / "config.yml")
    return load_run(work / "results")


def _zoo_config_reader(name: str) -> Callable[[Path], Any]:
    def read(work: Path) -> Any:
        from sb3_difffp.experiments import load_config

        return load_config(work / "configs" / name)

    return read


def _resume_read(work: Path) -> Any:
    """``sb3-difffp fp`` on the folder, which it resumes (it has all its iterations: it checks and reads, then ends)."""
    from sb3_difffp.cli import main

    config = work / "resume.yml"
    if not config.exists():
        config.write_text(yaml.safe_dump(FIXTURE_CONFIG))
    stderr = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(stderr):
        status = main(["fp", str(config), "--out", str(work / "results"), "--verbose", "0", "--no-progress-bar"])
    if status != 0:
        raise CommandRefusal(stderr.getvalue(), status)
    return status


class CommandRefusal(ValueError):
    """What ``sb3-difffp`` printed when it refused (exit status 2), to be checked as an error's message."""

    def __init__(self, stderr: str, status: int):
        super().__init__(stderr.rstrip("\n"))
        self.status = status


def key_value_read(text: str) -> Any:
    """``KEY:VALUE`` as the options of ``tournament`` and ``exploitability`` read it (``--env-kwargs``)."""
    from sb3_difffp.cli.arguments import _key_value

    return _key_value(text)


def readers() -> list[Reader]:
    """Every reader, by the file it reads."""
    member = _record_digest(f"{POOL}/manifest.json", _members_of, "arguments_sha256")
    weights = _record_digest(f"{POOL}/manifest.json", _members_of, "weights_sha256")
    distilled_arguments = _record_digest(f"{DISTILLED}/iteration_0001.record.json", lambda d: d, "arguments_sha256")
    distilled_weights = _record_digest(f"{DISTILLED}/iteration_0001.record.json", lambda d: d, "weights_sha256")
    state_json = _record_digest(f"{KEPT}/state.record.json", lambda d: d, "state_arguments_sha256")
    state_tensors = _record_digest(f"{KEPT}/state.record.json", lambda d: d, "state_sha256")
    found = [
        Reader("history.json (read, plot check, resume check)", f"{SEED}/history.json", "json", _history_read),
        # An empty history is a run with nothing to plot yet, which plot says naming the run (by its folder's name).
        Reader("history.json (plot)", f"{SEED}/history.json", "json", _plot_read, phrases=("results: no finished iteration",)),
        Reader("run.json (a run made from Python)", "pyrun/run.json", "json", _run_file_read),
        Reader("manifest.json", f"{POOL}/manifest.json", "json", _pool_read),
        Reader("payoffs.json", f"{SEED}/payoffs.json", "json", _payoffs_read),
        Reader("member arguments (.json)", f"{POOL}/iteration_0001.json", "json", _member_read, True, member),
        Reader(
            "member weights (.safetensors)", f"{POOL}/iteration_0001.safetensors", "safetensors", _member_read, True, weights
        ),
        Reader("kept learner state record", f"{KEPT}/state.record.json", "json", _kept_record_read),
        # A kept state's messages name its record, which lists both files.
        Reader(
            "kept learner state (.json)",
            f"{KEPT}/state.json",
            "json",
            _kept_state_read,
            True,
            state_json,
            names=(f"{KEPT}/state.record.json",),
        ),
        Reader(
            "kept learner state (.safetensors)",
            f"{KEPT}/state.safetensors",
            "safetensors",
            _kept_state_read,
            True,
            state_tensors,
            names=(f"{KEPT}/state.record.json",),
        ),
        Reader("distilled record", f"{DISTILLED}/iteration_0001.record.json", "json", _distilled_record_read),
        Reader("staged best response record", "staged/iteration_0003_player_1.record.json", "json", _staged_read, True),
        Reader(
            "distilled arguments (.json)",
            f"{DISTILLED}/iteration_0001.json",
            "json",
            _distilled_read,
            True,
            distilled_arguments,
        ),
        Reader(
            "distilled weights (.safetensors)",
            f"{DISTILLED}/iteration_0001.safetensors",
            "safetensors",
            _distilled_read,
            True,
            distilled_weights,
        ),
        Reader("config.yml of a results folder", "results/config.yml", "yaml", _config_read),
        # A file that disagrees with another is refused naming the one the check reads last: any file of the run. The
        # average after the last iteration is read (its distilled record is that of iteration 2).
        Reader("average policies (history.json)", f"{SEED}/history.json", "json", _average_read, True, names=(SEED,)),
        Reader("average policies (manifest.json)", f"{POOL}/manifest.json", "json", _average_read, True, names=(SEED,)),
        Reader(
            "average policies (distilled record)",
            f"{DISTILLED}/iteration_0002.record.json",
            "json",
            _average_read,
            True,
            names=(SEED,),
        ),
    ]
    for config in sorted(FP_CONFIGS.glob("*.yml")):
        found.append(
            Reader(f"zoo_configs/fp/{config.name}", f"configs/{config.name}", "yaml", _zoo_config_reader(config.name))
        )
    for name in (
        "history.json",
        "run.json",
        "payoffs.json",
        "pools/player_0/manifest.json",
        "learners/player_0/state.record.json",
    ):
        found.append(
            Reader(f"resume: sb3-difffp fp ({name})", f"{SEED}/{name}", "json", _resume_read, True, names=(SEED,), fresh=True)
        )
    return found


def prepare_work(fixture: Path, work: Path) -> Path:
    """A copy of the fixture's folders, and of the shipped fictitious-play configs, for one reader's cases."""
    shutil.copytree(fixture / "results", work / "results")
    shutil.copytree(fixture / "pyrun", work / "pyrun")
    shutil.copytree(fixture / "staged", work / "staged")
    (work / "configs").mkdir()
    for config in FP_CONFIGS.glob("*.yml"):
        shutil.copyfile(config, work / "configs" / config.name)
    return work


# -- one case ---------------------------------------------------------------------------------------------------------


class Hung(BaseException):
    """A case still running after :data:`WALL_LIMIT` seconds (a BaseException: no ``except Exception`` takes it)."""


@contextlib.contextmanager
def _timer_limit(timer: str, seconds: float, what: str) -> Iterator[None]:
    """Raise :class:`Hung` in the block once the ``signal.ITIMER_<timer>`` clock has counted ``seconds``."""
    if not hasattr(signal, "setitimer") or not _in_main_thread():  # elsewhere, no limit
        yield
        return
    signum = {"REAL": signal.SIGALRM, "PROF": signal.SIGPROF}[timer]
    itimer = getattr(signal, f"ITIMER_{timer}")

    def expire(signum: int, frame: Any) -> None:
        raise Hung(f"still running after {seconds} s{what}")

    previous = signal.signal(signum, expire)
    signal.setitimer(itimer, seconds)
    try:
        yield
    finally:
        signal.setitimer(itimer, 0)
        signal.signal(signum, previous)


def cpu_limit(seconds: float) -> contextlib.AbstractContextManager[None]:
    """Raise :class:`Hung` in the block once it has used ``seconds`` of this process's CPU (main thread only)."""
    return _timer_limit("PROF", seconds, " of CPU")


def wall_limit(seconds: float) -> contextlib.AbstractContextManager[None]:
    """Raise :class:`Hung` in the block once ``seconds`` have passed (in the main thread; elsewhere, no limit)."""
    return _timer_limit("REAL", seconds, "")


def _in_main_thread() -> bool:
    """Whether this is the main thread, the one signals are delivered to."""
    import threading

    return threading.current_thread() is threading.main_thread()


@dataclass
class Outcome:
    """What one case gave: ``loaded``, ``refused`` or ``failed`` (with why), the exception's type, the seconds taken."""

    result: str
    error: str = ""
    problem: str = ""
    cpu: float = 0.0
    wall: float = 0.0
    trace: str = ""


FOREIGN = (UnicodeError, json.JSONDecodeError)
"""Errors of the standard library that are ValueErrors but not a refusal of the package's (no file named)."""


def refusal_problem(error: BaseException, names: list[str], errors: tuple[type[BaseException], ...]) -> str:
    """What is wrong with ``error`` as the package's refusal of a file: '' if nothing."""
    kind = type(error)
    own = kind.__module__.startswith("sb3_difffp") or kind.__module__ == "builtins" or kind in (*errors, CommandRefusal)
    if isinstance(error, Hung):
        return f"no answer within {WALL_LIMIT} s"
    if not isinstance(error, errors) or isinstance(error, FOREIGN) or not own:
        return f"{kind.__module__}.{kind.__qualname__} is not one of the package's errors"
    message = str(error)
    if "\n" in message:
        return "the message spans several lines"
    if not any(name in message for name in names):
        return "the message does not name the file"
    return ""


def run_case(reader: Reader, work: Path, data: bytes) -> Outcome:
    """Write ``data`` as the reader's file in ``work`` and read it: the outcome, checked."""
    path = work / reader.target
    path.write_bytes(data)
    if reader.after_write is not None:
        reader.after_write(work, data)
    wall, cpu = time.perf_counter(), time.thread_time()
    error: BaseException | None = None
    try:
        with wall_limit(WALL_LIMIT):
            reader.read(work)
    except KeyboardInterrupt:
        raise
    except BaseException as caught:  # anything at all is the reader's answer, to be judged
        error = caught
    cpu, wall = time.thread_time() - cpu, time.perf_counter() - wall
    if error is None:
        outcome = Outcome("loaded", cpu=cpu, wall=wall)
    else:
        names = [str(path), *(str(work / name) for name in reader.names), *reader.phrases]
        problem = refusal_problem(error, names, reader.errors)
        trace = "".join(traceback.format_exception(error)) if problem else ""
        outcome = Outcome("failed" if problem else "refused", _type_name(error), problem, cpu, wall, trace)
    limit = GAME_CPU_LIMIT if reader.kind == "yaml" else CPU_LIMIT
    if outcome.result != "failed" and cpu > limit:
        outcome.result, outcome.problem = "failed", f"took {cpu:.2f} s of CPU, more than {limit} s"
    return outcome


def _type_name(error: BaseException) -> str:
    kind = type(error)
    return kind.__qualname__ if kind.__module__ == "builtins" else f"{kind.__module__}.{kind.__qualname__}"


# -- the campaign -----------------------------------------------------------------------------------------------------


@dataclass
class Tally:
    """The cases of one reader: counts by outcome and by exception, the slowest, and the first failures."""

    cases: int = 0
    outcomes: Counter = field(default_factory=Counter)
    errors: Counter = field(default_factory=Counter)
    max_cpu: float = 0.0
    max_wall: float = 0.0
    seconds: float = 0.0
    failures: list[dict[str, Any]] = field(default_factory=list)

    def add(self, outcome: Outcome, data: bytes | str) -> None:
        self.cases += 1
        self.outcomes[outcome.result] += 1
        if outcome.error:
            self.errors[outcome.error] += 1
        self.max_cpu = max(self.max_cpu, outcome.cpu)
        self.max_wall = max(self.max_wall, outcome.wall)
        self.seconds += outcome.wall
        if outcome.result == "failed" and len(self.failures) < 5:
            shown = data if isinstance(data, str) else data[:2000].decode("latin-1")
            self.failures.append({"problem": outcome.problem, "error": outcome.error, "input": shown, "trace": outcome.trace})

    def summary(self) -> dict[str, Any]:
        return {
            "cases": self.cases,
            "outcomes": dict(self.outcomes),
            "errors": dict(self.errors.most_common()),
            "max_cpu_s": round(self.max_cpu, 3),
            "max_wall_s": round(self.max_wall, 3),
            "seconds": round(self.seconds, 1),
            "failures": self.failures,
        }


def reader_cases(reader: Reader, fixture: Path, work: Path, count: int, seed: int, deadline: float, tally: Tally) -> None:
    """Run ``count`` seeded mutations of the reader's file (or until ``deadline``, a :func:`cpu_clock` time)."""
    originals = _originals(fixture)
    work = prepare_work(fixture, work)
    pristine = (work / reader.target).read_bytes()
    mutator = Mutator(seed, originals)
    run_case(reader, work, pristine)  # the first read imports what the reader needs: not a case's time
    for _ in range(count):
        if cpu_clock() > deadline:
            break
        data = mutator(pristine, reader.kind)
        if reader.fresh:
            shutil.rmtree(work)
            prepare_work(fixture, work)
        tally.add(run_case(reader, work, data), data)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Warnings of the learners and games off (they are the cases' noise, not their answer)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


_ORIGINALS: dict[str, dict[str, list[bytes]]] = {}


def _originals(fixture: Path) -> dict[str, list[bytes]]:
    """The fixture's valid files by kind (what splices take their second part from)."""
    key = str(fixture)
    if key not in _ORIGINALS:
        found: dict[str, list[bytes]] = {"json": [], "yaml": [], "safetensors": []}
        for path in sorted(fixture.rglob("*")):
            if path.is_file() and path.suffix in (".json", ".yml", ".safetensors"):
                kind = {".json": "json", ".yml": "yaml", ".safetensors": "safetensors"}[path.suffix]
                found[kind].append(path.read_bytes())
        found["yaml"] += [config.read_bytes() for config in sorted(FP_CONFIGS.glob("*.yml"))]
        found["text"] = found["yaml"]
        _ORIGINALS[key] = found
    return _ORIGINALS[key]


# -- KEY:VALUE options --------------------------------------------------------------------------------------------------

KEY_VALUES = ("track:oval", "max_steps:300", "radius:0.2", "reward:shaped", "action_mode:xy", "n:[1, 2]", "a:{b: 1}")


def key_value_case(text: str) -> Outcome:
    """``KEY:VALUE`` read as the command reads it: a value, or argparse's error of one line naming the key."""
    import argparse

    wall, cpu = time.perf_counter(), time.thread_time()
    error: BaseException | None = None
    try:
        with wall_limit(WALL_LIMIT):
            key_value_read(text)
    except BaseException as caught:
        error = caught
    cpu, wall = time.thread_time() - cpu, time.perf_counter() - wall
    if error is None:
        return Outcome("loaded", cpu=cpu, wall=wall)
    key, colon, _ = text.partition(":")
    names = [repr(key)] if colon and key else ["KEY:VALUE"]
    problem = refusal_problem(error, names, (argparse.ArgumentTypeError,))
    trace = "".join(traceback.format_exception(error)) if problem else ""
    outcome = Outcome("failed" if problem else "refused", _type_name(error), problem, cpu, wall, trace)
    if outcome.result != "failed" and cpu > CPU_LIMIT:
        outcome.result, outcome.problem = "failed", f"took {cpu:.2f} s of CPU"
    return outcome


def key_value_cases(count: int, seed: int, deadline: float, tally: Tally) -> None:
    rng = random.Random(seed)
    originals = [text.encode() for text in KEY_VALUES]
    for _ in range(count):
        if cpu_clock() > deadline:
            break
        data = rng.choice(originals)
        for _ in range(rng.choice((1, 1, 2, 3))):
            data = mutate_bytes(rng, data, originals, YAML_TOKENS)
        text = data.decode("utf-8", errors="surrogateescape") if rng.random() < 0.5 else data.decode("latin-1")
        tally.add(key_value_case(text), text)


# -- the parsers themselves -----------------------------------------------------------------------------------------


def parser_cases(count: int, seed: int, deadline: float, tallies: dict[str, Tally], fixture: Path) -> None:
    """
    The shared parsers on mutated bytes, without a file: ``parse_json`` (every JSON file's), ``parse_yaml`` (every
    config's) and the safetensors header of :func:`~sb3_difffp.store.architecture.declared_shapes`.
    """
    from sb3_difffp.common.io import DamagedFileError, decode_text, parse_json
    from sb3_difffp.common.yaml_files import parse_yaml
    from sb3_difffp.store import CheckpointIntegrityError
    from sb3_difffp.store.architecture import declared_shapes

    def read_yaml_text(data: bytes) -> Any:
        try:
            return parse_yaml(decode_text(data, "f.yml", "a YAML file"), "f.yml")
        except yaml.YAMLError:  # not YAML: load_config says so in one line, naming the file
            return None

    parsers = {
        "parse_json": ("json", lambda data: parse_json(data, "f.json"), (DamagedFileError,)),
        "parse_yaml": ("yaml", read_yaml_text, (DamagedFileError,)),
        "safetensors header": ("safetensors", lambda data: declared_shapes(data, "f.json"), (CheckpointIntegrityError,)),
    }
    originals = _originals(fixture)
    rng = random.Random(seed)
    mutator = Mutator(seed, originals)
    for _ in range(count):
        if cpu_clock() > deadline:
            break
        name = rng.choice(list(parsers))
        kind, parse, errors = parsers[name]
        data = mutator(rng.choice(originals[kind]), kind)
        wall, cpu = time.perf_counter(), time.thread_time()
        error = None
        try:
            with wall_limit(WALL_LIMIT):
                parse(data)
        except BaseException as caught:
            error = caught
        cpu, wall = time.thread_time() - cpu, time.perf_counter() - wall
        if error is None:
            outcome = Outcome("loaded", cpu=cpu, wall=wall)
        else:
            problem = refusal_problem(error, ["f.json", "f.yml"], errors)
            trace = "".join(traceback.format_exception(error)) if problem else ""
            outcome = Outcome("failed" if problem else "refused", _type_name(error), problem, cpu, wall, trace)
        if outcome.result != "failed" and cpu > CPU_LIMIT:
            outcome.result, outcome.problem = "failed", f"took {cpu:.2f} s of CPU"
        tallies.setdefault(name, Tally()).add(outcome, data)


# -- config values ------------------------------------------------------------------------------------------------------

CONFIG_WRONG_VALUES: tuple[Any, ...] = (
    None,
    "x",
    "",
    [],
    [1],
    {},
    {"a": 1},
    -1,
    0,
    10**30,
    2**40,
    1e300,
    2.5,
    True,
    False,
    float("nan"),
    float("inf"),
)
"""Values of the wrong kind for any key: none, a string, a list, a mapping, negative, zero, huge, a float, a bool, NaN."""

TINY_HYPERPARAMS = {"learning_starts": 10, "batch_size": 8, "buffer_size": 200, "policy_kwargs": "dict(net_arch=[8])"}


def tiny(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` on a budget of seconds: one iteration of 40 steps, 2 evaluation games, one seed, 8-wide networks."""
    small = copy.deepcopy(config)
    small.update(n_iterations=1, br_timesteps=40, eval_episodes=2, seeds=[0])
    hyperparams = small.get("hyperparams") or {}
    if (
        isinstance(hyperparams, dict)
        and "zoo" not in hyperparams
        and not any(isinstance(v, dict) for v in hyperparams.values())
    ):
        small["hyperparams"] = {**{k: v for k, v in hyperparams.items() if k not in TINY_HYPERPARAMS}, **TINY_HYPERPARAMS}
    if "max_steps" in small.get("env_kwargs", {}):
        small["env_kwargs"]["max_steps"] = 20
    return small


def learner_keys(algo: str) -> list[str]:
    """The keyword arguments the learner's constructor takes, but those fictitious play sets itself."""
    from sb3_difffp.algorithms import algorithm_class
    from sb3_difffp.common.argument_checks import learner_parameters

    names = learner_parameters(algorithm_class(algo)) or set()
    return sorted(names - {"policy", "env", "seed", "_init_setup_model"})


def config_keys(config: dict[str, Any], every_hyperparameter: bool) -> list[tuple[str, ...]]:
    """The paths of a config a value is put at: every top-level key, the hyperparameters, env_kwargs, distill_kwargs."""
    from sb3_difffp.experiments.config import OPTIONAL_KEYS, REQUIRED_KEYS

    paths: list[tuple[str, ...]] = [(key,) for key in (*REQUIRED_KEYS, *OPTIONAL_KEYS)]
    hyperparams = config.get("hyperparams") or {}
    if isinstance(hyperparams, dict) and "zoo" not in hyperparams:
        keys = set(hyperparams)
        if every_hyperparameter and isinstance(config.get("algo"), str):
            keys |= set(learner_keys(config["algo"]))
        paths += [("hyperparams", key) for key in sorted(keys)]
        paths += [("hyperparams", "policy_kwargs", key) for key in ("net_arch", "activation_fn", "optimizer_kwargs")]
    paths += [("env_kwargs", key) for key in sorted(config.get("env_kwargs") or {})]
    if config.get("average") == "distilled":
        from sb3_difffp.fictitious_play.distillation import DISTILL_DEFAULTS

        paths += [("distill_kwargs", key) for key in DISTILL_DEFAULTS]
    return paths


def with_value(config: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """A copy of ``config`` with ``value`` at ``path`` (a ``policy_kwargs`` string becomes the dict it reads as)."""
    out = copy.deepcopy(config)
    parent = out
    for part in path[:-1]:
        child = parent.get(part)
        if part == "policy_kwargs" and isinstance(child, str):
            from sb3_difffp.experiments.hyperparams import parse_policy_kwargs

            child = parse_policy_kwargs(child, "<fuzz>")
        if not isinstance(child, dict):
            child = {}
        parent[part] = child
        parent = child
    parent[path[-1]] = copy.deepcopy(value)
    return out


# The one-shot game's config with each learner, and with a distilled average: the shipped configs of the other games
# need their optional dependencies (mpe2, highway-env), and with those missing every value is refused alike.
VARIANTS = {
    "hide_and_seek.yml": [
        ("algo: sac", {"algo": "sac"}),
        ("algo: td3", {"algo": "td3"}),
        ("algo: qsm", {"algo": "qsm"}),
        (
            "average: distilled",
            {"average": "distilled", "distill_kwargs": copy.deepcopy(FIXTURE_CONFIG["distill_kwargs"])},
        ),
    ]
}


def config_cases(every_hyperparameter: bool = False, names: tuple[str, ...] | None = None) -> list[tuple[str, str, dict]]:
    """
    (config, key path and value, the config) for each shipped config (and the variants of :data:`VARIANTS`), key and
    wrong value (:data:`CONFIG_WRONG_VALUES`), on a tiny budget; with ``every_hyperparameter``, each keyword argument
    of the learner's constructor too, not only those the config gives.
    """
    cases = []
    files = sorted(FP_CONFIGS.glob("*.yml")) + sorted((FP_CONFIGS / "distilled").glob("*.yml"))
    for file in files:
        if names is not None and file.name not in names:
            continue
        original = yaml.safe_load(file.read_text())
        name = str(file.relative_to(ROOT))
        for label, change in [("", {}), *VARIANTS.get(file.name, [])]:
            base = tiny({**original, **change})
            for path in config_keys(base, every_hyperparameter):
                for value in CONFIG_WRONG_VALUES:
                    where = f"{name} ({label})" if label else name
                    cases.append((where, f"{'.'.join(path)}={value!r}", with_value(base, path, value)))
    return cases


@contextlib.contextmanager
def memory_capped(headroom: int = MEMORY_HEADROOM) -> Iterator[None]:
    """The process's address space limited to what it has now plus ``headroom``: a value asking for more fails at once."""
    if not os.path.exists("/proc/self/statm"):
        yield
        return
    with open("/proc/self/statm") as statm:
        size = int(statm.read().split()[0]) * resource.getpagesize()
    previous = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (size + headroom, previous[1]))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, previous)


@contextlib.contextmanager
def working_in(folder: Path) -> Iterator[None]:
    """The block runs in ``folder``: what a config makes relative to the working folder (a tensorboard log) goes there."""
    previous = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(previous)


@contextlib.contextmanager
def tiny_budget() -> Iterator[None]:
    """Every learner trains at most 60 steps and every run does at most one iteration, whatever the config says."""
    from stable_baselines3.common.base_class import BaseAlgorithm

    from sb3_difffp.fictitious_play import FictitiousPlay

    setup_learn, learn = BaseAlgorithm._setup_learn, FictitiousPlay.learn

    def capped_setup_learn(self: Any, total_timesteps: Any, *args: Any, **kwargs: Any) -> Any:
        return setup_learn(self, min(int(total_timesteps), 60), *args, **kwargs)

    def capped_learn(self: Any, n_iterations: Any = None) -> Any:
        return learn(self, 1)

    BaseAlgorithm._setup_learn, FictitiousPlay.learn = capped_setup_learn, capped_learn  # type: ignore[method-assign]
    try:
        yield
    finally:
        BaseAlgorithm._setup_learn, FictitiousPlay.learn = setup_learn, learn  # type: ignore[method-assign]


def _snapshot(folder: Path) -> dict[str, bytes] | None:
    if not folder.exists():
        return None
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


def config_case(config: dict[str, Any], folder: Path, out_exists: bool = False) -> Outcome:
    """
    ``load_config`` of the config, then ``sb3-difffp fp`` on it (in this process, on a tiny budget): a refusal must
    be one line, naming the config's file, with nothing written in ``--out`` (a new folder, or with ``out_exists`` an
    empty one made beforehand); a run must end with status 0.
    """
    from sb3_difffp.cli import main
    from sb3_difffp.experiments import load_config
    from sb3_difffp.experiments.hyperparams import ConfigError

    path = folder / "config.yml"
    try:
        path.write_text(yaml.safe_dump(config, sort_keys=False))
    except (ValueError, TypeError):
        return Outcome("loaded")
    out = folder / "out"
    if out_exists:
        out.mkdir()
    before = _snapshot(out)
    wall, cpu = time.perf_counter(), time.process_time()
    error: BaseException | None = None
    stderr = io.StringIO()
    status = None
    try:
        with (
            wall_limit(CONFIG_WALL_LIMIT),
            cpu_limit(CONFIG_CPU_LIMIT),
            memory_capped(),
            tiny_budget(),
            _quiet(),
            working_in(folder),
        ):
            try:
                load_config(path)
            except ConfigError as refused:
                message = str(refused)
                if "\n" in message or str(path) not in message:
                    raise
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(stderr):
                status = main(["fp", str(path), "--out", str(out), "--verbose", "0", "--no-progress-bar"])
    except KeyboardInterrupt:
        raise
    except BaseException as caught:
        error = caught
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    after = _snapshot(out)
    if error is not None:
        refused_first = not isinstance(error, Hung) and after == before
        where = "before anything was written" if refused_first else "after the run folder was made"
        return Outcome(
            "failed", _type_name(error), f"a traceback {where}", cpu, wall, "".join(traceback.format_exception(error))
        )
    err = stderr.getvalue()
    if status == 0:
        return Outcome("loaded", cpu=cpu, wall=wall)
    if after != before:
        return Outcome("failed", "exit status 2", f"refused after writing in --out: {err.strip()}", cpu, wall)
    if len(err.splitlines()) != 1 or not err.startswith("sb3-difffp fp: "):
        return Outcome("failed", "exit status 2", f"the refusal is not one line: {err!r}", cpu, wall)
    return Outcome("refused", "one line, nothing written", cpu=cpu, wall=wall)


def run_config_cases(cases: list[tuple[str, str, dict]], deadline: float, tallies: dict[str, Tally]) -> None:
    for file, label, config in cases:
        if cpu_clock() > deadline:
            break
        with tempfile.TemporaryDirectory() as folder:
            outcome = config_case(config, Path(folder))
        tallies.setdefault(f"sb3-difffp fp: {file}", Tally()).add(outcome, label)


# -- every key given each kind ------------------------------------------------------------------------------------

KINDS = (None, True, -1, 2.5, 10**400, float("nan"), "x", [1], {"a": 1})
"""A value of each JSON kind: null, a bool, a negative, a float, an integer past a float's range, NaN, a string, a list,
an object."""


def key_paths(document: Any) -> list[tuple]:
    """Every path of a document, the first two items of each list only (the others are alike)."""
    return [path for path in leaf_paths(document) if all(not isinstance(part, int) or part < 2 for part in path)]


def key_cases(reader: Reader, fixture: Path, work: Path, kinds_per_key: int, seed: int, tally: Tally) -> None:
    """
    Each key of the reader's JSON file given ``kinds_per_key`` of :data:`KINDS` (a seeded choice per key; all of them
    with ``len(KINDS)``), and each key removed.
    """
    work = prepare_work(fixture, work)
    document = json.loads((work / reader.target).read_bytes())
    rng = random.Random(seed)
    run_case(reader, work, json.dumps(document).encode())  # the imports, outside the timed cases
    for path in key_paths(document):
        for value in rng.sample(KINDS, kinds_per_key):
            tally.add(run_case(reader, work, dump_json(replaced(document, path, value))), f"{list(path)} = {value!r}")
        tally.add(run_case(reader, work, dump_json(replaced(document, path, ...))), f"{list(path)} removed")


# -- the script -------------------------------------------------------------------------------------------------------


def cpu_clock() -> float:
    """The clock of the campaign's budget: this process's CPU seconds (on a shared machine, not the wall's)."""
    return time.process_time()


SHARES = {"parsers": 0.4, "key_value": 0.05, "keys": 0.05, "cheap": 0.2, "expensive": 0.15, "configs": 0.15}
"""The campaign's CPU time by kind of case: the parsers and the cheap readers take most cases, a second or less each."""


def campaign(seconds: float, seed: int = 0, log: Callable[[str], None] = print) -> dict[str, Any]:
    """
    As many cases as fit in ``seconds`` of this process's CPU, shared as :data:`SHARES` says: the parsers on mutated
    bytes, ``KEY:VALUE`` options, every key of every JSON record given each kind, seeded mutations of each reader's
    file (cheap readers, then those that rebuild policies or run the command), then the configs' values through
    ``sb3-difffp fp``.

    :return: the summary (cases per reader, outcomes, exceptions seen, the slowest case, the first failures)
    """
    import torch as th

    th.set_num_threads(1)
    start, wall = cpu_clock(), time.perf_counter()
    tallies: dict[str, Tally] = {}
    budget = {name: seconds * share for name, share in SHARES.items()}
    with tempfile.TemporaryDirectory() as folder, _quiet():
        fixture = make_fixture(Path(folder) / "fixture")
        all_readers = readers()
        cheap = [reader for reader in all_readers if not reader.expensive]
        expensive = [reader for reader in all_readers if reader.expensive]

        parser_cases(10**9, seed, cpu_clock() + budget["parsers"], tallies, fixture)
        log(f"parsers: {sum(tally.cases for tally in tallies.values())} cases")
        key_value_cases(
            10**9, seed, cpu_clock() + budget["key_value"], tallies.setdefault("KEY:VALUE (--env-kwargs)", Tally())
        )

        keys_end = cpu_clock() + budget["keys"]
        for index, reader in enumerate(r for r in all_readers if r.kind == "json" and not r.fresh):
            if cpu_clock() > keys_end:
                break
            tally = tallies.setdefault(f"every key, each kind: {reader.name}", Tally())
            key_cases(reader, fixture, Path(folder) / f"keys{index}", len(KINDS), seed, tally)
            shutil.rmtree(Path(folder) / f"keys{index}", ignore_errors=True)
        log(f"every key: {sum(t.cases for name, t in tallies.items() if name.startswith('every key'))} cases")

        for group, selected in (("cheap", cheap), ("expensive", expensive)):
            each = budget[group] / len(selected)
            for index, reader in enumerate(selected):
                tally = tallies.setdefault(reader.name, Tally())
                work = Path(folder) / f"{group}{index}"
                reader_cases(reader, fixture, work, 10**9, seed + index, cpu_clock() + each, tally)
                shutil.rmtree(work, ignore_errors=True)
                log(f"{reader.name}: {tally.cases} cases, {dict(tally.outcomes)}")

        cases = config_cases(every_hyperparameter=True)
        random.Random(seed).shuffle(cases)
        run_config_cases(cases, cpu_clock() + budget["configs"], tallies)
        log(f"configs: {sum(t.cases for name, t in tallies.items() if name.startswith('sb3-difffp fp'))} cases")
    total = sum(tally.cases for tally in tallies.values())
    failed = sum(tally.outcomes["failed"] for tally in tallies.values())
    return {
        "cpu_seconds": round(cpu_clock() - start, 1),
        "wall_seconds": round(time.perf_counter() - wall, 1),
        "seed": seed,
        "cases": total,
        "failed": failed,
        "cpu_limit_s": CPU_LIMIT,
        "readers": {name: tally.summary() for name, tally in tallies.items()},
    }


def report(summary: dict[str, Any]) -> str:
    """The summary as a table: cases, outcomes, exceptions and the slowest case per reader."""
    seconds = f"{summary['cpu_seconds']} s of CPU ({summary['wall_seconds']} s of wall time)"
    lines = [f"{summary['cases']} cases in {seconds}, {summary['failed']} failed"]
    for name, tally in summary["readers"].items():
        outcomes = ", ".join(f"{key} {value}" for key, value in sorted(tally["outcomes"].items()))
        errors = ", ".join(f"{key} {value}" for key, value in list(tally["errors"].items())[:6])
        lines.append(f"{name}: {tally['cases']} cases ({outcomes}); max CPU {tally['max_cpu_s']} s; {errors}")
        for failure in tally["failures"][:2]:
            lines.append(f"    FAILED: {failure['problem']} ({failure['error']}) on {failure['input'][:200]!r}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--seconds", type=float, default=600.0, help="the campaign's CPU seconds, in this one process (default: 600)"
    )
    parser.add_argument("--seed", type=int, default=0, help="the seed of every mutation (default: 0)")
    parser.add_argument("--out", default=None, help="write the summary as JSON there (failures without their traces)")
    args = parser.parse_args(argv)
    summary = campaign(args.seconds, args.seed, log=lambda line: print(line, flush=True))
    print(report(summary))
    if args.out is not None:
        small = {"command": " ".join(["python", *sys.argv]), **copy.deepcopy(summary)}
        for tally in small["readers"].values():
            for failure in tally["failures"]:
                failure["input"] = failure["input"][:300]
                failure["trace"] = failure["trace"].splitlines()[-1:] if failure["trace"] else []
        Path(args.out).write_text(json.dumps(small, indent=2) + "\n")
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
