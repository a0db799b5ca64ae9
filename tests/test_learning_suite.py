"""The learning suite's harness (benchmarks/learning.py, configs.py, suite_results.py): exact resumption, rl-zoo3's
entries, the CSV's columns, the normalised scores and the rule for changing a default."""

import csv
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import configs  # noqa: E402
import harness  # noqa: E402
import learning  # noqa: E402
import suite_results  # noqa: E402

SUITE = learning.Suite({"Easy-v0": 10_000, "Hard-v0": 10_000}, eval_every=5_000)


def job_record(config: str, env: str, seed: int, returns: dict[int, float], config_hash: str = "abc123") -> dict:
    return {
        "format": learning.RECORD_FORMAT,
        "config": config,
        "env": env,
        "seed": seed,
        "config_hash": config_hash,
        "commit": "c0ffee000000",
        "evals": {str(step): value for step, value in returns.items()},
        "evals_stochastic": {str(step): value - 1.0 for step, value in returns.items()},
    }


def suite_rows(tmp_path: Path, finals: dict[str, dict[str, list[float]]]) -> list[dict]:
    """A CSV of the toy suite: each algorithm's final returns per task over seeds 0.., the uniform policy at 0."""
    records = [
        job_record(name, env, seed, {5_000: value / 2, 10_000: value})
        for name, tasks in finals.items()
        for env, values in tasks.items()
        for seed, value in enumerate(values)
    ]
    random = {"returns": {f"{env} {seed}": 0.0 for env in SUITE.tasks for seed in range(5)}, "commit": "c0ffee000000"}
    path = suite_results.write_suite_csv(records, random, tmp_path / "suite.csv")
    return suite_results.read_suite_csv(path)


def test_csv_has_the_suite_columns_and_keeps_other_configurations(tmp_path):
    path = tmp_path / "results" / "mujoco.csv"
    first = job_record("SAC", "Easy-v0", 0, {5_000: 10.0, 10_000: 20.0}, config_hash="aaa")
    suite_results.write_suite_csv([first], {"returns": {"Easy-v0 0": -3.5}, "commit": "c0ffee000000"}, path)
    with open(path, newline="") as file:
        reader = csv.DictReader(file)
        assert tuple(reader.fieldnames) == ("algorithm", "env", "seed", "step", "mode", "return", "commit", "config")
        rows = list(reader)
    assert len(rows) == 5  # two steps in two modes, and the uniform policy's row
    assert {(r["step"], r["mode"], r["return"]) for r in rows if r["algorithm"] == "SAC"} == {
        ("5000", "deterministic", "10"),
        ("10000", "deterministic", "20"),
        ("5000", "stochastic", "9"),
        ("10000", "stochastic", "19"),
    }
    assert {r["commit"] for r in rows} == {"c0ffee000000"} and {r["config"] for r in rows} == {"aaa", "uniform"}
    # Another configuration of SAC adds its rows; the same configuration again replaces its own.
    changed = job_record("SAC", "Easy-v0", 0, {5_000: 11.0, 10_000: 21.0}, config_hash="bbb")
    again = job_record("SAC", "Easy-v0", 0, {5_000: 12.0, 10_000: 22.0}, config_hash="aaa")
    suite_results.write_suite_csv([changed, again], None, path)
    rows = suite_results.read_suite_csv(path)
    assert len(rows) == 9
    assert {r["return"] for r in rows if r["config"] == "aaa" and r["mode"] == "deterministic"} == {12.0, 22.0}


def test_the_csv_command_writes_the_run_folders_rows_and_a_fresh_checkout_skips_them(tmp_path, monkeypatch):
    # The run folders stay on the machine that ran them: a checkout without them must take the tracked rows as done.
    monkeypatch.setattr(harness, "LOGS", tmp_path / "logs")
    monkeypatch.setattr(learning, "SUITES", {"toy": SUITE})
    monkeypatch.setattr(learning, "default_csv", lambda suite: tmp_path / "results" / f"{suite}.csv")
    monkeypatch.setattr(configs, "full_settings_of", lambda config, env_id: ({"config": config}, None))
    settings_hash = harness.settings_hash({"config": "SAC"})
    done = job_record("SAC", "Easy-v0", 0, {5_000: 10.0, 10_000: 20.0}, config_hash=settings_hash)
    half = job_record("SAC", "Hard-v0", 0, {5_000: 1.0}, config_hash=settings_hash)
    for record in (done, half):
        out = learning.suite_out("toy", record["env"])
        out.mkdir(parents=True)
        (out / "SAC__seed0.json").write_text(json.dumps(record))
    random = {"commit": "c0ffee000000", "returns": {"Easy-v0 0": -3.5, "Hard-v0 0": -1.0}}
    (tmp_path / "logs" / "suite" / "toy" / "random.json").write_text(json.dumps(random))
    learning.csv(type("Args", (), {"suite": "toy", "csv": None})())
    rows = suite_results.read_suite_csv(tmp_path / "results" / "toy.csv")
    assert len(rows) == 4 + 2 + 2  # Easy's two steps and Hard's one, in two modes; the uniform policy's two rows
    assert {r["return"] for r in rows if r["algorithm"] == "random"} == {-3.5, -1.0}
    shutil.rmtree(tmp_path / "logs")
    jobs = learning.suite_jobs("toy", ["SAC"], None, [0])
    assert [(job[0], job[5]) for job in jobs] == [("SAC", "Hard-v0")]  # Easy's rows are all there, Hard's are not


def test_the_suite_warns_when_its_jobs_would_import_an_edited_working_tree(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(harness, "LOGS", tmp_path / "logs")
    monkeypatch.setattr(learning, "SUITES", {"toy": SUITE})
    monkeypatch.setattr(learning, "random_returns", lambda suite: None)
    monkeypatch.setattr(learning, "suite_jobs", lambda *args: [])
    monkeypatch.setattr(learning, "run_pool", lambda jobs, workers: None)
    args = type("Args", (), {"suite": "toy", "envs": None, "algorithms": ["SAC"], "seeds": None, "workers": 1})()
    monkeypatch.setattr(harness, "checkout_commit", lambda: "c0ffee000000")
    learning.suite(args)
    assert "differ from its commit" not in capsys.readouterr().err
    monkeypatch.setattr(harness, "checkout_commit", lambda: "c0ffee000000+dirty")
    learning.suite(args)
    err = capsys.readouterr().err
    assert err.startswith("warning: this checkout's package or benchmarks/configs.py differ from its commit (c0ffee000000+")
    assert "git worktree add --detach ../suite HEAD" in err and "PYTHONPATH=$PWD python benchmarks/learning.py suite" in err


def test_csv_with_other_columns_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("algorithm,env,seed,return\nSAC,Easy-v0,0,1\n")
    with pytest.raises(ValueError, match=r"other\.csv has the columns .* not the suite's"):
        suite_results.read_suite_csv(path)


def test_scores_put_random_at_zero_and_sac_final_iqm_at_one(tmp_path):
    rows = suite_rows(tmp_path, {"SAC": {"Easy-v0": [10, 20, 30, 40, 50], "Hard-v0": [1, 2, 3, 4, 5]}})
    scale = suite_results.Scale(rows, SUITE.tasks)
    # IQM of 10..50 (the middle half of five values: 20, 30, 40 and halves of 10 and 50 by trim_mean) is 30.
    assert scale.top[("Easy-v0", "deterministic")] == pytest.approx(30.0)
    assert scale.score(30.0, "Easy-v0", "deterministic") == pytest.approx(1.0)
    assert scale.score(0.0, "Hard-v0", "deterministic") == pytest.approx(0.0)
    assert scale.top[("Hard-v0", "stochastic")] == pytest.approx(2.0)  # the stochastic returns are one lower
    matrix = suite_results.score_matrix(suite_results.select(rows, "SAC"), scale, "deterministic", ["Easy-v0", "Hard-v0"])
    assert matrix.shape == (5, 2) and suite_results.iqm(matrix) == pytest.approx(1.0)


def test_iqm_and_optimality_gap_match_rliable():
    metrics = pytest.importorskip("rliable.metrics")
    scores = np.random.default_rng(3).normal(1.0, 0.5, size=(5, 4))
    assert suite_results.iqm(scores) == pytest.approx(metrics.aggregate_iqm(scores))
    assert suite_results.optimality_gap(scores) == pytest.approx(metrics.aggregate_optimality_gap(scores))


def test_compare_passes_a_candidate_ahead_on_every_task(tmp_path):
    rows = suite_rows(
        tmp_path,
        {
            "SAC": {"Easy-v0": [10, 11, 12, 13, 14], "Hard-v0": [10, 11, 12, 13, 14]},
            "New": {"Easy-v0": [20, 21, 22, 23, 24], "Hard-v0": [15, 16, 17, 18, 19]},
        },
    )
    text = suite_results.compare_configurations(rows, "New", "SAC", SUITE, mode="deterministic", reps=500)
    # Scores: New's Easy 20..24 / 12, Hard 15..19 / 12; SAC's are 1 +- 1/6. The IQM difference is (22+17)/2/12 - 1.
    assert f"difference {(22 + 17) / 24 - 1:+.3f}" in text
    assert "| Easy-v0 | 22.0 | 12.0 | +83.3% |" in text
    assert "deterministic: passes" in text and "verdict: the candidate may become the default" in text


def test_compare_refuses_a_candidate_with_one_task_more_than_ten_percent_below(tmp_path):
    rows = suite_rows(
        tmp_path,
        {
            "SAC": {"Easy-v0": [10, 11, 12, 13, 14], "Hard-v0": [10, 11, 12, 13, 14]},
            "New": {"Easy-v0": [40, 41, 42, 43, 44], "Hard-v0": [9, 10, 10, 10, 11]},  # Hard's median 10 against 12
        },
    )
    text = suite_results.compare_configurations(rows, "New", "SAC", SUITE, mode="deterministic", reps=500)
    assert "| Hard-v0 | 10.0 | 12.0 | -16.7% |" in text
    assert "worst task's change of the median: -16.7%" in text
    assert "deterministic: does not pass" in text and "verdict: keep the baseline" in text


def test_compare_withholds_the_verdict_on_a_screen(tmp_path):
    # Ahead on every seed, but on 3 of the suite's 5 seeds and one of its two tasks: a screen, not a decision.
    rows = suite_rows(tmp_path, {"SAC": {"Easy-v0": [10, 11, 12]}, "New": {"Easy-v0": [20, 21, 22]}})
    text = suite_results.compare_configurations(rows, "New", "SAC", SUITE, mode="deterministic", reps=500)
    assert "deterministic: passes" in text
    assert text.splitlines()[-1] == (
        "verdict: none, a screen (1 of the suite's 2 tasks, the baseline on 3 of the suite's 5 seeds, the candidate on "
        "3 of the suite's 5 seeds); the screen passes"
    )


def test_compare_selects_by_commit_or_configuration_prefix(tmp_path):
    rows = suite_rows(tmp_path, {"SAC": {"Easy-v0": [10, 11, 12], "Hard-v0": [10, 11, 12]}})
    assert suite_results.select(rows, "SAC@abc").config == "abc123"
    assert suite_results.select(rows, "SAC@c0ffee").config == "abc123"
    with pytest.raises(ValueError, match=r"no rows of 'SAC' at 'zzz'"):
        suite_results.select(rows, "SAC@zzz")
    with pytest.raises(ValueError, match=r"no rows of 'TD4': there are \['SAC', 'random'\]"):
        suite_results.select(rows, "TD4")


def test_report_gives_every_algorithm_its_iqm_and_gap(tmp_path):
    pytest.importorskip("rliable")
    rows = suite_rows(
        tmp_path,
        {
            "SAC": {"Easy-v0": [10, 11, 12, 13, 14], "Hard-v0": [10, 11, 12, 13, 14]},
            "TD3": {"Easy-v0": [5, 6, 6, 6, 7], "Hard-v0": [5, 6, 6, 6, 7]},
        },
    )
    text = suite_results.suite_report(rows, SUITE, figures=str(tmp_path / "figures"), reps=200)
    assert "| SAC | deterministic | 2 | 5 | 1.00 [" in text and "| TD3 | deterministic | 2 | 5 | 0.50 [" in text
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == [
        "iqm_steps_deterministic.png",
        "iqm_steps_stochastic.png",
        "performance_profile_deterministic.png",
        "performance_profile_stochastic.png",
    ]


def test_zoo_entries_are_rl_zoo3s_for_the_v4_task():
    entry, kwargs = configs.zoo_entry("td3", "HalfCheetah-v5")
    assert entry.endswith("td3.yml HalfCheetah-v4")
    assert kwargs["policy_kwargs"] == {"net_arch": [400, 300]} and kwargs["learning_starts"] == 10_000
    assert (kwargs["action_noise"].kind, kwargs["action_noise"].std) == ("normal", 0.1)
    _, crossq, _ = configs.resolve_config("CrossQ", "Ant-v5")
    assert crossq["policy_kwargs"]["net_arch"] == {"pi": [256, 256], "qf": [1024, 1024]}  # rl-zoo3's 2048, narrowed
    with pytest.raises(KeyError, match="has no entry 'Nowhere-v4'"):
        configs.zoo_entry("sac", "Nowhere-v5")


@pytest.mark.slow
@pytest.mark.parametrize("config", ["SAC", "CrossQ"])  # CrossQ: its batch renormalisation's statistics too
def test_a_resumed_job_gives_the_uninterrupted_one_to_the_bit(tmp_path, config):
    checkpoints = [150, 300]
    learning.run_job(config, 0, checkpoints, 1, str(tmp_path / "whole"), "Pendulum-v1")
    learning.run_job(config, 0, checkpoints[:1], 1, str(tmp_path / "parts"), "Pendulum-v1")  # as if killed after 150
    learning.run_job(config, 0, checkpoints, 1, str(tmp_path / "parts"), "Pendulum-v1")
    whole, parts = (json.loads(harness.job_path(tmp_path / name, config, 0).read_text()) for name in ("whole", "parts"))
    assert whole["evals"] == parts["evals"] and whole["evals_stochastic"] == parts["evals_stochastic"]
    assert whole["state"]["policy_sha256"] == parts["state"]["policy_sha256"]
    assert whole["state"]["state_sha256"] == parts["state"]["state_sha256"]  # optimizers, log_ent_coef, buffer
    assert sorted(p.name for p in harness.job_path(tmp_path / "parts", config, 0).with_suffix(".state").iterdir()) == [
        "step300.policy.safetensors",
        "step300.state.json",
        "step300.state.safetensors",
    ]
    assert whole["zoo_entry"].endswith(f"{config.lower()}.yml Pendulum-v1") and whole["versions"]["stable_baselines3"]


def test_a_tampered_training_state_is_refused_naming_the_file(tmp_path):
    from sb3_difffp.store.inert import CheckpointIntegrityError

    learning.run_job("SAC", 0, [120], 1, str(tmp_path), "Pendulum-v1")
    state = harness.job_path(tmp_path, "SAC", 0).with_suffix(".state") / "step120.policy.safetensors"
    state.write_bytes(state.read_bytes()[:-1] + b"\0")
    with pytest.raises(CheckpointIntegrityError, match=r"step120\.policy\.safetensors is not the file recorded"):
        learning.run_job("SAC", 0, [120, 240], 1, str(tmp_path), "Pendulum-v1")


def test_a_job_of_other_settings_is_refused(tmp_path):
    path = harness.job_path(tmp_path, "SAC", 0)
    path.write_text(json.dumps({**job_record("SAC", "Pendulum-v1", 0, {150: 1.0}), "config_hash": "elsewhere"}))
    with pytest.raises(ValueError, match="made with other settings of 'SAC'"):
        learning.run_job("SAC", 0, [150, 300], 1, str(tmp_path), "Pendulum-v1")
