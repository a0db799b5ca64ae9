import numpy as np
import pytest
from conftest import SMALL

from sb3_difffp import DiffusionQL
from sb3_difffp.envs import TwoPeakBandit


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(policy_improvement="bc"), r"policy_improvement.*'action_gradient', 'q_loss'"),
        (dict(action_gradient_steps=-1), "action_gradient_steps must be an integer >= 0"),
        (dict(action_gradient_steps=1.5), "action_gradient_steps must be an integer >= 0"),
        (dict(action_lr=0.0), "action_lr must be > 0"),
        (dict(action_grad_norm=0.0), "action_grad_norm must be 'auto' or a number > 0"),
        (dict(action_grad_norm="max"), "action_grad_norm must be 'auto' or a number > 0"),
        (dict(eta=-1), "eta must be >= 0"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiffusionQL("MlpPolicy", "Pendulum-v1", **kwargs)


def collect(persist_refined_actions, **kwargs):
    """A model whose buffer holds 200 transitions, trained on none of them yet."""
    model = DiffusionQL(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=200,
        persist_refined_actions=persist_refined_actions,
        policy_kwargs=SMALL,
        seed=0,
        **kwargs,
    )
    model.learn(200)
    assert model._n_updates == 0
    return model


def record_samples(monkeypatch, buffer):
    samples = []
    sample = buffer.sample

    def recording_sample(*args, **kwargs):
        samples.append(sample(*args, **kwargs))
        return samples[-1]

    monkeypatch.setattr(buffer, "sample", recording_sample)
    return samples


def test_persist_refined_actions(monkeypatch):
    model = collect(persist_refined_actions=True, action_gradient_steps=3)
    buffer = model.replay_buffer
    actions_before = buffer.actions.copy()
    samples = record_samples(monkeypatch, buffer)
    model.train(gradient_steps=1, batch_size=64)

    (batch,) = samples
    np.testing.assert_array_equal(buffer.actions, actions_before)
    sampled = np.zeros(buffer.actions.shape[:2], dtype=bool)
    sampled[batch.batch_indices, batch.env_indices] = True
    changed = np.any(buffer.refined_actions != actions_before, axis=-1)
    assert changed.any()
    assert not (changed & ~sampled).any()
    # The critic learned from the real actions; the refined ones moved by at most K steps of size action_lr.
    shift = np.abs(buffer.refined_actions - actions_before).max()
    assert 0 < shift <= 3 * model.action_lr * 1.01
    assert model.logger.name_to_value["train/action_refinement"] > 0

    # The next update starts from the stored refined actions.
    model.train(gradient_steps=1, batch_size=64)
    (_, second_batch) = samples
    rows = (second_batch.batch_indices, second_batch.env_indices)
    np.testing.assert_array_equal(second_batch.actions.numpy(), actions_before[rows])
    assert np.all(np.abs(buffer.refined_actions[rows] - actions_before[rows]) <= 6 * model.action_lr * 1.01)


def test_refined_actions_not_persisted():
    model = collect(persist_refined_actions=False)
    model.train(gradient_steps=5, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    assert model.logger.name_to_value["train/action_refinement"] > 0


def test_q_loss_leaves_buffer_alone():
    model = collect(persist_refined_actions=True, policy_improvement="q_loss")
    model.train(gradient_steps=3, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    assert "train/action_refinement" not in model.logger.name_to_value
    assert np.isfinite(model.logger.name_to_value["train/actor_loss"])


def test_two_peak_bandit_keeps_both_peaks():
    env = TwoPeakBandit()
    model = DiffusionQL(
        "MlpPolicy",
        env,
        seed=0,
        learning_starts=1000,
        gamma=0.0,
        n_diffusion_steps=10,
        persist_refined_actions=True,
        policy_kwargs=dict(net_arch=[64, 64]),
        learning_rate=3e-3,
    )
    model.learn(2500)
    obs = np.zeros((2000, 1), dtype=np.float32)
    actions, _ = model.predict(obs, deterministic=False)
    actions = actions.ravel()
    near_right = np.mean(np.abs(actions - env.peak) < 0.15)
    near_left = np.mean(np.abs(actions + env.peak) < 0.15)
    assert near_right >= 0.2, (near_right, near_left)
    assert near_left >= 0.2, (near_right, near_left)
    deterministic_action, _ = model.predict(obs[:1], deterministic=True)
    assert abs(abs(deterministic_action.item()) - env.peak) < 0.15
