import numpy as np
import pytest
import torch as th
from conftest import SMALL, SpacesEnv
from gymnasium import spaces
from torch import nn

from sb3_difffp import QSM

OBS_SPACE = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
ACTION_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
A_STAR = th.tensor([0.5, -0.3])


class QuadraticCritic(nn.Module):
    """Critics ``Q_j(s, a) = -scale * ||a - c_j||^2``, one per centre, in ContinuousCritic's output format."""

    def __init__(self, centers, scale=0.5):
        super().__init__()
        self.centers = [th.as_tensor(center, dtype=th.float32) for center in centers]
        self.scale = scale

    def forward(self, observations, actions):
        return tuple(-self.scale * ((actions - center) ** 2).sum(dim=1, keepdim=True) for center in self.centers)


def make_qsm(**kwargs):
    kwargs = {"policy_kwargs": SMALL, "seed": 0, **kwargs}
    return QSM("MlpPolicy", SpacesEnv(OBS_SPACE, ACTION_SPACE), **kwargs)


def batch(n=4096, seed=0):
    generator = th.Generator().manual_seed(seed)
    observations = th.rand(n, 3, generator=generator) * 2 - 1
    actions = th.rand(n, 2, generator=generator) * 2 - 1
    return observations, actions


@pytest.mark.parametrize("q_score_scale", [1.0, 50.0])
@pytest.mark.parametrize(
    "centers",
    [[A_STAR, A_STAR], [A_STAR, th.tensor([-0.25, 0.75])]],
    ids=["same-critics", "different-critics"],
)
def test_loss_is_zero_when_eps_matches_the_q_score(monkeypatch, q_score_scale, centers):
    # With Q_j = -0.5 ||a - c_j||^2, -M_q mean_j grad_a Q_j(a_t) = M_q (a_t - mean_j c_j) (the official, raw target).
    model = make_qsm(q_score_scale=q_score_scale, q_score_normalization="none")
    mean_center = th.stack(centers).mean(dim=0)
    monkeypatch.setattr(model, "critic", QuadraticCritic(centers))
    monkeypatch.setattr(
        model.actor, "noise_prediction", lambda observations, noisy_actions, t: q_score_scale * (noisy_actions - mean_center)
    )
    loss = model.q_score_matching_loss(*batch())
    assert loss.item() < 1e-10


def record_zero_prediction(monkeypatch, model):
    """Make the actor predict zero noise, and record the noised actions and steps it is asked about."""
    seen = {}

    def zero_prediction(observations, noisy_actions, t):
        seen.update(noisy_actions=noisy_actions.detach().clone(), t=t.clone())
        return th.zeros_like(noisy_actions)

    monkeypatch.setattr(model.actor, "noise_prediction", zero_prediction)
    return seen


@pytest.mark.parametrize("q_score_scale", [1.0, 50.0])
def test_loss_with_zero_eps_is_the_squared_target(monkeypatch, q_score_scale):
    model = make_qsm(q_score_scale=q_score_scale, q_score_normalization="none")
    monkeypatch.setattr(model, "critic", QuadraticCritic([A_STAR, A_STAR]))
    seen = record_zero_prediction(monkeypatch, model)
    observations, actions = batch()
    loss = model.q_score_matching_loss(observations, actions)

    noisy_actions, t = seen["noisy_actions"], seen["t"]
    expected = ((q_score_scale * (noisy_actions.double() - A_STAR.double())) ** 2).mean().item()
    assert expected > 0
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    # The target is taken at noised replay actions a_t = sqrt(abar_t) a + sqrt(1 - abar_t) eps, t uniform over the steps.
    schedule = model.actor.schedule
    assert set(t.tolist()) == set(range(model.n_diffusion_steps))
    eps = (noisy_actions - schedule.sqrt_alphas_cumprod[t].unsqueeze(-1) * actions) / schedule.sqrt_one_minus_alphas_cumprod[
        t
    ].unsqueeze(-1)
    assert eps.mean().abs().item() < 0.05
    assert eps.std().item() == pytest.approx(1.0, abs=0.05)


def test_loss_trains_the_actor_only():
    model = make_qsm()
    observations, actions = batch(n=64)
    model.q_score_matching_loss(observations, actions).backward()
    assert all(param.grad is None for param in model.critic.parameters())
    assert all(param.grad is not None for param in model.actor.denoiser.parameters())


def test_normalized_target(monkeypatch):
    # The default target: -M_q sigma_t J / mean_batch ||J||, with J = mean_j grad_a Q_j(a_t) = -(a_t - c) here.
    model = make_qsm()
    monkeypatch.setattr(model, "critic", QuadraticCritic([A_STAR, A_STAR]))
    seen = record_zero_prediction(monkeypatch, model)
    loss = model.q_score_matching_loss(*batch())
    q_grad = -(seen["noisy_actions"].double() - A_STAR.double())
    sigma = model.actor.schedule.sqrt_one_minus_alphas_cumprod[seen["t"]].double().unsqueeze(-1)
    target = -model.q_score_scale * sigma * q_grad / q_grad.norm(dim=1).mean()
    assert loss.item() == pytest.approx((target**2).mean().item(), rel=1e-5)


@pytest.mark.parametrize("normalization, scale_free", [("batch", True), ("none", False)])
def test_target_is_scale_free_only_when_normalized(monkeypatch, normalization, scale_free):
    # Q and 100 Q have the same greedy policy: the normalised target is the same for both, the official one 100x larger.
    losses = []
    for critic_scale in (0.5, 50.0):
        model = make_qsm(q_score_normalization=normalization)
        monkeypatch.setattr(model, "critic", QuadraticCritic([A_STAR, A_STAR], scale=critic_scale))
        monkeypatch.setattr(
            model.actor, "noise_prediction", lambda observations, noisy_actions, t: th.zeros_like(noisy_actions)
        )
        th.manual_seed(0)
        losses.append(model.q_score_matching_loss(*batch()).item())
    if scale_free:
        assert losses[1] == pytest.approx(losses[0], rel=1e-5)
    else:
        assert losses[1] == pytest.approx(1e4 * losses[0], rel=1e-4)


def train_on_quadratic_critic(model, critic_scale, seed, steps=300):
    """The actor alone learns the Q-score of a fixed critic ``Q = -critic_scale ||a - a*||^2`` on uniform actions."""
    model.critic = QuadraticCritic([A_STAR, A_STAR], scale=critic_scale)
    generator = th.Generator().manual_seed(seed)
    for _ in range(steps):
        actions = th.rand(256, 2, generator=generator) * 2 - 1
        loss = model.q_score_matching_loss(th.zeros(256, 3), actions)
        model.actor.optimizer.zero_grad()
        loss.backward()
        model.actor.optimizer.step()
    with th.no_grad():
        return model.actor.sample(th.zeros(512, 3))


@pytest.mark.parametrize("critic_scale", [1.0, 100.0])
def test_default_target_does_not_saturate(critic_scale):
    # Whatever the critic's scale, the default chain's samples spread around a*, inside the bounds, and the
    # deterministic action (the DDIM chain) lands near a* (it started at distance > 0.8).
    model = make_qsm(learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64]))
    sampled = train_on_quadratic_critic(model, critic_scale, seed=0)
    assert (sampled.mean(dim=0) - A_STAR).abs().max().item() < 0.15
    assert (sampled.abs() > 0.99).float().mean().item() < 0.05
    deterministic = model.actor(th.zeros(8, 3), deterministic=True).detach()
    assert (deterministic - A_STAR).norm(dim=1).max().item() < 0.25


def test_official_target_saturates():
    # The official target -M_q grad Q with M_q = 50 (5 steps, vp): the chain overshoots to the bounds.
    model = make_qsm(
        q_score_normalization="none",
        q_score_scale=50.0,
        n_diffusion_steps=5,
        learning_rate=1e-3,
        policy_kwargs=dict(net_arch=[64, 64]),
    )
    sampled = train_on_quadratic_critic(model, 1.0, seed=0)
    assert (sampled.abs() > 0.99).float().mean().item() > 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_actor_climbs_the_critic(seed):
    # A fixed critic Q = -||a - a*||^2, whose Q-score the denoiser learns on uniform actions: sampling must then
    # concentrate at a*; with the sign of the target flipped it is pushed to the corners instead. The official target
    # with M_q = 1: the 5-step chain of eps = 2 M_q (a_t - a*) contracts to a* for M_q near 1 and overshoots for M_q
    # much larger.
    model = make_qsm(
        q_score_scale=1.0,
        q_score_normalization="none",
        n_diffusion_steps=5,
        learning_rate=1e-3,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=seed,
    )
    model.critic = QuadraticCritic([A_STAR, A_STAR], scale=1.0)
    observations = th.zeros(512, 3)
    generator = th.Generator().manual_seed(seed)

    def distance_to_a_star():
        with th.no_grad():
            sampled = model.actor.sample(observations)
        return (sampled - A_STAR).norm(dim=1).mean().item(), sampled.mean(dim=0)

    before, _ = distance_to_a_star()
    for _ in range(300):
        actions = th.rand(256, 2, generator=generator) * 2 - 1
        loss = model.q_score_matching_loss(observations[:256], actions)
        model.actor.optimizer.zero_grad()
        loss.backward()
        model.actor.optimizer.step()
    after, mean_action = distance_to_a_star()
    assert before > 0.8
    assert after < 0.25, (before, after)
    assert (mean_action - A_STAR).abs().max().item() < 0.15, mean_action


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(q_score_scale=5.0),
        dict(target_policy_noise=0.0),
        dict(target_noise_clip=0.0),
        dict(exploration_noise_std=0.0),
    ],
    ids=lambda kwargs: "-".join(f"{key}={value}" for key, value in kwargs.items()),
)
def test_options(kwargs):
    model = QSM("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL, seed=0, **kwargs)
    model.learn(150)
    assert model._n_updates == 50
    for key, value in kwargs.items():
        assert getattr(model, key) == value
    assert np.isfinite(model.logger.name_to_value["train/actor_loss"])


def test_default_sampler_clips_the_iterate():
    model = make_qsm()
    assert model.actor.sample_clip == "xt"
    assert model.actor_target.sample_clip == "xt"


def sampled_and_target_actions(model, n=1024):
    """The target actor's samples and the critic target's actions for one batch, from the same random draws."""
    observations, _ = batch(n=n)
    with th.no_grad():
        th.manual_seed(0)
        sampled = model.actor_target.sample(observations)
        th.manual_seed(0)
        targets = model._target_actions(observations)
    return sampled, targets


def test_target_actions_without_noise_are_the_target_actors_samples():
    sampled, targets = sampled_and_target_actions(make_qsm(target_policy_noise=0.0))
    assert th.equal(targets, sampled)


@pytest.mark.parametrize("target_policy_noise, target_noise_clip", [(0.1, 0.5), (10.0, 0.2)])
def test_target_noise_is_clipped(target_policy_noise, target_noise_clip):
    model = make_qsm(target_policy_noise=target_policy_noise, target_noise_clip=target_noise_clip)
    sampled, targets = sampled_and_target_actions(model)
    assert targets.min().item() >= -1.0 and targets.max().item() <= 1.0
    shift = (targets - sampled).abs()
    assert shift.max().item() <= target_noise_clip + 1e-6
    assert (shift > 0).float().mean().item() > 0.5


def test_large_target_noise_moves_by_the_clip():
    # N(0, 10) noise clipped to 0.2: nearly every draw is clipped, so away from the bounds an action moves by 0.2.
    sampled, targets = sampled_and_target_actions(make_qsm(target_policy_noise=10.0, target_noise_clip=0.2))
    interior = sampled.abs() <= 0.8
    assert interior.float().mean().item() > 0.1
    moved_by_clip = ((targets - sampled).abs()[interior] - 0.2).abs() < 1e-6
    assert moved_by_clip.float().mean().item() > 0.95


def test_train_leaves_refined_actions_alone():
    model = QSM("MlpPolicy", "Pendulum-v1", learning_starts=200, policy_kwargs=SMALL, seed=0)
    model.learn(200)
    model.train(gradient_steps=3, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    logged = model.logger.name_to_value
    assert "train/action_refinement" not in logged
    for key in ("train/critic_loss", "train/actor_loss", "train/q_value"):
        assert np.isfinite(logged[key]), key


def test_save_load_keeps_the_qsm_parameters(tmp_path):
    kwargs = dict(
        q_score_scale=7.0,
        q_score_normalization="none",
        target_policy_noise=0.2,
        target_noise_clip=0.3,
        exploration_noise_std=0.25,
    )
    make_qsm(**kwargs).save(tmp_path / "qsm.zip")
    loaded = QSM.load(tmp_path / "qsm.zip", env=SpacesEnv(OBS_SPACE, ACTION_SPACE))
    for key, value in kwargs.items():
        assert getattr(loaded, key) == value, key
    np.testing.assert_allclose(loaded.action_noise._sigma, 0.25 * np.ones(2))
    assert loaded.actor.sample_clip == "xt"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        pytest.param(dict(q_score_scale=0.0), r"q_score_scale \(M_q\) must be > 0", id="q_score_scale=0"),
        pytest.param(dict(q_score_scale=-1.0), r"q_score_scale \(M_q\) must be > 0", id="q_score_scale=-1"),
        pytest.param(dict(q_score_scale=float("nan")), r"q_score_scale \(M_q\) must be > 0", id="q_score_scale=nan"),
        pytest.param(dict(q_score_scale="3"), r"q_score_scale \(M_q\) must be > 0, got '3'", id="q_score_scale='3'"),
        pytest.param(dict(target_policy_noise=-0.1), "target_policy_noise must be >= 0", id="target_policy_noise=-0.1"),
        pytest.param(dict(target_noise_clip="0.5"), "target_noise_clip must be >= 0, got '0.5'", id="target_noise_clip='0.5'"),
        pytest.param(dict(target_noise_clip=-1.0), "target_noise_clip must be >= 0", id="target_noise_clip=-1"),
        pytest.param(dict(q_score_normalization="max"), "q_score_normalization.*'batch', 'none'", id="q_score_normalization"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        QSM("MlpPolicy", "Pendulum-v1", **kwargs)


@pytest.mark.slow
def test_sb3_continuous_identity():
    # Stable-Baselines3's tests/test_identity.py::test_continuous, with the settings it gives TD3.
    from stable_baselines3.common.envs import IdentityEnvBox
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.noise import NormalActionNoise

    env = IdentityEnvBox(eps=0.5)
    action_noise = NormalActionNoise(mean=np.zeros(1), sigma=0.1 * np.ones(1))
    kwargs = dict(policy_kwargs=dict(net_arch=[64, 64]), seed=0, gamma=0.95, action_noise=action_noise)
    model = QSM("MlpPolicy", env, learning_rate=1e-3, **kwargs).learn(400)
    evaluate_policy(model, env, n_eval_episodes=20, reward_threshold=90, warn=False)
