import numpy as np
import pytest
import torch as th
from conftest import SpacesEnv
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_difffp import DiffusionNStepReplayBuffer, DiffusionQL, DiffusionReplayBuffer
from sb3_difffp.diffusion_ql import DiffusionQLPolicy
from sb3_difffp.envs import TwoPeakBandit

BOX = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
SMALL = dict(net_arch=[32, 32])


@pytest.mark.parametrize(
    "env",
    [
        "CartPole-v1",
        SpacesEnv(BOX, spaces.Discrete(3)),
        SpacesEnv(BOX, spaces.MultiDiscrete([2, 3])),
        SpacesEnv(BOX, spaces.MultiBinary(2)),
    ],
    ids=["CartPole", "Discrete", "MultiDiscrete", "MultiBinary"],
)
def test_discrete_actions_refused(env):
    with pytest.raises(ValueError, match="supports only continuous Box action spaces"):
        DiffusionQL("MlpPolicy", env)


def test_unbounded_actions_refused():
    env = SpacesEnv(BOX, spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32))
    with pytest.raises(ValueError, match=r"finite bounds.*RescaleAction"):
        DiffusionQL("MlpPolicy", env)


def test_dict_observations_refused_policy_class():
    env = SpacesEnv(spaces.Dict(position=BOX), BOX)
    with pytest.raises(ValueError, match="FlattenObservation"):
        DiffusionQL(DiffusionQLPolicy, env)


def test_dict_observations_refused():
    env = SpacesEnv(spaces.Dict(position=BOX), BOX)
    with pytest.raises(ValueError, match="FlattenObservation"):
        DiffusionQL("MlpPolicy", env)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(beta_schedule="quadratic"), r"beta_schedule.*'vp', 'cosine', 'linear'"),
        (dict(policy_improvement="bc"), r"policy_improvement.*'action_gradient', 'q_loss'"),
        (dict(n_diffusion_steps=0), "n_diffusion_steps must be an integer >= 1"),
        (dict(n_diffusion_steps=2.5), "n_diffusion_steps must be an integer >= 1"),
        (dict(learning_rate=0), "learning_rate must be a positive number"),
        (dict(learning_rate=-1), "learning_rate must be a positive number"),
        (dict(learning_rate=lambda _: 0.0), "learning_rate must be a positive number"),
        (dict(action_gradient_steps=-1), "action_gradient_steps must be an integer >= 0"),
        (dict(action_lr=0.0), "action_lr must be > 0"),
        (dict(action_grad_norm=0.0), "action_grad_norm must be 'auto' or a number > 0"),
        (dict(action_grad_norm="max"), "action_grad_norm must be 'auto' or a number > 0"),
        (dict(eta=-1), "eta must be >= 0"),
        (dict(policy_kwargs=dict(sample_clip="x_0")), r"sample_clip.*'x0', 'xt', 'none'"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiffusionQL("MlpPolicy", "Pendulum-v1", **kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(replay_buffer_class=HerReplayBuffer), "does not support HerReplayBuffer"),
        (dict(replay_buffer_class=ReplayBuffer), "RefinedActionsMixin"),
        (dict(n_steps=3, replay_buffer_class=DiffusionReplayBuffer), "DiffusionNStepReplayBuffer"),
        (dict(n_steps=3, optimize_memory_usage=True), "optimize_memory_usage=True cannot be combined with n_steps > 1"),
    ],
)
def test_bad_replay_buffer(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiffusionQL("MlpPolicy", "Pendulum-v1", **kwargs)


def test_linear_schedule_to_zero_accepted():
    DiffusionQL("MlpPolicy", "Pendulum-v1", learning_rate=lambda progress_remaining: 3e-4 * progress_remaining)


def test_n_step_buffer_class_given():
    model = DiffusionQL(
        "MlpPolicy", "Pendulum-v1", buffer_size=1000, n_steps=4, replay_buffer_class=DiffusionNStepReplayBuffer, gamma=0.9
    )
    assert model.replay_buffer.n_steps == 4
    assert model.replay_buffer.gamma == 0.9


@pytest.mark.parametrize("policy_improvement", ["action_gradient", "q_loss"])
def test_same_seed_same_parameters(policy_improvement):
    def run():
        model = DiffusionQL(
            "MlpPolicy",
            "Pendulum-v1",
            learning_starts=100,
            policy_improvement=policy_improvement,
            persist_refined_actions=True,
            policy_kwargs=SMALL,
            seed=3,
        )
        return model.learn(300)

    first, second = run(), run()
    first_params, second_params = first.policy.state_dict(), second.policy.state_dict()
    assert first_params.keys() == second_params.keys()
    for key, value in first_params.items():
        assert th.equal(value, second_params[key]), key
    np.testing.assert_array_equal(first.replay_buffer.actions, second.replay_buffer.actions)
    np.testing.assert_array_equal(first.replay_buffer.refined_actions, second.replay_buffer.refined_actions)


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


def test_targets_follow_polyak():
    model = collect(persist_refined_actions=False)
    critic_target_before = [p.clone() for p in model.critic_target.parameters()]
    actor_target_before = [p.clone() for p in model.actor_target.parameters()]
    model.train(gradient_steps=1, batch_size=64)
    pairs = list(zip(model.critic.parameters(), model.critic_target.parameters(), critic_target_before))
    pairs += list(zip(model.actor.parameters(), model.actor_target.parameters(), actor_target_before))
    for online, target, before in pairs:
        th.testing.assert_close(target, (1 - model.tau) * before + model.tau * online)


def test_deterministic_action_does_not_depend_on_batch():
    model = DiffusionQL("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    space = model.observation_space
    space.seed(0)
    obs = np.stack([space.sample() for _ in range(4)])
    batch_actions, _ = model.predict(obs, deterministic=True)
    single_actions = np.concatenate([model.predict(obs[i : i + 1], deterministic=True)[0] for i in range(4)])
    np.testing.assert_allclose(batch_actions, single_actions, rtol=1e-5)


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
