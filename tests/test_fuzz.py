"""
Every reader of a config or a run folder, and every value of a config, fuzzed (the mutations and the readers are
``benchmarks/fuzz_readers.py``'s): a reader loads a mutated file or refuses it with one of the package's errors, in one
line naming the file, within a second of CPU; ``sb3-difffp fp`` refuses a config value of the wrong kind in one line
before it writes anything, or runs. Some thousands of seeded cases run here, in about 30 s; the campaign (over a million)
runs under the ``slow`` marker.
"""

import contextlib
import io
import json
import os
import random
import sys
import time
import zlib
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import fuzz_readers as fz  # noqa: E402

from sb3_difffp.cli import main  # noqa: E402
from sb3_difffp.common.io import DamagedFileError, parse_json  # noqa: E402
from sb3_difffp.common.yaml_files import parse_yaml  # noqa: E402

READERS = {reader.name: reader for reader in fz.readers()}
KNOWN: dict[str, str] = {}
"""Readers with a failure the fuzzing found in a module these tests do not fix: expected to fail until it is fixed."""


def _seed(name: str) -> int:
    return zlib.crc32(name.encode())


def _failures(tally: fz.Tally) -> str:
    lines = [f"{tally.cases} cases, {dict(tally.outcomes)}"]
    for failure in tally.failures:
        lines += [f"{failure['problem']} ({failure['error']}) on {failure['input'][:300]!r}", failure["trace"][-1500:]]
    return "\n".join(lines)


def _marks(name: str) -> list:
    return [pytest.mark.xfail(reason=KNOWN[name], strict=False)] if name in KNOWN else []


@pytest.fixture(scope="module")
def fixture(tmp_path_factory):
    """
    A finished run with every kind of file (warm starts with the buffer kept, a distilled average), its seed folder as
    a run made from Python, and a staged best response (:func:`fuzz_readers.make_fixture`).
    """
    with fz._quiet():
        return fz.make_fixture(tmp_path_factory.mktemp("fuzz"))


# -- each reader on seeded mutations of its file ------------------------------------------------------------------------


def _cases(reader: fz.Reader) -> int:
    return 10 if reader.expensive else 30


@pytest.mark.parametrize(
    "name", [pytest.param(name, marks=_marks(name), id=name) for name in READERS if not READERS[name].fresh]
)
def test_a_reader_loads_a_mutated_file_or_refuses_it_in_one_line_naming_it(fixture, tmp_path, name):
    reader = READERS[name]
    tally = fz.Tally()
    with fz._quiet():
        fz.reader_cases(reader, fixture, tmp_path / "work", _cases(reader), _seed(name), float("inf"), tally)
    assert tally.cases == _cases(reader) and not tally.outcomes["failed"], _failures(tally)


def test_a_resume_on_a_mutated_file_refuses_it_in_one_line_or_resumes(fixture, tmp_path):
    # sb3-difffp fp on the folder, once per file it checks (each case copies the folder again: a resume writes there).
    for name, reader in READERS.items():
        if reader.fresh:
            tally = fz.Tally()
            with fz._quiet():
                fz.reader_cases(reader, fixture, tmp_path / name.replace("/", "_"), 2, _seed(name), float("inf"), tally)
            assert not tally.outcomes["failed"], f"{name}: {_failures(tally)}"


# -- every key of every record given a value of each other kind ------------------------------------------------------

RECORDS = [
    "history.json (read, plot check, resume check)",
    "run.json (a run made from Python)",
    "manifest.json",
    "payoffs.json",
    "member arguments (.json)",
    "kept learner state record",
    "kept learner state (.json)",
    "distilled record",
    "distilled arguments (.json)",
    "staged best response record",
]


@pytest.mark.parametrize("name", [pytest.param(name, marks=_marks(name), id=name) for name in RECORDS])
def test_every_key_of_a_record_given_a_value_of_another_kind_is_loaded_or_refused(fixture, tmp_path, name):
    reader = READERS[name]
    # Three kinds per key on the readers that rebuild a policy or a config (each kind still reaches every few keys), all
    # nine on the others; the campaign gives every key all nine.
    per_key = 3 if reader.expensive or name.startswith("run.json") else len(fz.KINDS)
    tally = fz.Tally()
    with fz._quiet():
        fz.key_cases(reader, fixture, tmp_path / "work", per_key, _seed(name), tally)
    assert tally.cases and not tally.outcomes["failed"], _failures(tally)


# -- the parsers, on what hypothesis makes ---------------------------------------------------------------------------

JSON_PIECES = st.sampled_from(fz.JSON_TOKENS + fz.INVALID_UTF8) | st.binary(max_size=8)
YAML_PIECES = st.sampled_from([piece.decode("latin-1") for piece in fz.YAML_TOKENS]) | st.text(max_size=8)


def _refusal(call, names: list[str], errors: tuple[type[BaseException], ...]):
    """Run ``call`` under the CPU and wall limits: nothing, or a refusal of ``errors`` in one line naming ``names``."""
    cpu = time.thread_time()
    try:
        with fz.wall_limit(fz.WALL_LIMIT):
            call()
    except BaseException as error:
        problem = fz.refusal_problem(error, names, errors)
        assert not problem, f"{problem}: {type(error).__name__}: {error}"
    assert time.thread_time() - cpu < fz.CPU_LIMIT


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=512) | st.lists(JSON_PIECES, max_size=40).map(b"".join))
def test_parse_json_reads_or_refuses_any_bytes(data):
    _refusal(lambda: parse_json(data, "f.json"), ["f.json"], (DamagedFileError,))


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=256) | st.lists(YAML_PIECES, max_size=40).map("".join))
def test_parse_yaml_reads_or_refuses_any_text(text):
    def read() -> None:
        with contextlib.suppress(yaml.YAMLError):  # not YAML: load_config says so in one line naming the file
            parse_yaml(text, "f.yml")

    _refusal(read, ["f.yml"], (DamagedFileError,))


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=6), st.text(max_size=40))
def test_a_key_value_option_reads_or_refuses_any_value_naming_the_key(key, value):
    # What argv gives Python for a byte that is not UTF-8: a lone surrogate (a case of its own, below).
    import argparse

    key = key.replace(":", "") or "k"
    _refusal(lambda: fz.key_value_read(f"{key}:{value}"), [repr(key)], (argparse.ArgumentTypeError,))


def test_a_key_value_option_with_a_byte_that_is_not_utf8_is_refused_naming_the_key():
    import argparse

    from sb3_difffp.cli.arguments import _key_value

    with pytest.raises(argparse.ArgumentTypeError, match=r"^the value of 'track' is not UTF-8 text") as error:
        _key_value(b"track:oval\xff".decode("utf-8", "surrogateescape"))
    assert len(str(error.value).splitlines()) == 1


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=8), children, max_size=3),
    max_leaves=12,
)


@settings(
    max_examples=100,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_a_history_with_any_json_value_at_any_key_is_read_or_refused(fixture, tmp_path_factory, data):
    reader = READERS["history.json (read, plot check, resume check)"]
    work = tmp_path_factory.mktemp("history")
    fz.prepare_work(fixture, work)
    records = json.loads((work / reader.target).read_bytes())
    path = data.draw(st.sampled_from(fz.leaf_paths(records)))
    document = fz.replaced(records, path, data.draw(JSON_VALUES))
    outcome = fz.run_case(reader, work, json.dumps(document).encode())
    assert outcome.result != "failed", f"{outcome.problem}: {outcome.trace}"


# -- what the fuzzing found, each named ------------------------------------------------------------------------------


def test_an_integer_past_a_floats_range_in_a_history_is_refused_naming_the_file(fixture, tmp_path):
    work = fz.prepare_work(fixture, tmp_path / "work")
    history = work / fz.SEED / "history.json"
    records = json.loads(history.read_text())
    records[0]["exploitability"] = 10**400
    history.write_text(json.dumps(records))
    with pytest.raises(DamagedFileError, match=r"has the entry 1000.* for 'exploitability': a finite number is drawn"):
        fz._history_read(work)


@pytest.mark.parametrize(
    "name, message",
    [
        ("iteration_0002.safe" + "9" * 400 + "tensors", r"cannot be read \(File name too long\): it is listed in"),
        ("iteration_0002\x00.safetensors", "is not a file name: it holds a NUL byte"),
    ],
)
def test_a_manifest_listing_a_name_no_file_can_have_is_refused_naming_the_manifest(fixture, tmp_path, name, message):
    from sb3_difffp.store import CheckpointIntegrityError, StoredPool

    work = fz.prepare_work(fixture, tmp_path / "work")
    manifest = work / fz.POOL / "manifest.json"
    document = json.loads(manifest.read_text())
    document["members"][2]["weights"] = name
    manifest.write_text(json.dumps(document))
    with pytest.raises(CheckpointIntegrityError, match=message) as error:
        StoredPool.read(work / fz.POOL).policy(2)
    assert len(str(error.value).splitlines()) == 1 and str(manifest) in str(error.value)


def test_a_tag_on_a_scalar_it_does_not_fit_is_refused_naming_the_file():
    with pytest.raises(DamagedFileError, match=r"^f\.yml holds a value that cannot be read"):
        parse_yaml("seeds: !!timestamp not-a-date", "f.yml")


def test_a_distilled_average_of_other_weights_names_the_weights_file(fixture, tmp_path):
    from sb3_difffp.store import CheckpointIntegrityError
    from sb3_difffp.store.distilled import load_distilled

    work = fz.prepare_work(fixture, tmp_path / "work")
    weights = work / fz.DISTILLED / "iteration_0001.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 1  # one bit of the last tensor: still a safetensors file, of other parameters
    weights.write_bytes(bytes(data))
    record = work / fz.DISTILLED / "iteration_0001.record.json"
    fz._record_digest(str(record.relative_to(work)), lambda d: d, "weights_sha256")(work, bytes(data))
    with pytest.raises(CheckpointIntegrityError, match="does not hold the recorded parameters") as error:
        load_distilled(work / fz.DISTILLED, 1)
    assert str(weights) in str(error.value)


# -- config values -------------------------------------------------------------------------------------------------------


def _fp(tmp_path: Path, config: dict) -> tuple[int, str, Path]:
    """``sb3-difffp fp`` on ``config`` (in this process, on a tiny budget): its status, its stderr and its --out."""
    path = tmp_path / "config.yml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    out = tmp_path / "out"
    stderr = io.StringIO()
    quiet = contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(stderr)
    with fz.memory_capped(), fz.tiny_budget(), fz._quiet(), fz.working_in(tmp_path), quiet[0], quiet[1]:
        status = main(["fp", str(path), "--out", str(out), "--verbose", "0", "--no-progress-bar"])
    return status, stderr.getvalue(), out


HIDE_AND_SEEK = fz.tiny(yaml.safe_load((fz.FP_CONFIGS / "hide_and_seek.yml").read_text()))


@pytest.mark.parametrize(
    "change, key, allowed",
    [
        ({"eval_episodes": 10**30}, "'eval_episodes'", "must be an integer >= 1 and <= 1000000,"),
        ({"br_timesteps": 10**30}, "'br_timesteps'", "must be an integer >= 1 and <= 1000000000 "),
        ({"n_envs": 2**40}, "'n_envs'", "must be an integer >= 1 and <= 1024,"),
        ({"random_prefill": 10**30}, "'random_prefill'", "<= 1000000000"),
        ({"hyperparams": {"batch_size": 2**40}}, "batch_size", "must be at most 1048576"),
        ({"hyperparams": {"buffer_size": 2**40}}, "buffer_size", "must be at most 100000000"),
        ({"hyperparams": {"policy_kwargs": {"net_arch": {"pi": 1}}}}, "net_arch", "must list layer widths"),
        ({"hyperparams": {"n_steps": 2.5}}, "n_steps", "must be an integer from 1 to 10000"),
        ({"hyperparams": {"tensorboard_log": 5}}, "tensorboard_log", "must be None or a folder"),
        ({"hyperparams": {"verbose": "x"}}, "verbose", "must be 0, 1 or 2"),
        ({"hyperparams": {"stats_window_size": 2.5}}, "stats_window_size", "must be an integer from 1 to"),
        ({"hyperparams": {"action_noise": 2.5}}, "action_noise", "must be None or an SB3 ActionNoise"),
        ({"hyperparams": {"replay_buffer_kwargs": 5}}, "replay_buffer_kwargs", "must be None or a dict"),
        ({"hyperparams": {"learning_rate": float("inf")}}, "learning_rate", "must be a number > 0 or a schedule"),
        ({"algo": "sac", "hyperparams": {"learning_rate": 2.5}}, "learning_rate", "must be at most 1.0"),
        ({"hyperparams": {"gradient_steps": 10**30}}, "gradient_steps", "must be at most 1000000000"),
        ({"algo": "sac", "hyperparams": {"target_entropy": float("nan")}}, "target_entropy", "must be 'auto' or a number"),
        ({"algo": "qsm", "hyperparams": {"q_score_scale": 2**40}}, "q_score_scale", "must be at most 1000000.0"),
        ({"algo": "qsm", "hyperparams": {"target_policy_noise": 10**30}}, "target_policy_noise", "must be a number >= 0"),
        ({"hyperparams": {"device": 2.5}}, "device 2.5", "is not a torch device"),
        ({"algo": "td3", "hyperparams": {"target_policy_noise": ""}}, "target_policy_noise", "must be a number >= 0"),
        ({"algo": "td3", "hyperparams": {"target_noise_clip": 1e300}}, "target_noise_clip", "must be a number >= 0"),
        # An infinite acting noise made every action NaN, refused only once the run had started.
        ({"algo": "diffusion_ql", "hyperparams": {"exploration_noise_std": float("inf")}}, "exploration_noise_std", "finite"),
        ({"algo": "sac", "hyperparams": {"target_update_interval": {}}}, "target_update_interval", "must be an integer"),
        ({"algo": "sac", "hyperparams": {"use_sde": {"a": 1}}}, "use_sde", "must be true or false"),
        (
            {"average": "distilled", "distill_kwargs": {"gradient_steps": 10**30}},
            "gradient_steps",
            "must be an integer >= 1 and <= 1000000000,",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"policy": []}},
            "policy",
            "policy is []: choose one of 'diffusion', 'gaussian'",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"learning_rate": 1e300}},
            "learning_rate",
            "must be a number > 0 and <= 1.0",
        ),
        ({"hyperparams": {"zoo": ["x"]}}, "zoo", "give an environment id of the zoo file"),
    ],
)
def test_a_config_value_that_failed_once_the_run_had_started_is_refused_before_anything_is_written(
    tmp_path, change, key, allowed
):
    config = {**HIDE_AND_SEEK, **change}
    if "hyperparams" in change and "zoo" not in change["hyperparams"]:
        config["hyperparams"] = {**HIDE_AND_SEEK["hyperparams"], **change["hyperparams"]}
    status, err, out = _fp(tmp_path, config)
    assert status == 2 and len(err.splitlines()) == 1, err
    assert str(tmp_path / "config.yml") in err and key in err and allowed in err, err
    assert not out.exists()


def test_a_game_that_refuses_its_env_kwargs_with_any_error_is_refused_in_one_line(tmp_path):
    pytest.importorskip("highway_env")
    config = fz.tiny(yaml.safe_load((fz.FP_CONFIGS / "racing_sac.yml").read_text()))
    config["env_kwargs"]["max_steps"] = 10**400  # the game's own arithmetic overflows a float
    status, err, out = _fp(tmp_path, config)
    assert status == 2 and len(err.splitlines()) == 1 and "'env_kwargs' are not accepted by game 'racing'" in err, err
    assert not out.exists()


def test_sac_with_gsde_runs_and_its_members_are_stored(tmp_path):
    # The member's layout on the meta device used to fail in gSDE's constructor (a Normal checks its scale's values).
    status, err, out = _fp(
        tmp_path, {**HIDE_AND_SEEK, "algo": "sac", "hyperparams": {**HIDE_AND_SEEK["hyperparams"], "use_sde": True}}
    )
    assert status == 0, err
    assert (out / "seed0" / "pools" / "player_0" / "iteration_0001.safetensors").is_file()


CONFIG_SAMPLE = 40


def test_a_sample_of_wrong_values_at_every_key_of_a_shipped_config_is_refused_up_front_or_runs(tmp_path):
    cases = fz.config_cases(every_hyperparameter=True, names=("hide_and_seek.yml",))
    tally = fz.Tally()
    for index, (where, label, config) in enumerate(random.Random(0).sample(cases, CONFIG_SAMPLE)):
        folder = tmp_path / str(index)
        folder.mkdir()
        tally.add(fz.config_case(config, folder), f"{where}: {label}")
    assert not tally.outcomes["failed"], _failures(tally)


# -- the campaign ----------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_campaign_finds_no_foreign_exception_no_hang_and_no_late_refusal():
    # The campaign of RESULTS is 600 CPU seconds (benchmarks/fuzz_readers.py); CI runs a shorter one of the same cases.
    summary = fz.campaign(float(os.environ.get("SB3_DIFFFP_FUZZ_SECONDS", "120")))
    failed = {name: tally["failures"] for name, tally in summary["readers"].items() if tally["outcomes"].get("failed")}
    known = {name for name in failed if name.removeprefix("every key, each kind: ") in KNOWN}
    assert set(failed) <= known, fz.report(summary)
