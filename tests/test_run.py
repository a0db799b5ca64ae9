import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import MODEL_LIST, SMALL
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sb3_difffp import QSM, DiffusionNStepReplayBuffer, DiffusionQL, DiffusionReplayBuffer
from sb3_difffp.diffusion.critics import StackedLinear

# What each algorithm logs under train/ besides what every one of them logs.
COMMON_TRAIN_KEYS = (
    "train/critic_loss",
    "train/actor_loss",
    "train/q_value",
    "train/policy_spread",
    "train/exploration_noise_std",
)
OWN_TRAIN_KEYS = {DiffusionQL: {"train/action_refinement"}, QSM: set()}


def short_pendulum(max_episode_steps=50):
    return Monitor(gym.make("Pendulum-v1", max_episode_steps=max_episode_steps))


class SmallExtractor(BaseFeaturesExtractor):
    def __init__(self, observation_space, features_dim=8):
        super().__init__(observation_space, features_dim)
        self.net = nn.Sequential(nn.Linear(get_flattened_obs_dim(observation_space), features_dim), nn.Tanh())

    def forward(self, observations):
        return self.net(observations)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_defaults(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1")
    model.learn(150)
    assert model.num_timesteps == 150
    assert model._n_updates > 0


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("beta_schedule", ["vp", "cosine", "linear"])
def test_beta_schedule(model_class, beta_schedule):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, beta_schedule=beta_schedule, policy_kwargs=SMALL, seed=0
    )
    model.learn(150)
    assert model._n_updates == 50
    assert model.actor.schedule.beta_schedule == beta_schedule
    assert model.actor_target.schedule.beta_schedule == beta_schedule


@pytest.mark.parametrize("policy_improvement", ["action_gradient", "q_loss"])
def test_policy_improvement(policy_improvement):
    model = DiffusionQL(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, policy_improvement=policy_improvement, policy_kwargs=SMALL, seed=0
    )
    model.learn(150)
    assert model._n_updates == 50


@pytest.mark.parametrize("persist_refined_actions", [True, False])
@pytest.mark.parametrize("action_gradient_steps", [0, 3])
def test_refinement_options(persist_refined_actions, action_gradient_steps):
    model = DiffusionQL(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=100,
        persist_refined_actions=persist_refined_actions,
        action_gradient_steps=action_gradient_steps,
        refinement_starts=0,
        persistence_starts=0,
        policy_kwargs=SMALL,
    )
    model.learn(150)
    buffer = model.replay_buffer
    refined_unchanged = np.array_equal(buffer.refined_actions[: buffer.pos], buffer.actions[: buffer.pos])
    assert refined_unchanged == (not persist_refined_actions or action_gradient_steps == 0)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("n_diffusion_steps", [1, 10])
def test_n_diffusion_steps(model_class, n_diffusion_steps):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, n_diffusion_steps=n_diffusion_steps, policy_kwargs=SMALL
    )
    model.learn(150)
    assert model.actor.schedule.n_steps == n_diffusion_steps
    assert model.actor_target.denoiser.n_steps == n_diffusion_steps


@pytest.mark.parametrize("action_grad_norm", ["auto", 0.5])
def test_action_grad_norm(action_grad_norm):
    model = DiffusionQL(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, action_grad_norm=action_grad_norm, policy_kwargs=SMALL
    )
    model.learn(150)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_multi_env(model_class):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = model_class("MlpPolicy", env, learning_starts=100, policy_kwargs=SMALL, seed=0)
    model.learn(150)
    assert model.replay_buffer.n_envs == 2
    assert model.replay_buffer.refined_actions.shape == model.replay_buffer.actions.shape


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_n_steps(model_class):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, n_steps=3, policy_kwargs=SMALL)
        model.learn(150)
    assert isinstance(model.replay_buffer, DiffusionNStepReplayBuffer)
    assert model.replay_buffer.n_steps == 3
    assert model.replay_buffer.gamma == model.gamma
    assert not [w for w in caught if "n_steps" in str(w.message)]


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_optimize_memory_usage(model_class):
    model = model_class(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=100,
        optimize_memory_usage=True,
        replay_buffer_kwargs=dict(handle_timeout_termination=False),
        policy_kwargs=SMALL,
    )
    model.learn(150)
    assert isinstance(model.replay_buffer, DiffusionReplayBuffer)
    assert model.replay_buffer.optimize_memory_usage


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_action_noise(model_class):
    action_noise = NormalActionNoise(np.zeros(1), 0.1 * np.ones(1))
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, action_noise=action_noise, policy_kwargs=SMALL)
    model.learn(150)
    assert model.action_noise is action_noise


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("gradient_steps", [-1, 2])
def test_train_freq_episode(model_class, gradient_steps):
    model = model_class(
        "MlpPolicy",
        short_pendulum(),
        learning_starts=100,
        train_freq=(1, "episode"),
        gradient_steps=gradient_steps,
        policy_kwargs=SMALL,
    )
    model.learn(150)
    # Training starts after the episode that ends at step 150: as many gradient steps as env steps, or 2.
    assert model._n_updates == (50 if gradient_steps == -1 else 2)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("net_arch", [[32], [32, 16], dict(pi=[32], qf=[32, 32])])
def test_net_arch(model_class, net_arch):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=dict(net_arch=net_arch))
    model.learn(150)
    pi_arch = net_arch["pi"] if isinstance(net_arch, dict) else net_arch
    qf_arch = net_arch["qf"] if isinstance(net_arch, dict) else net_arch
    assert model.actor.net_arch == pi_arch
    linear_layers = [m for m in model.critic.q_net if isinstance(m, StackedLinear)]
    assert [layer.out_features for layer in linear_layers[:-1]] == qf_arch


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_activation_fn(model_class):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=dict(net_arch=[32, 32], activation_fn=nn.Mish)
    )
    model.learn(150)
    assert any(isinstance(m, nn.Mish) for m in model.actor.denoiser.modules())
    assert any(isinstance(m, nn.Mish) for m in model.critic.modules())


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("sample_clip", ["x0", "xt", "none"])
def test_sample_clip(model_class, sample_clip):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=dict(net_arch=[32, 32], sample_clip=sample_clip)
    )
    model.learn(150)
    assert model.actor.sample_clip == sample_clip
    assert model.actor_target.sample_clip == sample_clip
    actions, _ = model.predict(np.zeros((16, 3), dtype=np.float32))
    assert np.all(np.abs(actions) <= 2.0)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_n_critics(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=dict(net_arch=[32, 32], n_critics=3))
    model.learn(150)
    assert len(model.critic(th.zeros(5, 3), th.zeros(5, 1))) == 3
    assert model.critic_target.stacked_forward(th.zeros(5, 3), th.zeros(5, 1)).shape == (3, 5, 1)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("share_features_extractor", [True, False])
def test_custom_features_extractor(model_class, share_features_extractor):
    model = model_class(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=100,
        policy_kwargs=dict(
            net_arch=[32, 32],
            features_extractor_class=SmallExtractor,
            features_extractor_kwargs=dict(features_dim=6),
            share_features_extractor=share_features_extractor,
        ),
    )
    extractor_before = [p.detach().clone() for p in model.actor.features_extractor.parameters()]
    model.learn(150)
    for network in (model.actor, model.actor_target, model.critic, model.critic_target):
        assert isinstance(network.features_extractor, SmallExtractor)
        assert network.features_extractor.features_dim == 6
    assert (model.critic.features_extractor is model.actor.features_extractor) == share_features_extractor
    assert (model.critic_target.features_extractor is model.actor_target.features_extractor) == share_features_extractor
    # The actor loss trains the actor's extractor.
    extractor_after = list(model.actor.features_extractor.parameters())
    assert any(not th.equal(before, after) for before, after in zip(extractor_before, extractor_after))
    if share_features_extractor:
        critic_optimized = {id(p) for group in model.critic.optimizer.param_groups for p in group["params"]}
        assert not critic_optimized & {id(p) for p in model.actor.features_extractor.parameters()}


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_share_features_extractor_mlp(model_class):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=dict(net_arch=[32, 32], share_features_extractor=True)
    )
    model.learn(150)
    assert model.critic.features_extractor is model.actor.features_extractor


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_learning_rate_schedule(model_class):
    def schedule(progress_remaining):
        return 1e-3 * (0.5 + 0.5 * progress_remaining)

    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, learning_rate=schedule, policy_kwargs=SMALL)
    model.learn(150)
    expected = schedule(model._current_progress_remaining)
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        assert optimizer.param_groups[0]["lr"] == pytest.approx(expected)
    assert expected < 1e-3


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_lambda_learning_rate(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, learning_rate=lambda _: 1e-3, policy_kwargs=SMALL)
    model.learn(150)
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        assert optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)


@pytest.mark.filterwarnings("ignore::tqdm.TqdmExperimentalWarning")
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_progress_bar(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL)
    model.learn(150, progress_bar=True)
    assert model.num_timesteps == 150


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_callbacks(model_class, tmp_path):
    eval_callback = EvalCallback(
        short_pendulum(), n_eval_episodes=1, eval_freq=75, log_path=str(tmp_path / "eval"), best_model_save_path=str(tmp_path)
    )
    checkpoint_callback = CheckpointCallback(save_freq=75, save_path=str(tmp_path / "checkpoints"))
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL)
    model.learn(150, callback=[eval_callback, checkpoint_callback])
    evaluations = np.load(tmp_path / "eval" / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], [75, 150])
    assert (tmp_path / "best_model.zip").exists()
    assert (tmp_path / "checkpoints" / "rl_model_75_steps.zip").exists()
    assert (tmp_path / "checkpoints" / "rl_model_150_steps.zip").exists()
    assert isinstance(model_class.load(tmp_path / "checkpoints" / "rl_model_150_steps.zip"), model_class)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_tensorboard(model_class, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    # DiffusionQL logs train/action_refinement once refinement has started.
    extra = {"refinement_starts": 0} if model_class is DiffusionQL else {}
    model = model_class(
        "MlpPolicy", short_pendulum(), learning_starts=100, tensorboard_log=str(tmp_path), policy_kwargs=SMALL, **extra
    )
    model.learn(150, log_interval=1)
    log_dirs = list(tmp_path.glob(f"{model_class.__name__}_*"))
    assert len(log_dirs) == 1
    accumulator = EventAccumulator(str(log_dirs[0]))
    accumulator.Reload()
    scalars = accumulator.Tags()["scalars"]
    for key in COMMON_TRAIN_KEYS:
        assert key in scalars, key
    for key in set().union(*OWN_TRAIN_KEYS.values()):
        assert (key in scalars) == (key in OWN_TRAIN_KEYS[model_class]), key
    for key in COMMON_TRAIN_KEYS:
        assert all(np.isfinite(event.value) for event in accumulator.Scalars(key)), key


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_evaluate_policy(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL)
    model.learn(150)
    mean_reward, std_reward = evaluate_policy(model, short_pendulum(), n_eval_episodes=2)
    assert np.isfinite(mean_reward) and np.isfinite(std_reward)
    assert mean_reward <= 0  # Pendulum's rewards are never positive


@pytest.mark.skipif(not th.cuda.is_available(), reason="CUDA not available")
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_cuda(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL, device="cuda")
    model.learn(150)
    assert model.actor.device.type == "cuda"
    actions, _ = model.predict(np.zeros((4, 3), dtype=np.float32), deterministic=True)
    again, _ = model.predict(np.zeros((4, 3), dtype=np.float32), deterministic=True)
    np.testing.assert_array_equal(actions, again)
