"""Bad values refused in one line naming what is wrong, before anything is written, and tampered run files on resume."""

import json

import numpy as np
import pytest
import yaml
from conftest import TINY_CONFIG as TINY  # a config that runs in about a second
from gymnasium import spaces
from stable_baselines3 import SAC
from test_fault_injection import make_run

from sb3_difffp.cli import main
from sb3_difffp.envs.one_shot import OneShotZeroSumGame
from sb3_difffp.experiments import load_config
from sb3_difffp.experiments.hyperparams import ConfigError
from sb3_difffp.fictitious_play import CheckpointPool
from sb3_difffp.store import ManifestError

BASE = {"game": "hide_and_seek", "algo": "sac", "n_iterations": 1, "br_timesteps": 10}


@pytest.mark.parametrize(
    "hyperparams, message",
    [
        ({"gradient_steps": 0}, "gradient_steps 0 never trains the best response"),
        ({"policy_kwargs": "dict(net_arch=[0])"}, r"net_arch \[0\] must list layer widths, integers >= 1"),
        ({"policy_kwargs": "dict(net_arch=[-32, 32])"}, r"net_arch \[-32, 32\] must list layer widths"),
        ({"policy_kwargs": "dict(net_arch=dict(pi=[8], qf=[0]))"}, "must list layer widths"),
    ],
)
def test_a_config_whose_best_response_cannot_learn_is_refused(hyperparams, message):
    with pytest.raises(ConfigError, match=message):
        load_config(dict(BASE, hyperparams=hyperparams))


def test_a_config_with_layer_widths_of_sb3s_dict_form_is_accepted():
    load_config(dict(BASE, hyperparams={"policy_kwargs": "dict(net_arch=dict(pi=[8], qf=[8, 8]))"}))


@pytest.mark.parametrize("seed", [0.5, "0", -1, True])
def test_a_bad_seed_is_refused_before_the_folder_is_made(tmp_path, seed):
    with pytest.raises(ValueError, match=rf"seed must be an integer >= 0, got {seed!r}"):
        make_run(tmp_path / "run", seed=seed)
    assert not (tmp_path / "run").exists()


def test_a_manifest_whose_player_is_not_a_name_is_refused(tmp_path):
    make_run(tmp_path / "run", n_iterations=1).learn()
    manifest = tmp_path / "run" / "pools" / "player_0" / "manifest.json"
    data = json.loads(manifest.read_text())
    data["agent"] = ["player_0"]
    manifest.write_text(json.dumps(data))
    with pytest.raises(ManifestError, match=r"manifest\.json is invalid: 'agent' must be the player's name"):
        CheckpointPool.load(manifest.parent)


@pytest.mark.parametrize("value", ["high", float("nan"), None, [1.0]])
def test_a_history_record_that_is_not_numbers_is_refused_on_resume(tmp_path, value):
    make_run(tmp_path / "run", n_iterations=1).learn()
    history = tmp_path / "run" / "history.json"
    records = json.loads(history.read_text())
    records[0]["exploitability"] = value
    history.write_text(json.dumps(records))
    with pytest.raises(ValueError, match=r"history\.json holds 'exploitability': .* in iteration 1: every value of a record"):
        make_run(tmp_path / "run")


# -- every check before the first write: the API ---------------------------------------------------------------------


class UnboundedActions(OneShotZeroSumGame):
    def __init__(self):
        super().__init__(lambda a, b: (a * b).sum(axis=1), name="unbounded")
        self.action_spaces = {
            agent: spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32) for agent in self.possible_agents
        }


class WrongObservationShape(OneShotZeroSumGame):
    """Declares observations of shape (1,) and returns shape (3,)."""

    def __init__(self):
        super().__init__(lambda a, b: (a * b).sum(axis=1), name="wrong_shape")

    def _observations(self):
        return {agent: np.zeros(3, dtype=np.float32) for agent in self.possible_agents}


class RewardAtStep(OneShotZeroSumGame):
    """Gives player_1 the reward ``value`` at its one step."""

    value = float("nan")

    def __init__(self):
        super().__init__(lambda a, b: (a * b).sum(axis=1), name="bad_reward")

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        return observations, {**rewards, "player_1": self.value}, terminations, truncations, infos


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"env_fn": UnboundedActions}, r"Player 'player_0' has an unbounded action space"),
        ({"env_fn": WrongObservationShape}, r"Player 'player_0' observes arrays of shape \(3,\) where .* declares \(1,\)"),
        ({"weighting": lambda k: 2.0}, r"returned alpha_0 = 2.0: a mixing rate must lie in \(0, 1\]"),
        ({"weighting": lambda k: float("nan")}, r"returned alpha_0 = nan"),
        ({"weighting": lambda k: -0.5 if k == 2 else 0.5}, r"returned alpha_2 = -0.5"),
        (
            {"algo_kwargs": {"learnin_starts": 20}},
            r"'learnin_starts' is not a hyperparameter of SAC: did you mean 'learning_starts'",
        ),
        ({"algo_kwargs": {"gamma": 2}}, r"algo_kwargs of 'player_0' are refused by SAC: gamma must be a number in \[0, 1\]"),
        ({"algo_kwargs": {"device": "tpu9"}}, r"device 'tpu9' is not a torch device"),
        ({"algo_kwargs": {"policy_kwargs": {"net_arch": [-32, 32]}}}, r"net_arch \[-32, 32\] must list layer widths"),
        ({"algo_kwargs": {"gradient_steps": 0}}, "gradient_steps 0 never trains the best response"),
        ({"algo_kwargs": {"train_freq": 100}}, r"train_freq 100 steps is more than the best response's 40 steps"),
        ({"algo_kwargs": {"ent_coef": "auto_x"}}, "refused by SAC: could not convert string to float: 'x'"),
        ({"keep_replay_buffer": True}, "keep_replay_buffer needs warm_start"),
        ({"opponent_sampling": "agent"}, "opponent_sampling is 'agent': choose one of episode, step"),
        ({"random_prefill": -1}, "random_prefill must be an integer >= 0 and <= 1000000000, got -1"),
        # The config's bounds are the API's: one declaration (FPSettings) for both.
        ({"eval_episodes": 10**7}, "eval_episodes must be an integer >= 1 and <= 1000000, got 10000000"),
        ({"n_envs": 2000}, "n_envs must be an integer >= 1 and <= 1024, got 2000"),
        ({"br_timesteps": 10**10}, "br_timesteps must be an integer >= 1 and <= 1000000000 or a function"),
        ({"random_prefill": 10**10}, "random_prefill must be an integer >= 0 and <= 1000000000, got 10000000000"),
        (
            {"average": "distilled", "distill_kwargs": {"episodes": 10**7}},
            "distill_kwargs episodes must be an integer >= 1 and <= 1000000, got 10000000",
        ),
        ({"warm_start": 1}, "warm_start must be true or false, got 1"),
        ({"evaluation": "exact"}, "evaluation is 'exact': choose one of payoffs, episodes"),
        ({"average": "distiled"}, "average is 'distiled': choose one of mixture, distilled"),
        ({"opponent": "nfsp"}, "opponent is 'nfsp': choose one of mixture, distilled"),
        ({"opponent": "distilled"}, "opponent is set but average='mixture' distils nothing: give average='distilled' too"),
        ({"distill_kwargs": {"episodes": 10}}, "distill_kwargs is set but average='mixture' distils nothing"),
        (
            {"average": "distilled", "distill_kwargs": {"episode": 10}},
            "distill_kwargs key 'episode' is unknown: did you mean 'episodes'",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"gradient_steps": 0}},
            "distill_kwargs gradient_steps must be an integer >= 1 and <= 1000000000, got 0",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"learning_rate": -1}},
            "distill_kwargs learning_rate must be a number > 0 and <= 1.0, got -1",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"policy": "gmm"}},
            "distill_kwargs policy is 'gmm': choose one of 'diffusion', 'gaussian'",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"policy_kwargs": {"n_diffusion_steps": 0}}},
            "distill_kwargs policy_kwargs are refused by the diffusion policy of 'player_0': n_diffusion_steps must be",
        ),
        (
            {"average": "distilled", "distill_kwargs": {"policy_kwargs": {"activation_fn": print}}},
            "cannot be stored as JSON",
        ),
        (
            {"reference_learner": SAC, "reference_kwargs": {"tau": 3}},
            r"reference_kwargs of 'player_0' are refused by SAC: tau must be a number in \[0, 1\]",
        ),
    ],
)
def test_the_api_refuses_bad_input_before_the_folder_is_made_and_the_fix_then_runs(tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message) as refused:
        make_run(tmp_path / "run", **overrides)
    assert len(str(refused.value).splitlines()) == 1
    assert not (tmp_path / "run").exists()
    make_run(tmp_path / "run", n_iterations=1).learn()  # the corrected call on the same save_dir
    assert (tmp_path / "run" / "history.json").is_file()


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_a_reward_that_is_not_finite_stops_the_run_naming_the_player_and_step(tmp_path, value):
    game = type("Bad", (RewardAtStep,), {"value": value})
    fp = make_run(tmp_path / "run", env_fn=game)
    with pytest.raises(ValueError, match=rf"The game gave player 'player_1' a reward of {value!r} at step 1 of an episode"):
        fp.learn()


def test_a_reward_that_is_not_finite_stops_an_evaluation():
    from sb3_difffp.common.uniform import UniformRandomPolicy
    from sb3_difffp.fictitious_play.evaluation import play_episodes

    game = RewardAtStep()
    policies = {agent: UniformRandomPolicy(game.action_space(agent), seed=0) for agent in game.possible_agents}
    with pytest.raises(ValueError, match=r"player 'player_1' a reward of nan at step 1"):
        play_episodes(RewardAtStep, policies, n_episodes=2)


# -- every check before the first write: the CLI ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, message",
    [
        ({"keep_replay_buffer": True}, "'keep_replay_buffer' needs warm_start"),
        ({"hyperparams": {"device": "tpu9"}}, "device 'tpu9' is not a torch device"),
        ({"hyperparams": {"train_freq": 500}}, "train_freq 500 steps is more than the best response's 50 steps"),
    ],
)
def test_a_refused_config_writes_nothing_and_the_corrected_one_runs(tmp_path, capsys, change, message):
    good = TINY
    path = tmp_path / "config.yml"
    path.write_text(yaml.safe_dump({**good, **change}))
    out = tmp_path / "out"
    assert main(["fp", str(path), "--out", str(out), "--verbose", "0"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()
    path.write_text(yaml.safe_dump(good))
    assert main(["fp", str(path), "--out", str(out), "--verbose", "0", "--no-progress-bar"]) == 0


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--env", "NoSuchEnv-v0"], "--env 'NoSuchEnv-v0' is not a registered Gymnasium environment"),
        (["--device", "tpu9"], "device 'tpu9' is not a torch device"),
    ],
)
def test_train_refuses_an_unknown_env_or_device_in_one_line(capsys, arguments, message):
    assert main(["train", *arguments, "--timesteps", "10"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sb3-difffp train: ") and message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("error", [MemoryError("Unable to allocate 75.0 GiB for an array"), OverflowError("int too big")])
def test_a_learner_that_cannot_be_built_is_refused_in_one_line(tmp_path, error):
    """A learner whose arguments exhaust memory (or overflow) as it is built is refused naming it, before any write."""
    from stable_baselines3 import SAC

    class Hungry(SAC):
        def __init__(self, *args, **kwargs):
            raise error

    with pytest.raises(
        ValueError, match=rf"algo_kwargs of 'player_0' are refused by Hungry: {type(error).__name__}: "
    ) as refused:
        make_run(tmp_path / "run", algo=Hungry)
    assert len(str(refused.value).splitlines()) == 1
    assert not (tmp_path / "run").exists()
