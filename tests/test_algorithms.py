"""The one table of learners behind the CLI, the experiment configs and rl-zoo3."""

import pytest
from stable_baselines3 import SAC, TD3

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.algorithms import ALGORITHMS, OUR_ALGORITHMS, algorithm_class, hyperparams_path
from sb3_difffp.cli import build_parser
from sb3_difffp.experiments.config import ALGOS


def test_short_names_and_paths():
    assert {"diffusion_ql": DiffusionQL, "qsm": QSM, "sac": SAC, "td3": TD3} == ALGORITHMS
    assert algorithm_class("diffusion_ql") is DiffusionQL
    assert algorithm_class("stable_baselines3:TD3") is TD3
    assert algorithm_class("sb3_difffp.qsm.qsm:QSM") is QSM
    assert set(OUR_ALGORITHMS) <= set(ALGORITHMS)


def test_every_layer_offers_the_same_learners():
    from sb3_difffp import zoo

    assert ALGOS == tuple(ALGORITHMS) == zoo.CONFIG_ALGOS
    assert {"diffusion_ql": DiffusionQL, "qsm": QSM} == zoo.ZOO_ALGOS
    train = build_parser().parse_args(["train", "--algo", "qsm"])
    assert train.algo == "qsm"
    for name in ALGORITHMS:
        assert hyperparams_path(name).name == f"{name}.yml" and hyperparams_path(name).is_file()


@pytest.mark.parametrize(
    "name, match",
    [
        ("ppo", r"unknown algo 'ppo': choose one of diffusion_ql, qsm, sac, td3, or give 'module:Class'"),
        ("no_such_module:SAC", r"algo 'no_such_module:SAC' is not a registered learner.*--trust-code"),
        ("os:system", r"algo 'os:system' is not a registered learner \(diffusion_ql, qsm, sac, td3"),
        ("stable_baselines3:NoSuchClass", r"algo 'stable_baselines3:NoSuchClass' is not a registered learner"),
        ("stable_baselines3:PPO", r"algo 'stable_baselines3:PPO' is not a registered learner"),
        ("sb3_difffp.algorithms:algorithm_class", r"is not a registered learner"),
        (3, r"an algorithm is a name \(diffusion_ql, qsm, sac, td3\) or 'module:Class', got 3"),
    ],
)
def test_bad_names(name, match):
    with pytest.raises(ValueError, match=match):
        algorithm_class(name)


@pytest.mark.parametrize(
    "name, match",
    [
        ("stable_baselines3:NoSuchClass", r"cannot import algo 'stable_baselines3:NoSuchClass'"),
        ("stable_baselines3:PPO", r"is not an SB3 off-policy algorithm"),
        ("sb3_difffp.algorithms:algorithm_class", r"is not an SB3 off-policy algorithm"),
    ],
)
def test_bad_trusted_names(name, match):
    with pytest.raises(ValueError, match=match):
        algorithm_class(name, trust_code=True)


def test_trust_code_imports_another_module(tmp_path, monkeypatch):
    # A learner class of the user's own module: refused (never imported) by default, imported with trust_code.
    (tmp_path / "my_learners.py").write_text(
        "import pathlib\nfrom stable_baselines3 import SAC\npathlib.Path(__file__).with_name('imported').touch()\n"
        "class MySAC(SAC):\n    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match="--trust-code"):
        algorithm_class("my_learners:MySAC")
    assert not (tmp_path / "imported").exists()
    assert algorithm_class("my_learners:MySAC", trust_code=True).__name__ == "MySAC"
    assert (tmp_path / "imported").exists()
    with pytest.raises(ValueError, match=r"cannot import algo 'no_such_module:SAC'"):
        algorithm_class("no_such_module:SAC", trust_code=True)


def test_no_hyperparams_file():
    with pytest.raises(ValueError, match=r"No sb3-difffp zoo config for algo 'ppo'"):
        hyperparams_path("ppo")
