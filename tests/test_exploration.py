"""The acting noise tuned to a target entropy (``exploration_noise_std="auto"``): known answers, round trips, refusals."""

import math

import numpy as np
import pytest
import torch as th
from conftest import MODEL_LIST, SMALL

from sb3_difffp.diffusion.exploration import EntropyTunedNoise, resolve_target_entropy


class PointActor:
    """An actor whose chain always samples ``value``: a collapsed policy."""

    def __init__(self, action_dim: int, value: float = 0.0):
        self.action_dim, self.value = action_dim, value

    def sample(self, observations: th.Tensor) -> th.Tensor:
        return th.full((observations.shape[0], self.action_dim), self.value)


class UniformActor(PointActor):
    """An actor whose chain samples uniformly on [-1, 1]^d: a policy as broad as it can be."""

    def sample(self, observations: th.Tensor) -> th.Tensor:
        return th.rand(observations.shape[0], self.action_dim) * 2 - 1


def test_a_collapsed_policy_gets_the_noise_of_the_target_entropy():
    """On a point, the acting distribution is N(0, sigma^2 I): at H = -d its sigma is exp(-1 - log(2 pi e) / 2)."""
    th.manual_seed(0)
    d = 3
    tuner = EntropyTunedNoise(resolve_target_entropy("auto", d), estimator="gaussian")
    entropies = [tuner.tune(PointActor(d), th.zeros(8, 2))[0] for _ in range(1500)]
    assert np.mean(entropies[-500:]) == pytest.approx(-d, abs=0.1)  # the target, as the estimate sees it
    expected = math.exp(-1.0 - 0.5 * math.log(2 * math.pi * math.e))
    assert expected == pytest.approx(0.0890, abs=1e-4)
    # 16 samples a state make the Gaussian estimate low by about 0.1 nats a dimension: the noise ends about 10 % above.
    assert tuner.alpha == pytest.approx(expected, rel=0.15)


@pytest.mark.parametrize("estimator", ["knn", "gmm", "gaussian"])
def test_a_policy_broader_than_the_target_loses_its_noise(estimator):
    """A uniform policy on [-1, 1]^2 has entropy 2 log 2 > -2: the noise falls to its floor, whatever the estimate."""
    th.manual_seed(0)
    tuner = EntropyTunedNoise(-2.0, estimator=estimator)
    start = tuner.alpha
    entropies = [tuner.tune(UniformActor(2), th.zeros(8, 2))[0] for _ in range(400)]
    assert tuner.alpha < start / 10
    assert np.mean(entropies) > -2.0


def test_a_target_above_the_policys_entropy_raises_the_noise():
    th.manual_seed(0)
    tuner = EntropyTunedNoise(0.0, estimator="gaussian")  # per dimension 0 nats: sigma 0.24 on a point
    for _ in range(300):
        tuner.tune(PointActor(2), th.zeros(8, 2))
    assert tuner.alpha > 0.2


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(target_entropy="high"), "target_entropy must be 'auto'"),
        (dict(target_entropy=float("nan")), "target_entropy must be 'auto'"),
        (dict(entropy_estimator="kde"), "Unknown entropy_estimator 'kde': choose one of 'knn', 'gmm', 'gaussian'"),
        (dict(exploration_noise_std="automatic"), "exploration_noise_std must be a finite number >= 0"),
    ],
)
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_bad_exploration_arguments_are_refused(model_class, kwargs, message):
    with pytest.raises(ValueError, match=message):
        model_class("MlpPolicy", "Pendulum-v1", **{"exploration_noise_std": "auto", **kwargs})


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_the_tuned_noise_moves_and_survives_save_and_load(model_class, tmp_path):
    """It moves while training (logged), is the same for the same seed, and save/load keeps it and its optimizer."""

    def trained():
        model = model_class(
            "MlpPolicy",
            "Pendulum-v1",
            exploration_noise_std="auto",
            learning_starts=50,
            batch_size=32,
            n_diffusion_steps=3,
            policy_kwargs=dict(net_arch=SMALL["net_arch"]),
            seed=3,
        )
        return model.learn(150)

    model = trained()
    assert model.noise_tuner is not None and model.noise_tuner.alpha != pytest.approx(0.1)
    assert model.current_exploration_noise_std() == model.noise_tuner.alpha
    assert model.action_noise._sigma[0] == pytest.approx(model.noise_tuner.alpha)  # the noise acted with
    assert model.logger.name_to_value["train/policy_entropy"] != 0
    assert trained().noise_tuner.alpha == model.noise_tuner.alpha  # same seed, same run
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip")
    assert loaded.noise_tuner.alpha == model.noise_tuner.alpha
    saved_state = model.noise_tuner.optimizer.state_dict()["state"][0]
    loaded_state = loaded.noise_tuner.optimizer.state_dict()["state"][0]
    assert th.equal(saved_state["exp_avg"], loaded_state["exp_avg"])
    observations = np.zeros((2, 3), dtype=np.float32)
    assert np.array_equal(
        model.predict(observations, deterministic=True)[0], loaded.predict(observations, deterministic=True)[0]
    )


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_the_tuned_noise_is_kept_with_a_warm_start(model_class, tmp_path):
    """Fictitious play's kept learner state (inert files) holds the tuned noise and its optimizer, as SB3's save does."""
    from sb3_difffp.store.learner_state import load_learner_state, save_learner_state

    def build():
        kwargs = dict(exploration_noise_std="auto", learning_starts=30, batch_size=16, n_diffusion_steps=3, seed=1)
        return model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), **kwargs)

    model = build().learn(60)
    files = save_learner_state(model, tmp_path, "state", replay_buffer=False)
    fresh = build()
    assert fresh.noise_tuner.alpha != model.noise_tuner.alpha
    load_learner_state(fresh, tmp_path, files, "the kept state")
    assert fresh.noise_tuner.alpha == model.noise_tuner.alpha
