"""A digest of what small fictitious-play runs produce, to check that a refactoring changes no behaviour.

Runs a tiny run of every game (the one-shot games, MPE-adversary, racing) with diffusion and SB3 learners, a
tournament and reference scorings, and writes their histories, pool manifests (member ids, weights, parameter
hashes), tournament rows and scores to one JSON file. ``tests/test_behaviour.py`` compares a fresh digest with
``tests/data/behaviour_snapshot.json``, floats within the rounding of another CPU model (:func:`differences`). A
change that is meant to change results (a learner's default, an evaluation seed) writes the file anew, and says so
in its commit::

    OMP_NUM_THREADS=1 python tests/behaviour_snapshot.py --out tests/data/behaviour_snapshot.json
    OMP_NUM_THREADS=1 python tests/behaviour_snapshot.py --out /tmp/after.json --compare tests/data/behaviour_snapshot.json
"""

import argparse
import json
import math
import re
import tempfile
from pathlib import Path
from typing import Any

import torch as th

from sb3_difffp.experiments import load_run, run_experiment, score_runs, tournament

SMALL = {"learning_starts": 20, "batch_size": 16, "policy_kwargs": "dict(net_arch=[16])"}
RUNS = {
    "hide_and_seek-diffusion_ql": dict(game="hide_and_seek", algo="diffusion_ql", br_timesteps=60),
    "saddle-td3": dict(game="saddle", algo="td3", br_timesteps=60, weighting="linear"),
    "sum_game_2d-qsm": dict(game="sum_game_2d", algo="qsm", br_timesteps=60),
    "mpe-diffusion_ql": dict(game="mpe_adversary", algo="diffusion_ql", br_timesteps=50),
    "mpe-sac": dict(game="mpe_adversary", algo="sac", br_timesteps=50, weighting="self_play"),
    "racing-sac": dict(game="racing", algo="sac", br_timesteps=30, env_kwargs={"max_steps": 15}),
}


# SHA-256 digests of parameters: equal only where every float is, which holds on one CPU, not across CPU models.
DIGEST = re.compile(r"[0-9a-f]{64}")
# How far one result may round differently on another CPU model (its math libraries take other code paths); a change
# of behaviour moves results by far more.
RELATIVE, ABSOLUTE = 1e-5, 1e-6


def differences(now: Any, record: Any, path: str = "") -> list[str]:
    """
    Where ``now`` differs from ``record``: structure, strings and integers exactly, floats within the rounding of
    another CPU, and digests (of floats) not at all.
    """
    if isinstance(record, dict) and isinstance(now, dict):
        if sorted(now) != sorted(record):
            return [f"{path}: keys {sorted(now)} against {sorted(record)}"]
        return [found for key in record for found in differences(now[key], record[key], f"{path}/{key}")]
    if isinstance(record, list) and isinstance(now, list):
        if len(now) != len(record):
            return [f"{path}: {len(now)} items against {len(record)}"]
        return [found for i, (a, b) in enumerate(zip(now, record)) for found in differences(a, b, f"{path}[{i}]")]
    if isinstance(record, float) and isinstance(now, (int, float)) and not isinstance(now, bool):
        return [] if math.isclose(now, record, rel_tol=RELATIVE, abs_tol=ABSOLUTE) else [f"{path}: {now} against {record}"]
    if isinstance(record, str) and isinstance(now, str) and DIGEST.fullmatch(record) and DIGEST.fullmatch(now):
        return []
    return [] if now == record and type(now) is type(record) else [f"{path}: {now!r} against {record!r}"]


TIMINGS = ("seconds",)  # wall-clock figures: the only fields two identical runs may differ in


def without_timings(data: Any) -> Any:
    if isinstance(data, dict):
        return {key: without_timings(value) for key, value in data.items() if key not in TIMINGS}
    if isinstance(data, list):
        return [without_timings(value) for value in data]
    return data


def folder_digest(folder: Path) -> dict[str, Any]:
    """
    Every JSON file of a run folder (history, run, manifests) but its timings, by relative path; run.json without the
    fingerprint of the settings and the run's config (records of what the run was given, not of what it produced).
    """
    digest = {
        str(path.relative_to(folder)): without_timings(json.loads(path.read_text()))
        for path in sorted(folder.rglob("*.json"))
        if not path.name.startswith(".")
    }
    for name, data in digest.items():
        if Path(name).name == "run.json":
            for key in ("fingerprint", "config", "config_unavailable"):
                data.pop(key, None)
    return digest


def snapshot(root: Path) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for name, spec in RUNS.items():
        config = {"hyperparams": SMALL, "n_iterations": 2, "eval_episodes": 3, "seeds": [0], **spec}
        run_experiment(config, root / name)
        result[name] = folder_digest(root / name)
    mpe = [load_run(root / "mpe-diffusion_ql"), load_run(root / "mpe-sac")]
    result["tournament"] = tournament(mpe, n_games=4, seed=1)
    result["scores"] = score_runs(mpe, "td3", SMALL, timesteps=40, n_best_responses=[0, 2])
    one_shot = [load_run(root / "hide_and_seek-diffusion_ql")]
    result["one_shot_scores"] = score_runs(one_shot, "sac", SMALL, timesteps=40, n_best_responses=[1, 2])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path, default=None, help="a snapshot to compare with (exit 1 if different)")
    args = parser.parse_args()
    th.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        result = snapshot(Path(tmp))
    text = json.dumps(result, indent=1, sort_keys=True, default=str)
    args.out.write_text(text)
    if args.compare is not None:
        before = json.loads(args.compare.read_text())
        after = json.loads(text)
        different = differences(after, before)
        print("the same, within rounding" if not different else f"different ({len(different)}): {different[:10]}")
        raise SystemExit(1 if different else 0)


if __name__ == "__main__":
    main()
