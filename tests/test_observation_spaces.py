"""Dict and image observations (MultiInputPolicy, CnnPolicy), HER, and SB3's contract on spaces and net_arch."""

import numpy as np
import pytest
import torch as th
from conftest import MODEL_LIST, SpacesEnv
from gymnasium import spaces
from stable_baselines3.common.envs import BitFlippingEnv, FakeImageEnv, SimpleMultiObsEnv
from stable_baselines3.common.torch_layers import CombinedExtractor, NatureCNN
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_difffp.common.argument_checks import UnsupportedSpaceError
from sb3_difffp.diffusion.buffers import (
    DiffusionDictReplayBuffer,
    DiffusionHerReplayBuffer,
    DiffusionReplayBuffer,
    RefinedActionsMixin,
)

TINY = dict(learning_starts=50, batch_size=16, n_diffusion_steps=3, seed=0)
BOX = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def dict_env():
    return SimpleMultiObsEnv(random_start=False, discrete_actions=False)


def image_env():
    # 36 x 36 is the smallest image NatureCNN takes
    return FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=False)


CNN_KWARGS = dict(net_arch=[16], features_extractor_kwargs=dict(features_dim=16))
CASES = {
    "dict": ("MultiInputPolicy", dict_env, dict(net_arch=[16]), CombinedExtractor, DiffusionDictReplayBuffer, 200),
    "image": ("CnnPolicy", image_env, CNN_KWARGS, NatureCNN, DiffusionReplayBuffer, 120),
}


def first_obs(model):
    return model.get_env().reset()


def same_actions(first, second):
    return all(np.array_equal(a, b) for a, b in zip(first, second))


@pytest.mark.slow
@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_learn_predict_save_load(model_class, case, tmp_path):
    policy, make_env, policy_kwargs, extractor_class, buffer_class, steps = CASES[case]
    model = model_class(policy, make_env(), buffer_size=1000, policy_kwargs=policy_kwargs, **TINY)
    assert type(model.policy) is model_class.policy_aliases[policy]
    assert type(model.replay_buffer) is buffer_class
    # One features extractor per network, the targets' their own copies (SB3's TD3 and SAC by default).
    extractors = [net.features_extractor for net in (model.actor, model.actor_target, model.critic, model.critic_target)]
    assert all(isinstance(extractor, extractor_class) for extractor in extractors)
    assert len({id(extractor) for extractor in extractors}) == 4
    model.learn(steps)
    # The targets' extractors are copies that follow by Polyak / EMA updates: they lag behind the trained ones.
    for online, target in ((model.actor, model.actor_target), (model.critic, model.critic_target)):
        online_weights = th.cat([p.flatten() for p in online.features_extractor.parameters()])
        target_weights = th.cat([p.flatten() for p in target.features_extractor.parameters()])
        assert not th.equal(online_weights, target_weights)

    obs = first_obs(model)
    action = model.predict(obs, deterministic=True)[0]
    assert np.array_equal(action, model.predict(obs, deterministic=True)[0])
    assert model.action_space.contains(action[0])
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=make_env())
    assert type(loaded.policy) is type(model.policy)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], action)
    loaded.learn(20, reset_num_timesteps=False)  # a loaded model trains on


def test_dict_deterministic_noise_key_order_and_rows():
    from sb3_difffp import DiffusionQL

    model = DiffusionQL("MultiInputPolicy", dict_env(), policy_kwargs=dict(net_arch=[16]), **TINY)
    rng = np.random.default_rng(0)
    space = model.observation_space
    obs = {key: rng.random((3, *space[key].shape)).astype(np.float32) * 255 for key in space}
    tensors, _ = model.policy.obs_to_tensor(obs)
    noise = model.actor.deterministic_noise(tensors)
    reordered = {key: tensors[key] for key in reversed(list(tensors))}
    assert th.equal(model.actor.deterministic_noise(reordered), noise)
    # Each row by itself gets the noise it gets in the batch, and two rows get different noise.
    single = model.actor.deterministic_noise({key: value[1:2] for key, value in tensors.items()})
    assert th.equal(single[-1, 0], noise[-1, 1])
    assert not th.equal(noise[-1, 0], noise[-1, 1])
    changed = {key: value.clone() for key, value in tensors.items()}
    changed[sorted(changed)[-1]][0, 0] += 1.0  # the last key counts too
    assert not th.equal(model.actor.deterministic_noise(changed)[-1, 0], noise[-1, 0])


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_dict_n_steps_refused(model_class):
    with pytest.raises(ValueError, match="not supported with Dict observations"):
        model_class("MultiInputPolicy", dict_env(), n_steps=3)


def her_model(model_class, **kwargs):
    env = BitFlippingEnv(n_bits=4, continuous=True, max_steps=4)
    return model_class(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=2, goal_selection_strategy="future"),
        policy_kwargs=dict(net_arch=[16]),
        buffer_size=1000,
        **{**TINY, **kwargs},
    )


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_her_learns_and_saves_its_buffer(model_class, tmp_path):
    model = her_model(model_class)
    assert model.replay_buffer_class is DiffusionHerReplayBuffer
    assert isinstance(model.replay_buffer, HerReplayBuffer) and isinstance(model.replay_buffer, RefinedActionsMixin)
    model.learn(200)
    obs = first_obs(model)
    action = model.predict(obs, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = model_class.load(tmp_path / "model.zip", env=BitFlippingEnv(n_bits=4, continuous=True, max_steps=4))
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    assert type(loaded.replay_buffer) is DiffusionHerReplayBuffer
    assert loaded.replay_buffer.pos == model.replay_buffer.pos
    assert np.array_equal(loaded.replay_buffer.refined_actions, model.replay_buffer.refined_actions)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], action)
    loaded.learn(50, reset_num_timesteps=False)  # samples again through the restored env


def test_her_samples_are_sb3s_with_their_rows():
    from sb3_difffp import DiffusionQL

    model = her_model(DiffusionQL, learning_starts=1000)  # collect only
    model.learn(60)
    buffer = model.replay_buffer
    np.random.seed(3)
    samples = buffer.sample(32)
    np.random.seed(3)
    reference = HerReplayBuffer.sample(buffer, 32)
    for key in reference.observations:
        assert th.equal(samples.observations[key], reference.observations[key])
    assert th.equal(samples.actions, reference.actions) and th.equal(samples.rewards, reference.rewards)
    n_real = 32 - int(buffer.her_ratio * 32)
    assert samples.writable.tolist() == [True] * n_real + [False] * (32 - n_real)
    # Every row, real or virtual, is the transition of the row it names: its action and its refined action.
    stored = buffer.actions[samples.batch_indices, samples.env_indices]
    assert np.allclose(samples.actions.numpy(), stored)
    assert np.allclose(samples.refined_actions.numpy(), buffer.refined_actions[samples.batch_indices, samples.env_indices])


def test_her_virtual_rows_do_not_write_back():
    from sb3_difffp import DiffusionQL

    model = her_model(DiffusionQL, learning_starts=1000)
    model.learn(60)
    buffer = model.replay_buffer
    before = buffer.refined_actions.copy()
    samples = buffer.sample(64)
    buffer.write_back(samples, np.full((64, buffer.action_dim), 0.5, dtype=np.float32))
    real = set(zip(samples.batch_indices[samples.writable], samples.env_indices[samples.writable]))
    virtual_only = set(zip(samples.batch_indices[~samples.writable], samples.env_indices[~samples.writable])) - real
    assert real and virtual_only
    for row in real:
        assert np.all(buffer.refined_actions[row] == 0.5)
    for row in virtual_only:
        assert np.array_equal(buffer.refined_actions[row], before[row])
    untouched = np.ones(buffer.refined_actions.shape[:2], dtype=bool)
    untouched[tuple(np.array(sorted(real)).T)] = False
    assert np.array_equal(buffer.refined_actions[untouched], before[untouched])


def test_her_replay_target_uses_real_rows_of_the_same_episode_only():
    from sb3_difffp import DiffusionQL

    model = her_model(DiffusionQL, target_action_source="replay", learning_starts=1000)
    model.learn(60)
    buffer = model.replay_buffer
    samples = buffer.sample(64)
    actions, found = buffer.next_refined_actions(samples)
    assert found.any() and not found[~samples.writable].any()  # a relabelled row's goal is not its next row's
    rows, envs = samples.batch_indices[found], samples.env_indices[found]
    # The row that follows observed the sample's s' (the unnormalised observation of the real, stored goal).
    for key in ("observation", "achieved_goal", "desired_goal"):
        np.testing.assert_array_equal(buffer.observations[key][rows + 1, envs], buffer.next_observations[key][rows, envs])
    np.testing.assert_array_equal(actions[found], buffer.refined_actions[rows + 1, envs])
    model.learning_starts = 0
    model.learn(40, reset_num_timesteps=False)  # and trains with it


def test_her_training_writes_back_real_rows_only(monkeypatch):
    from sb3_difffp import DiffusionQL

    model = her_model(DiffusionQL, refinement_starts=0, persistence_starts=0, learning_starts=40)
    written = []
    original = DiffusionHerReplayBuffer.set_refined_actions

    def record(self, batch_indices, env_indices, actions):
        written.append(len(batch_indices))
        original(self, batch_indices, env_indices, actions)

    monkeypatch.setattr(DiffusionHerReplayBuffer, "set_refined_actions", record)
    model.learn(60)
    n_real = TINY["batch_size"] - int(model.replay_buffer.her_ratio * TINY["batch_size"])
    assert written and set(written) == {n_real}


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_her_subclass_not_refined_refused(model_class):
    class MyHer(HerReplayBuffer):
        pass

    env = BitFlippingEnv(n_bits=4, continuous=True, max_steps=4)
    with pytest.raises(ValueError, match="must derive from DiffusionHerReplayBuffer"):
        model_class("MultiInputPolicy", env, replay_buffer_class=MyHer)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize(
    "action_space",
    [spaces.Discrete(3), spaces.MultiDiscrete([2, 3]), spaces.MultiBinary(2), spaces.Box(-np.inf, np.inf, (2,))],
    ids=["Discrete", "MultiDiscrete", "MultiBinary", "unbounded"],
)
def test_unsupported_action_space_is_an_assertion_error(model_class, action_space):
    # SB3's algorithms assert on supported_action_spaces; the error is a ValueError with our message too.
    with pytest.raises(AssertionError) as error:
        model_class("MlpPolicy", SpacesEnv(BOX, action_space))
    assert isinstance(error.value, ValueError) and isinstance(error.value, UnsupportedSpaceError)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_float64_actions(model_class):
    env = SpacesEnv(spaces.Box(-1, 1, (3,), np.float64), spaces.Box(-2, 2, (2,), np.float64))
    model = model_class("MlpPolicy", env, policy_kwargs=dict(net_arch=[8]), **TINY)
    model.learn(80)
    action, _ = model.predict(env.observation_space.sample(), deterministic=False)
    assert action.dtype == env.action_space.dtype and env.action_space.contains(action)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("net_arch", [[], [4], [4, 4], dict(qf=[8], pi=[8, 4]), dict(qf=[8], pi=[])])
def test_net_arch_as_sb3_takes_it(model_class, net_arch):
    # SB3's test_custom_policy.py::test_custom_offpolicy, with our tiny budget
    model = model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=net_arch), **TINY)
    model.learn(80)
    if net_arch == []:
        assert len(model.actor.denoiser.body) == 0


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_action_box_of_several_axes(model_class):
    # SB3's test_spaces.py::test_action_spaces: the default acting noise has the action's shape, not its flat size
    env = SpacesEnv(BOX, spaces.Box(-1, 1, (2, 2), np.float32))
    model = model_class("MlpPolicy", env, policy_kwargs=dict(net_arch=[8]), **{**TINY, "learning_starts": 2})
    model.learn(64)
    action, _ = model.predict(BOX.sample(), deterministic=True)
    assert action.shape == (2, 2)
