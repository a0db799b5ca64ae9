"""Same seed, same runs: small runs of every game give the pools, histories, tournaments and scores on record."""

import json
from pathlib import Path

import pytest
import torch as th
from behaviour_snapshot import differences, snapshot

RECORD = Path(__file__).parent / "data" / "behaviour_snapshot.json"


@pytest.fixture
def one_torch_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)  # the record was made with one thread: reductions in another order round differently
    yield
    th.set_num_threads(threads)


@pytest.mark.slow
def test_small_runs_of_every_game_match_the_record(tmp_path, one_torch_thread):
    # json round trip: the record holds JSON types (tuples become lists)
    now = json.loads(json.dumps(snapshot(tmp_path), sort_keys=True, default=str))
    record = json.loads(RECORD.read_text())
    assert sorted(now) == sorted(record)
    different = differences(now, record)
    assert not different, (
        f"{different[:5]} ({len(different)} in all) differ from {RECORD.name}: if the change is meant to change results, "
        "write the record anew (tests/behaviour_snapshot.py) and say so in the commit."
    )


def test_the_record_comparison_allows_rounding_only():
    record = {"a": [1.0, "x", 3], "digest": "0" * 64}
    assert differences({"a": [1.0 + 1e-9, "x", 3], "digest": "f" * 64}, record) == []
    assert differences({"a": [1.001, "x", 3], "digest": "0" * 64}, record) == ["/a[0]: 1.001 against 1.0"]
    assert differences({"a": [1.0, "y", 3], "digest": "0" * 64}, record) == ["/a[1]: 'y' against 'x'"]
    assert differences({"a": [1.0, "x", 4], "digest": "0" * 64}, record) == ["/a[2]: 4 against 3"]
    assert differences({"a": [1.0, "x"], "digest": "0" * 64}, record) == ["/a: 2 items against 3"]
    assert differences({"a": [1.0, "x", 3]}, record) == [": keys ['a'] against ['a', 'digest']"]
