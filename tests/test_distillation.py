"""
The average strategy as one policy (``average="distilled"``): the fit's known answer, a run's distilled averages on
disk (verified, reloaded, resumed after a kill), the same seed giving the same run, and best responses against them.
"""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

HERE = Path(__file__).resolve()
AGENTS = ["player_0", "player_1"]
TINY_FIT = {"episodes": 40, "gradient_steps": 30, "batch_size": 16, "policy_kwargs": {"net_arch": {"pi": [16], "qf": [4]}}}


def make_run(save_dir: Path, **overrides: Any) -> Any:
    """The fault-injection tests' tiny run (two iterations of SAC on hide and seek), each average distilled."""
    from test_fault_injection import make_run as tiny_run

    return tiny_run(save_dir, **{"average": "distilled", "distill_kwargs": TINY_FIT, **overrides})


def folder_state(save_dir: Path) -> dict[str, Any]:
    """What must not depend on how the run was made: the history (less its seconds) and every file's bytes."""
    history = json.loads((save_dir / "history.json").read_text())
    files = {
        str(path.relative_to(save_dir)): path.read_bytes()
        for path in sorted(save_dir.rglob("*"))
        if path.is_file() and path.name not in ("run.lock", "history.json", "progress.csv")
    }
    return {"history": [{k: v for k, v in record.items() if k != "seconds"} for record in history], "files": files}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, dict[str, Any]]:
    save_dir = tmp_path_factory.mktemp("distilled")
    make_run(save_dir).learn()
    return save_dir, folder_state(save_dir)


# -- the fit ----------------------------------------------------------------------------------------------------------


class Constant:
    """A pure strategy: the same action everywhere."""

    def __init__(self, value: float):
        self.value = value

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False) -> Any:
        rows = np.asarray(observation).reshape(-1, 1)
        return np.full((len(rows), 1), self.value, dtype=np.float32), state


@pytest.mark.parametrize(
    "weights, tolerance",
    [((1 / 2, 1 / 2), 0.015), ((1 / 3, 2 / 3), 0.02), pytest.param((2 / 3, 1 / 3), 0.02, marks=pytest.mark.slow)],
)
def test_a_mixture_of_two_pure_strategies_distils_to_their_weights(weights, tolerance):
    from sb3_difffp.common.uniform import UniformRandomPolicy
    from sb3_difffp.envs.one_shot import hide_and_seek
    from sb3_difffp.fictitious_play.distill_checks import check_distillation
    from sb3_difffp.fictitious_play.distillation import distil_mixture
    from sb3_difffp.fictitious_play.mixture import MixturePolicy

    game = hide_and_seek()
    observation_space, action_space = game.observation_space("player_0"), game.action_space("player_0")
    fit = {"episodes": 600, "policy_kwargs": {"net_arch": {"pi": [128, 128], "qf": [4]}}}
    settings = check_distillation("distilled", fit, {"player_0": observation_space}, {"player_0": action_space})
    profile = {
        "player_0": MixturePolicy([Constant(-0.6), Constant(0.6)], weights, seed=0, observation_space=observation_space),
        "player_1": UniformRandomPolicy(action_space, seed=0),
    }
    policy = distil_mixture(hide_and_seek, "player_0", profile, (observation_space, action_space), settings, seed=1)
    actions, _ = policy.predict(np.zeros((20_000, 1), dtype=np.float32))
    near = np.abs(np.abs(actions[:, 0]) - 0.6) < 0.05
    assert near.mean() > 0.9  # two sharp modes, not one Gaussian between them
    # The pairs hold the weights exactly (member quotas); the v-prediction fit, averaged over its last steps, puts the
    # mass of equal modes within 0.01 of 1/2 (the coarsest step decides it: see POLICY_DEFAULTS); the ancestral steps
    # widened by the fitted error of the clean-action estimate keep unequal ones (with the posterior's variance alone,
    # 0.30 for 1/3). Measured here (fit seeds 1, 2, 3): 0.506, 0.499, 0.496 for 1/2; 0.338, 0.340, 0.331 for 1/3;
    # 0.659, 0.669, 0.666 for 2/3.
    assert np.mean(actions[:, 0] < 0) == pytest.approx(weights[0], abs=tolerance)


def test_the_episodes_are_shared_out_by_the_weights_not_drawn():
    from sb3_difffp.fictitious_play.distillation import member_quotas

    assert member_quotas(np.array([1 / 3, 2 / 3]), 600).tolist() == [200, 400]
    assert member_quotas(np.array([0.25, 0.25, 0.5]), 10).tolist() == [3, 2, 5]  # a tie of remainders: the first
    assert member_quotas(np.array([0.0, 1.0, 3.0]), 7).tolist() == [0, 2, 5]  # 1.75, 5.25: the larger remainder
    assert member_quotas(np.array([0.1] * 10), 1000).tolist() == [100] * 10


def test_the_games_of_a_distillation_are_seeded_with_python_integers():
    # gymnasium's seeding (MPE's reset) refuses numpy integers, which the members' quotas are.
    from sb3_difffp.common.uniform import UniformRandomPolicy
    from sb3_difffp.envs.one_shot import hide_and_seek
    from sb3_difffp.fictitious_play.distill_checks import check_distillation
    from sb3_difffp.fictitious_play.distillation import distil_mixture
    from sb3_difffp.fictitious_play.mixture import MixturePolicy

    def strict_game():
        game = hide_and_seek()
        reset = game.reset

        def checked_reset(seed=None, options=None):
            assert seed is None or type(seed) is int, f"seed {seed!r} of type {type(seed).__name__}"
            return reset(seed=seed, options=options)

        game.reset = checked_reset
        return game

    game = hide_and_seek()
    spaces = game.observation_space("player_0"), game.action_space("player_0")
    settings = check_distillation("distilled", TINY_FIT, {"player_0": spaces[0]}, {"player_0": spaces[1]})
    profile = {
        "player_0": MixturePolicy([Constant(-0.5), Constant(0.5)], [0.5, 0.5], seed=0, observation_space=spaces[0]),
        "player_1": UniformRandomPolicy(spaces[1], seed=0),
    }
    distil_mixture(strict_game, "player_0", profile, spaces, settings, seed=1)


def test_a_distilled_policy_plays_the_quotas_of_its_members(monkeypatch):
    """The pairs of a mixture of two pure members hold each member's action exactly as often as its quota."""
    from sb3_difffp.common.uniform import UniformRandomPolicy
    from sb3_difffp.envs.one_shot import hide_and_seek
    from sb3_difffp.fictitious_play import distillation
    from sb3_difffp.fictitious_play.distill_checks import check_distillation
    from sb3_difffp.fictitious_play.mixture import MixturePolicy

    game = hide_and_seek()
    observation_space, action_space = game.observation_space("player_0"), game.action_space("player_0")
    settings = check_distillation("distilled", TINY_FIT, {"player_0": observation_space}, {"player_0": action_space})
    profile = {
        "player_0": MixturePolicy([Constant(-0.6), Constant(0.6)], [0.3, 0.7], seed=0, observation_space=observation_space),
        "player_1": UniformRandomPolicy(action_space, seed=0),
    }
    fitted = {}

    def record(policy, observations, actions, settings, seed):
        fitted["actions"] = actions
        return 0.0

    monkeypatch.setattr(distillation, "fit_average", record)
    distillation.distil_mixture(hide_and_seek, "player_0", profile, (observation_space, action_space), settings, seed=1)
    assert np.sum(fitted["actions"] < 0) == 12 and np.sum(fitted["actions"] > 0) == 28  # 0.3 and 0.7 of 40 episodes


def test_bad_distill_kwargs_name_the_value_and_what_is_allowed():
    from gymnasium import spaces

    from sb3_difffp.fictitious_play.distill_checks import check_distillation
    from sb3_difffp.fictitious_play.distillation import DISTILL_DEFAULTS

    box = {"p": spaces.Box(-1, 1, (1,))}
    assert check_distillation("mixture", None, box, box) is None
    assert check_distillation("distilled", None, box, box) == DISTILL_DEFAULTS  # the defaults, filled in
    with pytest.raises(ValueError, match="distill_kwargs key 'batchsize' is unknown: did you mean 'batch_size'"):
        check_distillation("distilled", {"batchsize": 3}, box, box)
    with pytest.raises(ValueError, match=r"distill_kwargs must be a dict \(keys policy, episodes"):
        check_distillation("distilled", [1], box, box)
    for tau in (0, 1.5, "0.1"):
        with pytest.raises(ValueError, match=r"distill_kwargs tau must be a number in \(0, 1\]"):
            check_distillation("distilled", {"tau": tau}, box, box)
    with pytest.raises(ValueError, match="refused by the diffusion policy of 'p': Unknown prediction 'x0'"):
        check_distillation("distilled", {"policy_kwargs": {"prediction": "x0"}}, box, box)


# -- a run ------------------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_distilled_averages_are_kept_scored_and_listed_in_the_fingerprint(finished):
    save_dir, state = finished
    for agent in AGENTS:
        for k in (1, 2):
            for suffix in ("safetensors", "json", "record.json"):
                assert f"distilled/{agent}/iteration_000{k}.{suffix}" in state["files"]
    for record in state["history"]:
        assert {"distilled/exploitability", "distilled/nash_conv", "nash_conv"} <= set(record)
        assert 0 <= record["distilled/nash_conv"] <= 2
    fingerprint = json.loads((save_dir / "run.json").read_text())["fingerprint"]
    assert fingerprint["average"] == "distilled" and fingerprint["opponent"] == "mixture"
    assert fingerprint["distill_kwargs"]["episodes"] == 40 and fingerprint["distill_kwargs"]["learning_rate"] == 1e-3


@pytest.mark.slow
def test_the_same_seed_gives_the_same_run(tmp_path, finished):
    make_run(tmp_path).learn()
    assert folder_state(tmp_path) == finished[1]


def test_a_reloaded_distilled_policy_gives_the_same_actions(finished):
    from sb3_difffp.fictitious_play.distillation import DistilledAverage
    from sb3_difffp.fictitious_play.mixture import MixturePolicy

    save_dir, _ = finished
    stored = json.loads((save_dir / "distilled" / "player_0" / "iteration_0002.json").read_text())
    assert stored["policy_kwargs"]["prediction"] == "v"  # recorded, as every sampling option, and rebuilt from the file
    assert np.shape(stored["policy_kwargs"]["x0_variances"]) == (10, 1)  # fitted with the weights, kept with them
    observations = np.zeros((64, 1), dtype=np.float32)
    first = make_run(save_dir)
    policy = first.average_policy("player_0", seed=3)
    assert isinstance(policy, DistilledAverage) and policy.iteration == 2
    assert isinstance(first.mixture_policy("player_0"), MixturePolicy)
    actions = policy.predict(observations)[0]
    reopened = make_run(save_dir).average_policy("player_0", seed=3)  # a new process's view: read from the files
    np.testing.assert_array_equal(reopened.predict(observations)[0], actions)
    # deterministic is ignored: the policy's randomness is the average strategy's
    np.testing.assert_array_equal(
        make_run(save_dir).average_policy("player_0", seed=3).predict(observations, deterministic=True)[0], actions
    )
    assert np.std(actions) > 0.05
    earlier = first.average_policy("player_1", n_best_responses=1)
    assert earlier.iteration == 1
    assert type(first.average_policy("player_1", n_best_responses=0)).__name__ == "UniformRandomPolicy"
    with pytest.raises(ValueError, match="no distilled average after 5 iterations"):
        first.average_policy("player_1", n_best_responses=5)


@pytest.mark.slow
def test_score_plays_best_responses_against_the_distilled_profile(tmp_path, finished):
    # Eq. 3 of the distilled averages, as of the mixtures: fresh best responses trained against the other player's
    # distilled policy, kept in a folder of their own, read back when asked again; a mixture run has none to score.
    import shutil

    from stable_baselines3 import SAC

    save_dir = tmp_path / "run"
    shutil.copytree(finished[0], save_dir)
    fp = make_run(save_dir)
    learner = dict(policy_kwargs=dict(net_arch=[8]), learning_starts=20, batch_size=16, buffer_size=200)
    distilled = fp.score(SAC, learner, timesteps=40)  # the run's average: the distilled one
    assert distilled == fp.score(SAC, learner, timesteps=40, average="distilled")
    mixture = fp.score(SAC, learner, timesteps=40, average="mixture")
    assert distilled["n_best_responses"] == mixture["n_best_responses"] == 2
    assert distilled["player_0/average_return"] != mixture["player_0/average_return"]  # another profile played
    folders = sorted(path.read_text() for path in (save_dir / "scores").rglob("settings.txt"))
    assert [folder.strip().endswith("|distilled") for folder in folders] == [False, True]
    jobs = [json.loads(path.read_text()) for path in (save_dir / "scores").rglob("*.json") if "reference" in path.name]
    assert jobs, "the scoring's best responses are kept"
    with pytest.raises(ValueError, match="average must be 'mixture' or, for a run made with average='distilled'"):
        fp.score(SAC, learner, timesteps=40, average="distiled")
    plain = tmp_path / "plain"
    make_run(plain, average="mixture", distill_kwargs=None).learn()
    with pytest.raises(ValueError, match="this run's average is 'mixture'"):
        make_run(plain, average="mixture", distill_kwargs=None).score(SAC, learner, timesteps=40, average="distilled")


def test_a_changed_distilled_file_is_refused(tmp_path, finished):
    import shutil

    from sb3_difffp.store import CheckpointIntegrityError

    save_dir = tmp_path / "run"
    shutil.copytree(finished[0], save_dir)
    weights = save_dir / "distilled" / "player_1" / "iteration_0002.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 1
    weights.write_bytes(bytes(data))
    with pytest.raises(CheckpointIntegrityError, match=r"iteration_0002\.safetensors is not the file recorded in"):
        make_run(save_dir).average_policy("player_1")


@pytest.mark.slow
def test_best_responses_train_against_the_distilled_opponent(tmp_path):
    from sb3_difffp.store.distilled import read_distilled_record

    fp = make_run(tmp_path, opponent="distilled", update="alternating", n_iterations=1).learn()
    assert fp.oracle.job(fp.pools, "player_0", 0).opponent_distilled is None  # after 0 iterations: the uniform member
    job = fp.oracle.job(fp.pools, "player_0", 1)
    directory, iteration, param_hash = job.opponent_distilled
    assert directory == fp.run_dir.distilled("player_1")
    assert iteration == 1 and param_hash == read_distilled_record(directory, 1)["param_hash"]
    opponent = job.environment().fp_envs[0].opponent
    assert type(opponent.policies[0]).__name__ == "DistilledAverage"
    # alternating: the second player's best response of iteration 2 trains against the first's distilled average of 2
    fp.learn(2)
    assert fp.oracle.job(fp.pools, "player_1", 1, opponent_best_responses=2).opponent_distilled[1] == 2


def test_the_gaussian_control_is_kept_and_reloaded(tmp_path):
    fp = make_run(tmp_path, n_iterations=1, distill_kwargs={**TINY_FIT, "policy": "gaussian", "policy_kwargs": {}}).learn()
    policy = make_run(tmp_path, n_iterations=1, distill_kwargs={**TINY_FIT, "policy": "gaussian", "policy_kwargs": {}})
    assert type(policy.average_policy("player_0").stored.policy).__name__ == "SquashedGaussianPolicy"
    assert "distilled/nash_conv" in fp.history[0]


# -- a kill while a distilled average is written ----------------------------------------------------------------------


def child(argv: list[str]) -> None:
    import torch as th

    th.set_num_threads(1)
    save_dir, name, n = Path(argv[0]), argv[1], int(argv[2])
    calls, replace = [0], os.replace

    def killing_replace(source: Any, destination: Any) -> None:
        if Path(destination).name == name and Path(destination).parent.parent.name == "distilled":
            calls[0] += 1
            if calls[0] == n:  # the file written under its temporary name, not renamed
                os.kill(os.getpid(), signal.SIGKILL)
        replace(source, destination)

    os.replace = killing_replace
    make_run(save_dir).learn()


@pytest.mark.parametrize(
    "name, n",
    [
        ("iteration_0002.record.json", 2),  # player_1's last record: its policy's files written, the record not
        pytest.param("iteration_0001.safetensors", 1, marks=pytest.mark.slow),  # player_0's first policy, half written
    ],
)
def test_a_run_killed_while_it_writes_a_distilled_average_resumes_as_an_uninterrupted_run(tmp_path, finished, name, n):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    killed = subprocess.run([sys.executable, str(HERE), str(tmp_path), name, str(n)], env=env, capture_output=True, text=True)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert make_run(tmp_path).learn().iteration == 2
    assert folder_state(tmp_path) == finished[1]


if __name__ == "__main__":
    child(sys.argv[1:])


# -- experiments: a config's keys and tournaments of the distilled averages -------------------------------------------


@pytest.mark.slow
def test_tournaments_play_the_distilled_averages_of_runs_made_with_average_distilled(tmp_path, capsys):
    import test_tournament

    from sb3_difffp import cli
    from sb3_difffp.experiments import load_run, run_experiment, tournament

    config = dict(test_tournament.TINY, seeds=[0], average="distilled", distill_kwargs=TINY_FIT)
    run_experiment(config, tmp_path / "distilled")
    run_experiment(dict(test_tournament.TINY, seeds=[0]), tmp_path / "mixture")
    runs = [load_run(tmp_path / "distilled"), load_run(tmp_path / "mixture")]
    assert (
        type(runs[0].average_policy(runs[0].seed_dirs[0], "player_0", 0, average="distilled")).__name__ == "DistilledAverage"
    )
    with pytest.raises(
        ValueError, match=r"mixture.seed0 holds no distilled average of 'player_.': was it run with average: distilled"
    ):
        tournament(runs, n_games=2, average="distilled")
    rows = tournament([runs[0], load_run(tmp_path / "distilled", name="again")], n_games=4, average="distilled")
    assert [row["games"] for row in rows] == [4, 4]
    assert cli.main(["tournament", str(tmp_path / "distilled"), str(tmp_path / "mixture"), "--average", "distilled"]) == 2
    assert "holds no distilled average" in capsys.readouterr().err
    # one average per run: a run's distilled average against its own mixture, the run twice by two names
    same = [f"distilled={tmp_path / 'distilled'}", f"mixture={tmp_path / 'distilled'}"]
    arguments = ["--games", "4", "--average", "distilled", "mixture", "--out", str(tmp_path / "t")]
    assert cli.main(["tournament", *same, *arguments]) == 0
    table = (tmp_path / "t" / "tournament.csv").read_text()
    assert "distilled" in table and "mixture" in table
    with pytest.raises(ValueError, match=r"a list of one per run \(2 runs\), got \['distilled'\]"):
        tournament(runs, n_games=2, average=["distilled"])
