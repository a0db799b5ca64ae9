"""Same seed, same runs: small runs of every game give the pools, histories, tournaments and scores on record."""

import json
from pathlib import Path

import pytest
import torch as th
from behaviour_snapshot import snapshot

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
    different = [key for key in sorted(record) if now[key] != record[key]]
    assert not different, (
        f"{different} differ from {RECORD.name}: if the change is meant to change results, write the record anew "
        "(tests/behaviour_snapshot.py) and say so in the commit."
    )
