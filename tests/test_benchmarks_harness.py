"""The benchmarks' shared steps (``benchmarks/harness.py``): records written whole, the resume checks, the machine's record."""

import argparse
import json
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
