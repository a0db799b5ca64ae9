"""
A new user's first hour: the main job runs the recommended rule and says so, the Python API says what it is doing
every few seconds, a negative exploitability is explained where it is printed (and only there), and the notebooks are
committed with every cell's output.
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_TD3
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback

import sb3_difffp.experiments
from sb3_difffp import FictitiousPlay
from sb3_difffp.cli import main
from sb3_difffp.common import progress
from sb3_difffp.envs.one_shot import hide_and_seek
from sb3_difffp.experiments import DEFAULT_EXPERIMENT, DEFAULT_RULE, load_config
from sb3_difffp.fictitious_play.exploitability import NEGATIVE_EXPLOITABILITY_NOTE, negative_note
from sb3_difffp.fictitious_play.history import IterationReport

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def test_the_main_job_runs_the_recommended_rule():
    config = load_config(DEFAULT_EXPERIMENT)
    assert (config.weighting, config.update, config.deterministic_members) == ("nash", "alternating", True)


def test_the_main_job_says_which_rule_it_runs_and_why_in_one_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(sb3_difffp.experiments, "run_experiment", lambda *args, **kwargs: [])
    assert main(["fp", "--out", str(tmp_path / "default")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == DEFAULT_RULE and "recommend" in DEFAULT_RULE and "\n" not in DEFAULT_RULE
    # A rule chosen on the command line is that rule, not the recommended one: no such line.
    assert main(["fp", "--out", str(tmp_path / "default"), "--weighting", "fictitious"]) == 0
    assert DEFAULT_RULE not in capsys.readouterr().out


class StepsSeen(BaseCallback):
    """Counts the training steps it is called at."""

    steps = 0

    def _on_step(self) -> bool:
        self.steps += 1
        return True


def tiny_run(save_dir: Path, **overrides) -> FictitiousPlay:
    kwargs = dict(n_iterations=1, br_timesteps=60, eval_episodes=3, save_dir=save_dir, seed=0, **overrides)
    return FictitiousPlay(hide_and_seek, TD3, TINY_TD3, **kwargs)


def test_the_api_says_what_it_does_every_few_seconds(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(progress, "HEARTBEAT_SECONDS", 0.01)
    fp = tiny_run(tmp_path / "run", verbose=1).learn()
    out = capsys.readouterr().out
    done = "0 of 1 iterations done (0 %), running for "
    assert f"fictitious play: iteration 1: best response of player_0 and player_1, {done}" in out
    assert f"fictitious play: iteration 1: payoff table (each new member against the other pool's), {done}" in out
    assert "iteration 1: exact NashConv " in out and "; exploitability " in out and " (learned lower bound" in out

    seen = StepsSeen()
    score = fp.score(TD3, dict(learning_starts=20), timesteps=30, callback=seen)
    out = capsys.readouterr().out
    stage = "scoring the average after 1 iterations with TD3 best responses of 30 steps"
    # The fraction of the scoring best responses' steps (one per player), counted as they train.
    lines = [line for line in out.splitlines() if line.startswith(f"fictitious play: {stage}, ")]
    fractions = [re.search(r", (\d+) of 60 best-response steps done \((\d+) %\), running for ", line) for line in lines]
    assert lines and all(fractions), lines
    done = [int(found.group(1)) for found in fractions]
    assert done == sorted(done) and done[-1] > 0
    assert seen.steps == 60  # the caller's callback still sees every step
    listed = StepsSeen()
    fp.score(TD3, dict(learning_starts=20), timesteps=20, callback=[listed])  # SB3 takes a list of callbacks too
    assert listed.steps == 40 and "of 40 best-response steps done" in capsys.readouterr().out
    assert f"{stage}: exploitability {score['exploitability']:.4f} ± " in out
    negative = min(score["exploitability"], score["player_0/exploitability"], score["player_1/exploitability"]) < 0
    assert (NEGATIVE_EXPLOITABILITY_NOTE in out) == negative


def test_verbose_0_is_silent(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(progress, "HEARTBEAT_SECONDS", 0.01)
    tiny_run(tmp_path / "run").learn()
    assert not capsys.readouterr().out


def test_the_progress_bar_shows_the_stage_at_once():
    with IterationReport(3, 0, progress_bar=True, verbose=0) as report:
        report.at("iteration 1: best response of player_0")
        assert report.heartbeat.bar.postfix == "iteration 1: best response of player_0"


@pytest.mark.parametrize(
    "values, noted",
    [([0.2, -0.01, 0.21], True), ([-0.5], True), ([0.2, 0.0, 0.2], False), (np.array([1e-9]), False)],
)
def test_a_negative_exploitability_and_only_one_is_explained(values, noted):
    assert (negative_note(values) == NEGATIVE_EXPLOITABILITY_NOTE) is noted
    assert (negative_note(values) is None) is not noted
    assert "\n" not in NEGATIVE_EXPLOITABILITY_NOTE and "--timesteps" in NEGATIVE_EXPLOITABILITY_NOTE


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_every_code_cell_of_a_notebook_is_committed_with_its_output(path):
    cells = json.loads(path.read_text())["cells"]
    missing = [index for index, cell in enumerate(cells) if cell["cell_type"] == "code" and not cell.get("outputs")]
    assert not missing, f"{path.name}: code cells {missing} have no output; run it with jupyter execute --inplace"


def test_the_runs_own_negative_exploitability_is_explained_once(capsys):
    from sb3_difffp.fictitious_play.exploitability import NEGATIVE_OWN_EXPLOITABILITY_NOTE

    with IterationReport(4, 0, progress_bar=False, verbose=1) as report:
        report.done({"iteration": 1, "exploitability": 0.3})
        assert NEGATIVE_OWN_EXPLOITABILITY_NOTE not in capsys.readouterr().out
        report.done({"iteration": 2, "exploitability": -0.2})
        report.done({"iteration": 3, "exploitability": -0.1})
    out = capsys.readouterr().out
    assert out.count(NEGATIVE_OWN_EXPLOITABILITY_NOTE) == 1 and "br_timesteps" in NEGATIVE_OWN_EXPLOITABILITY_NOTE
    assert out.index("iteration 2: exploitability -0.2000") < out.index(NEGATIVE_OWN_EXPLOITABILITY_NOTE)
