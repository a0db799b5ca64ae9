import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import MODEL_LIST


def make_model(model_class, **kwargs):
    kwargs = {"learning_starts": 100, "policy_kwargs": dict(net_arch=[32, 32]), "seed": 0, **kwargs}
    return model_class("MlpPolicy", "Pendulum-v1", **kwargs)


def observations(model, n=16):
    space = model.observation_space
    space.seed(1)
    return np.stack([space.sample() for _ in range(n)])


@pytest.fixture(params=MODEL_LIST, ids=lambda model_class: model_class.__name__)
def trained_model(request):
    model = make_model(request.param)
    model.learn(150)
    return model


def test_save_load(trained_model, tmp_path):
    model_class = type(trained_model)
    obs = observations(trained_model)
    actions, _ = trained_model.predict(obs, deterministic=True)
    trained_model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=gym.make("Pendulum-v1"))
    loaded_actions, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, loaded_actions)
    for name in ("n_diffusion_steps", "beta_schedule", "sample_clip"):
        assert getattr(loaded.actor, name) == getattr(trained_model.actor, name), name

    original_params = trained_model.policy.state_dict()
    loaded_params = loaded.policy.state_dict()
    assert original_params.keys() == loaded_params.keys()
    for key, value in original_params.items():
        assert th.equal(value, loaded_params[key]), key

    for name in ("actor", "critic"):
        original_state = getattr(trained_model, name).optimizer.state_dict()["state"]
        loaded_state = getattr(loaded, name).optimizer.state_dict()["state"]
        assert original_state and original_state.keys() == loaded_state.keys()
        for index, param_state in original_state.items():
            for key, value in param_state.items():
                assert th.equal(th.as_tensor(value), th.as_tensor(loaded_state[index][key])), (name, index, key)

    # The aliases point at the loaded policy, so training the loaded model trains what it predicts with.
    assert loaded.actor is loaded.policy.actor and loaded.critic is loaded.policy.critic
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 200
    for name in ("actor", "critic"):
        before = getattr(trained_model, name).state_dict()
        after = getattr(loaded, name).state_dict()
        assert any(not th.equal(before[key], after[key]) for key in before), f"{name} did not learn after load"


def test_deterministic_predict(trained_model):
    obs = observations(trained_model)
    first, _ = trained_model.predict(obs, deterministic=True)
    second, _ = trained_model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(first, second)
    stochastic, _ = trained_model.predict(obs, deterministic=False)
    other_stochastic, _ = trained_model.predict(obs, deterministic=False)
    assert not np.allclose(stochastic, other_stochastic)
    assert not np.allclose(first, stochastic)
    assert trained_model.action_space.contains(first[0])


def test_replay_buffer_save_load(trained_model, tmp_path):
    buffer = trained_model.replay_buffer
    rows = np.arange(0, buffer.pos, 3)
    buffer.set_refined_actions(rows, np.zeros_like(rows), np.full((len(rows), 1), 0.5, dtype=np.float32))
    trained_model.save_replay_buffer(tmp_path / "buffer.pkl")

    fresh = make_model(type(trained_model))
    fresh.load_replay_buffer(tmp_path / "buffer.pkl")
    loaded = fresh.replay_buffer
    assert type(loaded) is type(buffer)
    assert loaded.pos == buffer.pos and loaded.full == buffer.full
    np.testing.assert_array_equal(loaded.observations, buffer.observations)
    np.testing.assert_array_equal(loaded.actions, buffer.actions)
    np.testing.assert_array_equal(loaded.refined_actions, buffer.refined_actions)
    assert not np.array_equal(loaded.refined_actions, loaded.actions)
    fresh.learn(50, reset_num_timesteps=False)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load_n_steps(model_class, tmp_path):
    model = make_model(model_class, n_steps=3)
    model.learn(110)
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=gym.make("Pendulum-v1"))
    assert loaded.replay_buffer.n_steps == 3
    loaded.learn(20, reset_num_timesteps=False)


def test_policy_save_load(trained_model, tmp_path):
    obs = observations(trained_model)
    actions, _ = trained_model.predict(obs, deterministic=True)
    trained_model.policy.save(tmp_path / "policy.pkl")
    policy = type(trained_model.policy).load(tmp_path / "policy.pkl")
    policy_actions, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, policy_actions)
    assert policy.actor.n_diffusion_steps == trained_model.actor.n_diffusion_steps
    assert policy.actor.beta_schedule == trained_model.actor.beta_schedule
    assert policy.actor.sample_clip == trained_model.actor.sample_clip


def test_load_incompatible_env(trained_model, tmp_path):
    trained_model.save(tmp_path / "model.zip")
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        type(trained_model).load(tmp_path / "model.zip", env=gym.make("MountainCarContinuous-v0"))


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_load_with_the_policy_kwargs_it_was_made_with(model_class, tmp_path):
    # SB3's load compares the policy_kwargs a caller passes with the saved ones: the noise schedule, an argument of the
    # algorithm, is not among them, so the caller's own policy_kwargs match.
    model = make_model(model_class, n_diffusion_steps=4, beta_schedule="cosine")
    assert model.policy_kwargs == {"net_arch": [32, 32]}
    assert (model.actor.n_diffusion_steps, model.actor.beta_schedule) == (4, "cosine")
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=gym.make("Pendulum-v1"), policy_kwargs=dict(net_arch=[32, 32]))
    assert (loaded.actor.n_diffusion_steps, loaded.actor.beta_schedule) == (4, "cosine")
    obs = observations(model)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    with pytest.raises(ValueError, match=r"n_diffusion_steps is an argument of .* not of its policy"):
        make_model(model_class, policy_kwargs=dict(net_arch=[32], n_diffusion_steps=3))
    make_model(model_class, policy_kwargs=dict(net_arch=[32], n_diffusion_steps=10))  # the same value: no conflict


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_best_of_candidates_deterministic_action(model_class, tmp_path):
    # deterministic_candidates=N: of N observation-keyed DDIM samples, the one the critics rate highest; the first
    # candidate is the default deterministic action, the choice does not depend on the batch, and it survives save/load.
    model = make_model(model_class, policy_kwargs=dict(net_arch=[32, 32], deterministic_candidates=6))
    model.learn(150)
    obs = observations(model, 8)
    actions, _ = model.predict(obs, deterministic=True)
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    with th.no_grad():
        repeated = th.repeat_interleave(obs_tensor, 6, dim=0)
        candidates = model.actor.sample(repeated, noise=model.actor.deterministic_noise(obs_tensor, 6), ddim=True)
        q = th.min(th.cat(model.critic(repeated, candidates), dim=1), dim=1).values.view(8, 6)
        chosen = th.as_tensor(model.policy.scale_action(actions), dtype=th.float32)
        q_chosen = th.min(th.cat(model.critic(obs_tensor, chosen), dim=1), dim=1).values
    np.testing.assert_allclose(q_chosen.numpy(), q.max(dim=1).values.numpy(), rtol=1e-5, atol=1e-5)
    with th.no_grad():
        first = model.actor(obs_tensor, deterministic=True)
    np.testing.assert_allclose(candidates.view(8, 6, -1)[:, 0].numpy(), first.numpy())
    np.testing.assert_array_equal(model.predict(obs[3:4], deterministic=True)[0], actions[3:4])
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip")
    assert loaded.policy.deterministic_candidates == 6
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
    with pytest.raises(ValueError, match="deterministic_candidates must be an integer >= 1"):
        make_model(model_class, policy_kwargs=dict(net_arch=[32], deterministic_candidates=0))
