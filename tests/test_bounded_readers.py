"""Every reader of a config or a run folder answers at once, in bounded memory, and refuses a hostile file in one line."""

import contextlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest
import yaml
from conftest import TINY_CONFIG as TINY  # a config that runs in about a second
from gymnasium import spaces
from stable_baselines3 import SAC

from sb3_difffp.cli import main
from sb3_difffp.common import io
from sb3_difffp.common.io import DamagedFileError, json_depth, parse_json, read_bounded, read_json
from sb3_difffp.common.yaml_files import parse_yaml
from sb3_difffp.experiments import load_config
from sb3_difffp.experiments.hyperparams import ConfigError
from sb3_difffp.fictitious_play import CheckpointPool
from sb3_difffp.store import CheckpointIntegrityError, ManifestError, PayoffTableError, RunDirectory, StoredPool
from sb3_difffp.store.architecture import ArchitectureError
from sb3_difffp.store.distilled import read_distilled_record
from sb3_difffp.store.inert import file_digest
from sb3_difffp.store.learner_state import keep_learner_state, kept_learner_state
from sb3_difffp.store.payoff_file import StoredPayoffs

SPARSE_SIZE = 16 * 2**30  # a sparse file of this size costs no disk


@contextlib.contextmanager
def within(seconds: float):
    """Fail a block still running after ``seconds`` (a blocking open of a FIFO included: the alarm interrupts it)."""

    def expire(signum, frame):
        raise TimeoutError(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def one_line_naming(error: BaseException, path) -> str:
    message = str(error)
    assert len(message.splitlines()) == 1 and str(path) in message, message
    return message


# -- json_depth: one linear pass ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("document", "depth"),
    [
        (b"1", 0),
        (b'"[[["', 0),
        (b"", 0),
        (b"[]", 1),
        (b"[[[]]]", 3),
        (b'{"a": [1, {"b": []}]}', 4),
        (b'["[[[", "]]", "{"]', 1),
        (b'["\\"[[", []]', 2),  # an escaped quote does not close the string: its brackets do not count
        (b'["\\\\", [[]]]', 3),  # an escaped backslash does not escape the quote after it
        (b'["\\\\\\"[[", 0]', 1),  # nor do three: the third escapes the quote
        (b'{"\\u0022[": [[]]}', 3),  # a quote written as \u0022 is a character of the string
        (b"[" * 100 + b"]" * 100, 100),
        (b"[[]][[[]]]", 3),
    ],
)
def test_json_depth_of_known_documents(document, depth):
    assert json_depth(document) == depth


def _random_value(rng: random.Random, level: int = 0):
    roll = rng.random()
    if level > 6 or roll < 0.3:
        return rng.choice([1, 2.5, None, True, "", "a[b", "]]", '"', "\\", '\\"[', "x\\\\", "{\\u0022"])
    if roll < 0.65:
        return [_random_value(rng, level + 1) for _ in range(rng.randrange(4))]
    return {rng.choice(["k", "[", '"{', "\\]"]) + str(i): _random_value(rng, level + 1) for i in range(rng.randrange(4))}


def _depth(value) -> int:
    if isinstance(value, list):
        return 1 + max(map(_depth, value), default=0)
    if isinstance(value, dict):
        return 1 + max(map(_depth, value.values()), default=0)
    return 0


@pytest.mark.parametrize("chunk", [1, 2, 3, 7, 2**20])
def test_json_depth_is_the_depth_of_any_document_across_chunk_boundaries(monkeypatch, chunk):
    monkeypatch.setattr(io, "_DEPTH_CHUNK", chunk)
    rng = random.Random(chunk)
    for _ in range(300):
        value = _random_value(rng)
        document = json.dumps(value).encode()
        assert json_depth(document) == _depth(value), document


@pytest.mark.parametrize("size", [64 * 2**10, 2**20])
def test_a_string_of_escaped_quotes_is_read_in_linear_time(tmp_path, size):
    # An unterminated string of escaped quotes: a backtracking pattern rescans it from every quote.
    unterminated = b'"' + b'\\"' * (size // 2)
    path = tmp_path / "history.json"
    path.write_bytes(unterminated)
    start = time.perf_counter()
    with pytest.raises(DamagedFileError, match="is not valid JSON"):
        read_json(path)
    assert time.perf_counter() - start < 1.0
    terminated = b'["' + b'\\"' * (size // 2) + b'", [[]]]'
    start = time.perf_counter()
    assert parse_json(terminated, "x")[1] == [[]] and json_depth(terminated) == 3
    assert time.perf_counter() - start < 1.0


def test_a_json_file_too_deep_or_with_a_number_python_refuses_is_damaged():
    with pytest.raises(DamagedFileError, match="nests 65 levels deep"):
        parse_json(b"[" * 65 + b"]" * 65, "f.json")
    with pytest.raises(DamagedFileError, match=r"f\.json is not valid JSON \(Exceeds the limit"):
        parse_json(b"1" * 5000, "f.json")


def test_memory_a_json_reader_cannot_have_becomes_a_damaged_file(monkeypatch):
    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(json, "loads", exhausted)
    with pytest.raises(DamagedFileError, match=r"f\.json holds more values than memory holds"):
        parse_json(b"[]", "f.json")


@pytest.mark.parametrize("unit", [b"[],", b"{},", b"[[]],", b'{"":0},', b"0.5,"])
def test_a_json_document_takes_at_most_forty_times_its_size(unit):
    data = b"[" + (unit * (2**20 // len(unit)))[:-1] + b"]"
    tracemalloc.start()
    try:
        parse_json(data, "x")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 40 * len(data)


# -- read_bounded: regular files, their size checked first -----------------------------------------------------------


def test_read_bounded_reads_a_regular_file_to_its_limit(tmp_path):
    path = tmp_path / "f"
    path.write_bytes(b"12345")
    assert read_bounded(path, 5) == b"12345"
    with pytest.raises(DamagedFileError, match=rf"^{path} holds 5 bytes, more than the 4 a JSON file may hold here\.$"):
        read_bounded(path, 4, "a JSON file")
    with pytest.raises(FileNotFoundError):
        read_bounded(tmp_path / "missing", 5)


def test_read_bounded_refuses_what_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    cases = [(fifo, "a FIFO"), (tmp_path, "a folder")]
    if os.path.exists("/dev/zero"):
        cases.append(("/dev/zero", "a character device"))
    with contextlib.closing(socket.socket(socket.AF_UNIX)) as server:
        with contextlib.suppress(OSError):  # a path too long for a socket's address
            server.bind(str(tmp_path / "socket"))
            cases.append((tmp_path / "socket", "a socket"))
        for path, kind in cases:
            with within(10), pytest.raises(DamagedFileError, match=f"is {kind}.*, not a regular file") as error:
                read_bounded(path, 2**20)
            one_line_naming(error.value, path)


# -- every reader of a run folder --------------------------------------------------------------------------------------


@pytest.fixture
def results(finished_run, tmp_path):
    """A copy of conftest's finished run of TINY, for a test to break."""
    import shutil

    shutil.copytree(finished_run, tmp_path / "results")
    return tmp_path / "results"


def _readers(results):
    """(file, the reader that reads it, the error type it raises) for the files of a results folder."""
    seed = results / "seed0"
    pool = seed / "pools" / "player_0"
    return [
        (seed / "history.json", lambda: RunDirectory(seed).read_history(), DamagedFileError),
        (seed / "run.json", lambda: RunDirectory(seed).read_run(), DamagedFileError),
        (pool / "manifest.json", lambda: StoredPool.read(pool), ManifestError),
        (seed / "payoffs.json", lambda: StoredPayoffs.load(seed / "payoffs.json"), PayoffTableError),
        (pool / "iteration_0001.json", lambda: StoredPool.read(pool).policy(1), CheckpointIntegrityError),
        (pool / "iteration_0001.safetensors", lambda: StoredPool.read(pool).policy(1), CheckpointIntegrityError),
        (results / "config.yml", lambda: load_config(results / "config.yml"), ConfigError),
    ]


def _state_readers(tmp_path):
    """The readers of a kept learner state and of a distilled average's record, on files of their names."""
    files = {"state": "x.state.safetensors", "state_sha256": "0" * 64, "state_arguments": "x.state.json"}
    files["state_arguments_sha256"] = "0" * 64
    kept = tmp_path / "kept"
    for name in ("x.state.safetensors", "x.state.json", "state.record.json", "iteration_0001.record.json"):
        (tmp_path / name).write_bytes(b"{}")
    return [
        (tmp_path / "state.record.json", lambda: kept_learner_state(tmp_path, 1, "0" * 64), CheckpointIntegrityError),
        (tmp_path / "iteration_0001.record.json", lambda: read_distilled_record(tmp_path, 1), CheckpointIntegrityError),
        (
            tmp_path / "x.state.safetensors",
            lambda: keep_learner_state(tmp_path, files, kept, 1, "0" * 64),
            CheckpointIntegrityError,
        ),
    ]


def _replace(path, make):
    path.unlink(missing_ok=True)
    make(path)


def _sparse(path):
    with open(path, "wb") as file:
        file.truncate(SPARSE_SIZE)


def test_a_fifo_in_place_of_any_file_is_refused_at_once(results, tmp_path):
    for path, read, error_type in [*_readers(results), *_state_readers(tmp_path)]:
        original = path.read_bytes()
        _replace(path, os.mkfifo)
        with within(30), pytest.raises(error_type, match=r"is a FIFO .*, not a regular file") as error:
            read()
        one_line_naming(error.value, path)
        _replace(path, lambda p, data=original: p.write_bytes(data))


def test_a_sparse_file_of_16_gib_is_refused_by_its_size_unread(results, tmp_path):
    for path, read, error_type in [*_readers(results), *_state_readers(tmp_path)]:
        original = path.read_bytes()
        _replace(path, _sparse)
        tracemalloc.start()
        try:
            with within(30), pytest.raises(error_type, match=f"holds {SPARSE_SIZE} bytes, more than the") as error:
                read()
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert not isinstance(error.value, MemoryError) and peak < 64 * 2**20, (path, peak)
        one_line_naming(error.value, path)
        _replace(path, lambda p, data=original: p.write_bytes(data))


def test_plot_and_fp_refuse_a_fifo_history_in_one_line(results, tmp_path, capsys):
    history = results / "seed0" / "history.json"
    _replace(history, os.mkfifo)
    with within(60):
        assert main(["plot", str(results)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and f"{history} is a FIFO (named pipe), not a regular file" in err, err
    config = tmp_path / "tiny.yml"
    config.write_text(yaml.safe_dump(dict(TINY, n_iterations=2)))
    with within(120):
        assert main(["fp", str(config), "--out", str(results), "--verbose", "0"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and f"{history} is a FIFO (named pipe), not a regular file" in err, err


# -- a member's architecture, checked against its weights before it is built ----------------------------------------


@pytest.fixture
def pool_dir(tmp_path):
    pool = CheckpointPool(tmp_path / "pool", "p0", spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32))
    pool.add(SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), buffer_size=100, seed=0), 1)
    return tmp_path / "pool"


def _set_net_arch(pool_dir, net_arch):
    path = pool_dir / "iteration_0001.json"
    arguments = json.loads(path.read_text())
    arguments["policy_kwargs"]["net_arch"] = net_arch
    data = json.dumps(arguments).encode()
    path.write_bytes(data)
    manifest = json.loads((pool_dir / "manifest.json").read_text())
    manifest["members"][1]["arguments_sha256"] = file_digest(data)
    (pool_dir / "manifest.json").write_text(json.dumps(manifest))


def test_a_member_of_another_shape_is_refused_in_one_line_before_it_is_built(pool_dir):
    _set_net_arch(pool_dir, [9])
    with pytest.raises(ArchitectureError) as error:
        CheckpointPool.load(pool_dir).policy(1)
    message = one_line_naming(error.value, pool_dir / "iteration_0001.safetensors")
    assert "'actor.latent_pi.0.weight' is [8, 3] in the weights, [9, 3] here" in message, message
    assert str(pool_dir / "iteration_0001.json") in message and "the policy was not built" in message


def test_a_member_of_a_million_layers_is_refused_after_a_bounded_layout(pool_dir):
    _set_net_arch(pool_dir, [1] * 1_000_000)
    start = time.perf_counter()
    with pytest.raises(ArchitectureError, match="describes a policy with far more parameters and modules than") as error:
        CheckpointPool.load(pool_dir).policy(1)
    assert time.perf_counter() - start < 10
    one_line_naming(error.value, pool_dir / "iteration_0001.json")


_LOAD_HUGE_MEMBER = """
import json, resource, sys
from sb3_difffp.fictitious_play import CheckpointPool
pool = CheckpointPool.load(sys.argv[1])
# Any allocation of more than 2 GiB fails here rather than exhausting the machine.
size = int(open("/proc/self/statm").read().split()[0]) * resource.getpagesize()
resource.setrlimit(resource.RLIMIT_AS, (size + 2 * 2**30, resource.getrlimit(resource.RLIMIT_AS)[1]))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    pool.policy(1)
    message = None
except Exception as error:
    message = f"{type(error).__name__}: {error}"
grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
print(json.dumps({"message": message, "grown_kib": grown}))
"""


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="reads its memory size from /proc")
def test_a_member_asking_for_14_gb_is_refused_before_allocating(pool_dir):
    _set_net_arch(pool_dir, [60000, 60000])
    run = subprocess.run(
        [sys.executable, "-c", _LOAD_HUGE_MEMBER, str(pool_dir)], capture_output=True, text=True, timeout=300, check=True
    )
    result = json.loads(run.stdout.splitlines()[-1])
    assert result["message"].startswith("ArchitectureError: The checkpoint of 'p0' at iteration 1 is refused: "), result
    assert "is [8, 3] in the weights, [60000, 3] here" in result["message"] and len(result["message"].splitlines()) == 1
    assert result["grown_kib"] < 256 * 1024, result


# -- configs -----------------------------------------------------------------------------------------------------------


def test_a_repeated_key_in_a_config_is_refused_naming_the_file_and_the_key(tmp_path, capsys):
    config = tmp_path / "twice.yml"
    config.write_text(yaml.safe_dump(TINY) + "n_iterations: 5\n")
    line = len(config.read_text().splitlines())
    with pytest.raises(ConfigError) as error:
        load_config(config)
    assert str(error.value) == f"{config} repeats the key 'n_iterations' (line {line}): a key may appear once in a mapping."
    assert main(["fp", str(config), "--out", str(tmp_path / "out")]) == 2
    assert f"{config} repeats the key 'n_iterations'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    with pytest.raises(DamagedFileError, match=r"f\.yml repeats the key 'b' \(line 1\)"):
        parse_yaml("a: {b: 1, c: 2, b: 3}", "f.yml")
    assert parse_yaml("<<: {a: 1}\na: 2", "f.yml") == {"a": 2}  # a merged key may be overridden


def test_a_config_that_is_not_utf8_is_refused_naming_the_file(tmp_path, capsys):
    config = tmp_path / "latin1.yml"
    config.write_bytes(yaml.safe_dump(TINY).encode() + b"# caf\xe9\n")
    with pytest.raises(ConfigError) as error:
        load_config(config)
    assert one_line_naming(error.value, config).startswith(f"{config} is not UTF-8 text (invalid continuation byte at byte")
    assert main(["fp", str(config), "--out", str(tmp_path / "out")]) == 2
    assert f"{config} is not UTF-8 text" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("n_iterations: " + "1" * 5000, "holds a value that cannot be read"),
        ("n_iterations: 2001-13-45", "holds a value that cannot be read"),
        ("a: " + "[" * 70 + "]" * 70, "nests more than 64 levels deep"),
        ("a: &x [1]\nb: *x", r"uses a YAML alias \(line 2\)"),
    ],
)
def test_a_config_python_cannot_read_is_refused_in_one_line(tmp_path, text, message):
    config = tmp_path / "bad.yml"
    config.write_text(text)
    with pytest.raises(ConfigError, match=message) as error:
        load_config(config)
    one_line_naming(error.value, config)


def test_a_config_over_the_limit_is_refused_unread(tmp_path):
    config = tmp_path / "long.yml"
    config.write_text("a: " + "x" * io.MAX_YAML_BYTES)
    with pytest.raises(ConfigError, match=rf"holds {io.MAX_YAML_BYTES + 3} bytes, more than the {io.MAX_YAML_BYTES}"):
        load_config(config)


def test_a_manifest_whose_box_has_a_huge_string_dtype_is_refused(pool_dir):
    manifest = json.loads((pool_dir / "manifest.json").read_text())
    manifest["members"][0]["action_space"]["dtype"] = "S2000000000"
    (pool_dir / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ManifestError, match=r"a Box's dtype is the name of a numeric dtype .*, got 'S2000000000'") as error:
        StoredPool.read(pool_dir)
    one_line_naming(error.value, pool_dir / "manifest.json")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m.update(members=[[1]]), "is invalid: list indices must be integers"),  # a TypeError
        (lambda m: m["members"][0].update(weight=10**400), "is invalid: int too large to convert to float"),
        (lambda m: m["members"][0].update(action_space=[]), "is invalid: list indices must be integers"),
    ],
)
def test_a_manifest_of_the_wrong_kinds_is_refused_in_one_line(pool_dir, change, message):
    manifest = json.loads((pool_dir / "manifest.json").read_text())
    change(manifest)
    (pool_dir / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ManifestError, match=message) as error:
        StoredPool.read(pool_dir)
    one_line_naming(error.value, pool_dir / "manifest.json")


@pytest.mark.parametrize(
    ("pairs", "message"),
    [
        (5, "'int' object is not iterable"),
        ([[0, 0, 10**400, 0.0, 0.0, 0.0]], "int too large to convert to float"),
        ([[0, 0, "x", 0.0, 0.0, 0.0]], "holds a value that is not a finite number"),
    ],
)
def test_a_payoff_table_of_the_wrong_kinds_is_refused_in_one_line(tmp_path, pairs, message):
    path = tmp_path / "payoffs.json"
    table = {"format": "sb3_difffp.PayoffTable", "version": 1, "agents": ["a", "b"], "episodes": 1, "seed": 0}
    path.write_text(json.dumps({**table, "members": {"a": ["uniform:0"], "b": ["uniform:0"]}, "pairs": pairs}))
    with pytest.raises(PayoffTableError, match=message) as error:
        StoredPayoffs.load(path)
    one_line_naming(error.value, path)
