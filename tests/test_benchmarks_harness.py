"""The benchmarks' shared steps (``benchmarks/harness.py``): records written whole, the resume checks, the machine's record."""

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import harness  # noqa: E402


def test_write_record_writes_the_formats_the_scripts_wrote(tmp_path):
    record = {"a": [1, 2], "b": {"c": 0.5}}
    two = harness.write_record(tmp_path / "new" / "folder" / "two.json", record)
    one = harness.write_record(tmp_path / "one.json", record, indent=1, newline=True)
    assert two.read_text() == json.dumps(record, indent=2)  # json.dump(record, file, indent=2), the folder made
    assert one.read_text() == json.dumps(record, indent=1) + "\n"
    assert sorted(path.name for path in tmp_path.rglob("*") if path.is_file()) == ["one.json", "two.json"]


def test_write_record_that_fails_leaves_the_previous_record(tmp_path):
    path = harness.write_record(tmp_path / "record.json", {"evals": {"5000": 0.5}})
    with pytest.raises(TypeError):
        harness.write_record(path, {"evals": {"5000": 0.5}, "model": object()})
    assert json.loads(path.read_text()) == {"evals": {"5000": 0.5}}
    assert [p.name for p in tmp_path.iterdir()] == ["record.json"]  # no temporary left beside it


def test_done_skips_a_finished_job_only(tmp_path):
    path = tmp_path / "SAC__seed0.json"
    assert not harness.done(path) and not harness.done(path, "finished")
    harness.write_record(path, {"evals": {"5000": 0.1}})  # a job between checkpoints
    assert harness.done(path) and not harness.done(path, "finished")
    harness.write_record(path, {"evals": {"5000": 0.1}, "finished": "2026-01-01 00:00:00"})
    assert harness.done(path, "finished")


def test_lines_appended_are_read_back_as_the_keys_a_resumed_study_skips(tmp_path):
    path = tmp_path / "logs" / "two_peak.jsonl"
    assert harness.read_lines(path) == []
    rows = [{"layout": "uneven", "net": [128, 128], "seed": seed, "near_peaks": [0.3, 0.6]} for seed in (0, 1)]
    for row in rows:
        harness.append_line(path, row)
    assert path.read_text() == "".join(json.dumps(row) + "\n" for row in rows)
    assert harness.read_lines(path) == rows
    done = harness.done_keys(harness.read_lines(path), ("layout", "net", "seed"))
    assert done == {("uneven", (128, 128), 0), ("uneven", (128, 128), 1)}
    assert ("uneven", (128, 128), 2) not in done


def test_seed_histories_reads_the_seeds_that_have_a_history(tmp_path):
    (tmp_path / "seed0").mkdir()
    (tmp_path / "seed0" / "history.json").write_text(json.dumps([{"nash_conv": 0.5}]))
    (tmp_path / "seed1").mkdir()  # started, no iteration written yet
    assert harness.seed_histories(tmp_path) == {"seed0": [{"nash_conv": 0.5}]}


def test_machine_records_where_and_when():
    record = harness.machine()
    for field in ("date", "cores", "cpu", "processor", "architecture", "python", "torch", "numpy", "sb3-difffp"):
        assert field in record, field
    assert record["cores"] >= 1 and len(harness.today()) == 10
    assert record["date"].startswith(harness.today())
    json.dumps(record)  # it goes into a JSON record as it is


def test_arguments_and_tables():
    parser = harness.parser("A script.\n\n    python benchmarks/a.py --seeds 0 1")
    harness.seeds_argument(parser)
    harness.workers_argument(parser)
    assert isinstance(parser.formatter_class(prog="a"), argparse.RawDescriptionHelpFormatter)
    first, second = parser.parse_args([]), parser.parse_args(["--seeds", "3", "--workers", "4"])
    assert first.seeds == [0, 1, 2] and first.workers == 2 and second.seeds == [3] and second.workers == 4
    assert harness.markdown_row(["model", 1, "2.5"]) == "| model | 1 | 2.5 |"
    assert harness.markdown_rule(3) == "|---|---|---|"


def test_mean_and_se_gives_no_error_bar_for_one_seed():
    mean, se = harness.mean_and_se(np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert mean.tolist() == [2.0, 3.0] and se == pytest.approx([1.0, 1.0])
    mean, se = harness.mean_and_se([0.5])
    assert float(mean) == 0.5 and float(se) == 0.0


def test_run_jobs_runs_every_job_in_spawned_workers():
    assert sorted(harness.run_jobs(pow, [(2, 3), (3, 2), (2, 0)], workers=2)) == [1, 8, 9]


def test_run_jobs_keeps_going_past_a_failed_job_and_names_it(capfd):
    results = []
    with pytest.raises(RuntimeError, match=r"1 jobs failed \(their tracebacks above\): \[\(-1.0,\)\]"):
        results.extend(harness.run_jobs(math.sqrt, [(4.0,), (-1.0,), (9.0,)], workers=2, keep_going=True))
    assert sorted(results) == [2.0, 3.0]
    err = capfd.readouterr().err
    assert "job (-1.0,) failed:" in err and "ValueError: math domain error" in err  # its traceback, as it failed


def test_settings_hash_and_job_path_are_the_records_names(tmp_path):
    # sha256 of '{"a": 1, "b": [2]}' (keys sorted), its first 12 hex digits: the learning suite's config column.
    assert harness.settings_hash({"b": [2], "a": 1}) == hashlib.sha256(b'{"a": 1, "b": [2]}').hexdigest()[:12]
    assert harness.job_path(tmp_path, "DiffusionQL noise=0.1 a/b", 3) == tmp_path / "DiffusionQL_noise0.1_a-b__seed3.json"


def test_read_record_is_none_before_a_record_and_refuses_a_record_that_is_not_an_object(tmp_path):
    assert harness.read_record(tmp_path / "none.json") is None
    harness.write_record(tmp_path / "list.json", [1, 2])
    with pytest.raises(ValueError, match=r"list\.json must hold a job record, got list"):
        harness.read_record(tmp_path / "list.json")


def test_checkout_warnings_advise_a_pinned_worktree_for_an_edited_checkout():
    here = harness.REPOSITORY / "sb3_difffp"
    assert harness.checkout_warnings("c0ffee000000", "benchmarks/learning.py suite", here) == []
    (warning,) = harness.checkout_warnings("c0ffee000000+dirty", "benchmarks/learning.py suite", here)
    assert "differ from its commit (c0ffee000000+dirty)" in warning and "git worktree add --detach ../suite HEAD" in warning
    assert warning.endswith("PYTHONPATH=$PWD python benchmarks/learning.py suite")
    (elsewhere,) = harness.checkout_warnings("c0ffee000000", "benchmarks/learning.py suite", Path("/elsewhere/sb3_difffp"))
    assert elsewhere.startswith("the jobs would import sb3_difffp from /elsewhere/sb3_difffp, not from the checkout")
    commit = harness.checkout_commit()
    assert commit == "unknown" or len(commit.removesuffix("+dirty")) == 12
