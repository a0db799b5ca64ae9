"""Bad values refused in one line naming what is wrong, before anything is written, and tampered run files on resume."""

import json

import pytest
from test_fault_injection import make_run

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
