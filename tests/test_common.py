"""Behaviour every diffusion actor-critic shares through DiffusionOffPolicyAlgorithm: input checks, seeding, targets."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import MODEL_LIST, SMALL, PointMassOracle, SpacesEnv
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_difffp import QSM, DiffusionNStepReplayBuffer, DiffusionQL, DiffusionReplayBuffer
from sb3_difffp.envs import TwoPeakBandit

BOX = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


@pytest.mark.parametrize("model_class", MODEL_LIST)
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
def test_discrete_actions_refused(model_class, env):
    with pytest.raises(ValueError, match=f"{model_class.__name__} supports only continuous Box action spaces"):
        model_class("MlpPolicy", env)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_unbounded_actions_refused(model_class):
    env = SpacesEnv(BOX, spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32))
    with pytest.raises(ValueError, match=r"finite bounds.*RescaleAction"):
        model_class("MlpPolicy", env)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("by_class", [False, True], ids=["alias", "class"])
def test_dict_observations_need_multi_input_policy(model_class, by_class):
    env = SpacesEnv(spaces.Dict(position=BOX), BOX)
    policy = model_class.policy_aliases["MlpPolicy"] if by_class else "MlpPolicy"
    with pytest.raises(ValueError, match="You must use `MultiInputPolicy` when working with dict observation space"):
        model_class(policy, env)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(beta_schedule="quadratic"), r"beta_schedule.*'vp', 'cosine', 'linear'"),
        (dict(n_diffusion_steps=0), "n_diffusion_steps must be an integer >= 1"),
        (dict(n_diffusion_steps=2.5), "n_diffusion_steps must be an integer >= 1"),
        (dict(n_diffusion_steps=10**9), "n_diffusion_steps must be an integer >= 1 and <= 1000, got 1000000000"),
        (dict(learning_rate=0), "learning_rate must be a positive number"),
        (dict(learning_rate=-1), "learning_rate must be a positive number"),
        (dict(learning_rate=lambda _: 0.0), "learning_rate must be a positive number"),
        (dict(policy_kwargs=dict(sample_clip="x_0")), r"sample_clip.*'x0', 'xt', 'none'"),
        (dict(batch_size=0), "batch_size must be an integer >= 1, got 0"),
        (dict(batch_size="32"), "batch_size must be an integer >= 1, got '32'"),
        (dict(batch_size=32.0), "batch_size must be an integer >= 1, got 32.0"),
        (dict(gamma=2), r"gamma must be a number in \[0, 1\], got 2"),
        (dict(gamma=-0.5), r"gamma must be a number in \[0, 1\], got -0.5"),
        (dict(gamma="0.99"), r"gamma must be a number in \[0, 1\], got '0.99'"),
        (dict(tau=-0.1), r"tau must be a number in \[0, 1\], got -0.1"),
        (dict(tau=1.5), r"tau must be a number in \[0, 1\], got 1.5"),
        (dict(buffer_size=0), "buffer_size must be an integer >= 1"),
        (dict(learning_starts=-1), "learning_starts must be an integer >= 0"),
        (dict(learning_starts=True), "learning_starts must be an integer >= 0"),
        (dict(gradient_steps=-2), "gradient_steps must be an integer >= 0, or -1"),
        (dict(gradient_steps=1.5), "gradient_steps must be an integer >= 0, or -1"),
        (dict(train_freq=0), "train_freq must be an integer >= 1 .* or a tuple"),
        (dict(train_freq=(1, "stp")), r"train_freq must be .*, got \(1, 'stp'\)"),
        (dict(train_freq=(0, "step")), r"train_freq must be .*, got \(0, 'step'\)"),
        (dict(train_freq=[1, "step"]), r"train_freq must be .*, got \[1, 'step'\]"),
    ],
)
def test_bad_arguments(model_class, kwargs, match):
    with pytest.raises(ValueError, match=match):
        model_class("MlpPolicy", "Pendulum-v1", **kwargs)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(replay_buffer_class=HerReplayBuffer), "stores Dict observations only.*HerReplayBuffer needs"),
        (dict(replay_buffer_class=type("MyHer", (HerReplayBuffer,), {})), "must derive from DiffusionHerReplayBuffer"),
        (dict(replay_buffer_class=ReplayBuffer), "RefinedActionsMixin"),
        (dict(n_steps=3, replay_buffer_class=DiffusionReplayBuffer), "DiffusionNStepReplayBuffer"),
        (dict(n_steps=3, optimize_memory_usage=True), "optimize_memory_usage=True cannot be combined with n_steps > 1"),
    ],
)
def test_bad_replay_buffer(model_class, kwargs, match):
    with pytest.raises(ValueError, match=match):
        model_class("MlpPolicy", "Pendulum-v1", **kwargs)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_bounds_of_the_off_policy_arguments_accepted(model_class):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", batch_size=1, gamma=1, tau=0.0, buffer_size=1, learning_starts=0, gradient_steps=-1
    )
    assert (model.batch_size, model.gamma, model.tau, model.gradient_steps) == (1, 1, 0.0, -1)
    model = model_class("MlpPolicy", "Pendulum-v1", train_freq=(2, "episode"), batch_size=np.int64(8), gamma=np.float32(0.9))
    assert (model.train_freq.frequency, model.train_freq.unit.value) == (2, "episode")


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_linear_schedule_to_zero_accepted(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_rate=lambda progress_remaining: 3e-4 * progress_remaining)
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_n_step_buffer_class_given(model_class):
    model = model_class(
        "MlpPolicy", "Pendulum-v1", buffer_size=1000, n_steps=4, replay_buffer_class=DiffusionNStepReplayBuffer, gamma=0.9
    )
    assert model.replay_buffer.n_steps == 4
    assert model.replay_buffer.gamma == 0.9


@pytest.mark.slow
@pytest.mark.parametrize(
    "model_class, kwargs",
    [
        pytest.param(DiffusionQL, dict(policy_improvement="action_gradient"), id="DiffusionQL-action_gradient"),
        pytest.param(DiffusionQL, dict(policy_improvement="q_loss"), id="DiffusionQL-q_loss"),
        pytest.param(QSM, {}, id="QSM"),
    ],
)
def test_same_seed_same_parameters(model_class, kwargs):
    def run():
        model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL, seed=3, **kwargs)
        return model.learn(300)

    first, second = run(), run()
    first_params, second_params = first.policy.state_dict(), second.policy.state_dict()
    assert first_params.keys() == second_params.keys()
    for key, value in first_params.items():
        assert th.equal(value, second_params[key]), key
    np.testing.assert_array_equal(first.replay_buffer.actions, second.replay_buffer.actions)
    np.testing.assert_array_equal(first.replay_buffer.refined_actions, second.replay_buffer.refined_actions)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_targets_follow_polyak(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=200, policy_kwargs=SMALL, seed=0)
    model.learn(200)
    assert model._n_updates == 0
    critic_target_before = [p.clone() for p in model.critic_target.parameters()]
    actor_target_before = [p.clone() for p in model.actor_target.parameters()]
    model.train(gradient_steps=1, batch_size=64)
    pairs = list(zip(model.critic.parameters(), model.critic_target.parameters(), critic_target_before))
    pairs += list(zip(model.actor.parameters(), model.actor_target.parameters(), actor_target_before))
    for online, target, before in pairs:
        th.testing.assert_close(target, (1 - model.tau) * before + model.tau * online)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_deterministic_action_does_not_depend_on_batch(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    space = model.observation_space
    space.seed(0)
    obs = np.stack([space.sample() for _ in range(4)])
    batch_actions, _ = model.predict(obs, deterministic=True)
    single_actions = np.concatenate([model.predict(obs[i : i + 1], deterministic=True)[0] for i in range(4)])
    np.testing.assert_allclose(batch_actions, single_actions, rtol=1e-5)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_policy_kwargs_of_the_caller_left_as_given(model_class):
    # One dict handed to a diffusion learner and then to TD3 (as fictitious play does for two players) must not
    # carry the diffusion keys over.
    from stable_baselines3 import TD3

    policy_kwargs = {"net_arch": [8]}
    model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=policy_kwargs)
    assert policy_kwargs == {"net_arch": [8]}
    TD3("MlpPolicy", "Pendulum-v1", policy_kwargs=policy_kwargs)


# The acting noise of a fresh model: DiffusionQL anneals from 0.6, QSM keeps the official 0.1.
DEFAULT_EXPLORATION = {DiffusionQL: 0.6, QSM: 0.1}


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_default_exploration_noise(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    assert isinstance(model.action_noise, NormalActionNoise)
    np.testing.assert_array_equal(model.action_noise._mu, np.zeros(1))
    np.testing.assert_allclose(model.action_noise._sigma, DEFAULT_EXPLORATION[model_class] * np.ones(1))


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_exploration_noise_options(model_class):
    assert model_class("MlpPolicy", "Pendulum-v1", exploration_noise_std=0.0).action_noise is None
    model = model_class("MlpPolicy", "Pendulum-v1", exploration_noise_std=0.3)
    np.testing.assert_allclose(model.action_noise._sigma, 0.3 * np.ones(1))
    action_noise = OrnsteinUhlenbeckActionNoise(np.zeros(1), 0.2 * np.ones(1))
    assert model_class("MlpPolicy", "Pendulum-v1", action_noise=action_noise).action_noise is action_noise


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize(
    "value", [-0.1, "0.1", float("nan"), float("inf"), (0.5, float("inf")), (0.5,), (0.5, -0.1), [0.5, "0.1"], (0.6, 0.3, 0.1)]
)
def test_bad_exploration_noise(model_class, value):
    with pytest.raises(ValueError, match=r"exploration_noise_std must be a finite number >= 0 \(a constant noise\) or a pair"):
        model_class("MlpPolicy", "Pendulum-v1", exploration_noise_std=value)


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("value", [-1, 2.5, True])
def test_bad_exploration_decay_steps(model_class, value):
    with pytest.raises(ValueError, match=r"exploration_decay_steps must be an integer >= 0"):
        model_class("MlpPolicy", "Pendulum-v1", exploration_decay_steps=value)


def test_diffusion_ql_default_noise_anneals():
    model = DiffusionQL("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    assert model.exploration_noise_std == (0.6, 0.1) and model.exploration_decay_steps == 5000
    for num_timesteps, expected in ((0, 0.6), (2500, 0.35), (5000, 0.1), (20_000, 0.1)):
        model.num_timesteps = num_timesteps
        assert model.current_exploration_noise_std() == pytest.approx(expected)


class NoiseRecorder(BaseCallback):
    """The acting noise's standard deviation in force at each environment step, from the step count before it."""

    def __init__(self):
        super().__init__()
        self.sigmas: dict[int, float] = {}

    def _on_step(self) -> bool:
        self.sigmas[self.model.num_timesteps] = float(self.model.action_noise._sigma[0])
        return True


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_annealed_noise_is_applied_and_logged(model_class):
    # A pair goes linearly from the first to the second value over the first exploration_decay_steps environment
    # steps, warm-up included; the noise object acts with the value of the current step count, which is logged.
    model = model_class(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=50,
        policy_kwargs=SMALL,
        seed=0,
        exploration_noise_std=(0.5, 0.1),
        exploration_decay_steps=100,
    )
    np.testing.assert_allclose(model.action_noise._sigma, [0.5])
    recorder = NoiseRecorder()
    model.learn(70, callback=recorder)
    # SB3 calls the callback's _on_step before the algorithm's, so the value recorded at step n acted at step n.
    for step in (1, 25, 50, 70):
        assert recorder.sigmas[step] == pytest.approx(0.5 - 0.4 * (step - 1) / 100), step
    np.testing.assert_allclose(model.action_noise._sigma, [0.5 - 0.4 * 0.7])
    assert model.logger.name_to_value["train/exploration_noise_std"] == pytest.approx(0.5 - 0.4 * 0.7)
    model.learn(40, reset_num_timesteps=False)
    np.testing.assert_allclose(model.action_noise._sigma, [0.1])


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_warm_up_spends_the_annealed_noise(model_class):
    # With learning_starts >= exploration_decay_steps, the policy acts with the final noise from its first step.
    model = model_class(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=40,
        policy_kwargs=SMALL,
        seed=0,
        exploration_noise_std=(0.6, 0.1),
        exploration_decay_steps=30,
    )
    recorder = NoiseRecorder()
    model.learn(60, callback=recorder)
    assert recorder.sigmas[1] == pytest.approx(0.6)
    assert all(sigma == pytest.approx(0.1) for step, sigma in recorder.sigmas.items() if step > 30)
    assert model.logger.name_to_value["train/exploration_noise_std"] == pytest.approx(0.1)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_annealed_noise_with_several_envs(model_class):
    # SB3 wraps the noise in a VectorizedActionNoise (one copy per env): every copy follows the schedule.
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import VectorizedActionNoise

    # 3 envs step 3 at a time: the count goes from 9 to 12, past the anneal's end at 10, which still reaches 0.1.
    noise = dict(exploration_noise_std=(0.5, 0.1), exploration_decay_steps=10)
    model = model_class("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=3), learning_starts=50, policy_kwargs=SMALL, **noise)
    model.learn(100)
    assert isinstance(model.action_noise, VectorizedActionNoise)
    for copy in model.action_noise.noises:
        np.testing.assert_allclose(copy._sigma, [0.1])


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_given_action_noise_is_not_annealed(model_class):
    action_noise = NormalActionNoise(np.zeros(1), 0.3 * np.ones(1))
    model = model_class(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=50,
        policy_kwargs=SMALL,
        seed=0,
        action_noise=action_noise,
        exploration_noise_std=(0.6, 0.1),
        exploration_decay_steps=10,
    )
    model.learn(70)
    np.testing.assert_allclose(model.action_noise._sigma, [0.3])
    assert "train/exploration_noise_std" not in model.logger.name_to_value  # the schedule's value would not be applied


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_exploration_is_logged(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=50, policy_kwargs=SMALL, seed=0, exploration_noise_std=0.2)
    model.learn(60)
    values = model.logger.name_to_value
    assert values["train/exploration_noise_std"] == 0.2
    # The chain's samples of an untrained denoiser are spread out; the measure is a standard deviation in [-1, 1].
    assert 0.05 < values["train/policy_spread"] <= 1.0
    assert values["train/policy_spread"] == pytest.approx(model._policy_spread)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_policy_spread_of_a_point_mass_is_zero(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    model.actor.denoiser = PointMassOracle(model.actor.schedule, np.array([0.25]))
    assert model.policy_spread(th.zeros(4, 3)) < 1e-5


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_deterministic_noise_is_a_function_of_the_observation(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    obs = th.tensor([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.1, 0.2, 0.3]])
    noise = model.actor.deterministic_noise(obs)
    steps = model.actor.n_diffusion_steps
    assert noise.shape == (steps + 1, 3, 1)
    # The start a_T differs between observations, is the same for equal ones, and nothing is added on the way.
    assert noise[steps, 0] != noise[steps, 1]
    assert noise[steps, 0] == noise[steps, 2]
    assert not noise[:steps].any()
    th.testing.assert_close(model.actor.deterministic_noise(obs[1:2])[steps, 0], noise[steps, 1])


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_deterministic_action_is_repeatable_and_differs_from_a_sample(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", policy_kwargs=SMALL, seed=0)
    obs = np.tile(np.array([[0.5, -0.5, 0.1]], dtype=np.float32), (64, 1))
    deterministic, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(deterministic, model.predict(obs, deterministic=True)[0])
    assert np.all(deterministic == deterministic[0])
    stochastic, _ = model.predict(obs, deterministic=False)
    assert np.unique(stochastic).size > 32


def test_two_peak_bandit_layouts():
    env = TwoPeakBandit(peaks=(-0.7, 0.4), widths=(0.2, 0.3))
    np.testing.assert_allclose(env.reward(np.array([-0.7, 0.4])), [1.0, 1.0])
    np.testing.assert_allclose(env.reward(np.array([-0.5])), [np.exp(-0.5)])  # one width of the left peak
    np.testing.assert_allclose(env.reward(np.array([0.7])), [np.exp(-0.5)])  # one width of the right peak
    obs, reward, terminated, truncated, _ = env.step(np.array([0.4]))
    assert reward == 1.0 and terminated and not truncated and obs.shape == (1,)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(peaks=(0.6, -0.6)), "peaks must be two increasing positions in"),
        (dict(peaks=(-1.0, 0.6)), "peaks must be two increasing positions in"),
        (dict(peaks=(-0.5, 0.0, 0.5)), "peaks must be two increasing positions in"),
        (dict(widths=0.0), "widths must be > 0"),
        (dict(widths=(0.2, -0.1)), "widths must be > 0"),
    ],
)
def test_two_peak_bandit_bad_layout(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TwoPeakBandit(**kwargs)


def _parameter_change(model, max_grad_norm):
    """Norms of one gradient step's change of the critics' and of the actor's parameters, under SGD with lr 1."""
    model.max_grad_norm = max_grad_norm
    critic_before = th.nn.utils.parameters_to_vector(model.critic.parameters()).clone()
    actor_before = th.nn.utils.parameters_to_vector(model.actor.parameters()).clone()
    model.train(gradient_steps=1, batch_size=32)
    critic_change = (th.nn.utils.parameters_to_vector(model.critic.parameters()) - critic_before).norm().item()
    actor_change = (th.nn.utils.parameters_to_vector(model.actor.parameters()) - actor_before).norm().item()
    return critic_change, actor_change


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_max_grad_norm_bounds_each_update(model_class):
    # Under SGD with lr 1 an update is the gradient itself, so a clipped update is at most max_grad_norm long.
    kwargs = dict(policy_kwargs={**SMALL, "optimizer_class": th.optim.SGD}, learning_rate=1.0, learning_starts=64, seed=0)
    if model_class is DiffusionQL:
        kwargs["refinement_starts"] = 0
    model = model_class("MlpPolicy", "Pendulum-v1", **kwargs)
    model.learn(64)
    critic_change, actor_change = _parameter_change(model, 1e-3)
    assert critic_change == pytest.approx(1e-3, rel=1e-3)
    assert actor_change == pytest.approx(1e-3, rel=1e-3)
    values = model.logger.name_to_value
    assert values["train/critic_grad_norm"] > 1e-3 and values["train/actor_grad_norm"] > 1e-3  # the norm before clipping
    unclipped = _parameter_change(model, None)
    assert min(unclipped) > 1e-2


@pytest.mark.parametrize("model_class", MODEL_LIST)
@pytest.mark.parametrize("value", [0, -1.0, "1", True])
def test_bad_max_grad_norm(model_class, value):
    with pytest.raises(ValueError, match=r"max_grad_norm must be None \(no clipping\) or a number > 0"):
        model_class("MlpPolicy", "Pendulum-v1", max_grad_norm=value)


@pytest.mark.parametrize("model_class", [QSM])  # DiffusionQL's measurements retired it
def test_policy_delay_updates_the_actor_and_targets_every_kth_step(model_class, tmp_path):
    # TD3's delayed policy updates: of 6 gradient steps with policy_delay=3, the critic moves at each, the actor
    # and both targets at the first and the fourth only.
    model = model_class("MlpPolicy", "Pendulum-v1", learning_starts=64, policy_kwargs=SMALL, policy_delay=3, seed=0)
    model.learn(64)
    vector = th.nn.utils.parameters_to_vector
    moved = {"critic": [], "actor": [], "critic_target": [], "actor_target": []}
    for _ in range(6):
        before = {name: vector(getattr(model, name).parameters()).clone() for name in moved}
        model.train(gradient_steps=1, batch_size=32)
        for name in moved:
            moved[name].append(not th.equal(vector(getattr(model, name).parameters()), before[name]))
    assert moved["critic"] == [True] * 6
    for name in ("actor", "critic_target", "actor_target"):
        assert moved[name] == [True, False, False, True, False, False], name
    model.save(tmp_path / "model")
    assert model_class.load(tmp_path / "model").policy_delay == 3


@pytest.mark.parametrize("model_class", [QSM])
@pytest.mark.parametrize("value", [0, -1, 1.5, "2", True])
def test_bad_policy_delay(model_class, value):
    with pytest.raises(ValueError, match=r"policy_delay must be an integer >= 1"):
        model_class("MlpPolicy", "Pendulum-v1", policy_delay=value)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_annealing_resumes_after_load(model_class, tmp_path):
    noise = dict(exploration_noise_std=(0.5, 0.1), exploration_decay_steps=40)
    kwargs = dict(learning_starts=50, policy_kwargs=SMALL, seed=0, **noise)
    model = model_class("MlpPolicy", "Pendulum-v1", **kwargs).learn(70)
    model.save(tmp_path / "model")
    loaded = model_class.load(tmp_path / "model", env=gym.make("Pendulum-v1"))
    assert loaded.current_exploration_noise_std() == pytest.approx(model.current_exploration_noise_std())
    loaded.learn(40, reset_num_timesteps=False)
    np.testing.assert_allclose(loaded.action_noise._sigma, [0.1])
