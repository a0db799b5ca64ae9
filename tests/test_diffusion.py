import numpy as np
import pytest
import torch as th
from conftest import PointMassOracle

from sb3_difffp.diffusion.ddpm import (
    BETA_SCHEDULES,
    SAMPLE_CLIPS,
    NoiseSchedule,
    ddpm_loss,
    ddpm_sample,
    make_beta_schedule,
    x0_variances,
)
from sb3_difffp.diffusion.denoiser import PREDICTIONS, Denoiser, SinusoidalTimeEmbedding
from sb3_difffp.diffusion.observation_noise import observation_noise

N_STEPS = [1, 2, 3, 5, 10, 20, 100, 1000]


@pytest.mark.parametrize("name", BETA_SCHEDULES)
@pytest.mark.parametrize("n_steps", N_STEPS)
def test_schedule_reaches_noise(name, n_steps):
    betas = make_beta_schedule(name, n_steps)
    assert betas.shape == (n_steps,)
    assert betas.dtype == np.float64
    assert np.all(betas > 0) and np.all(betas < 1)
    schedule = NoiseSchedule(name, n_steps)
    abar = schedule.alphas_cumprod
    assert np.all(np.diff(abar) < 0)
    assert abar[-1] < 0.01


def test_linear_schedule_is_ddpm_at_1000_steps():
    np.testing.assert_allclose(make_beta_schedule("linear", 1000), np.linspace(1e-4, 0.02, 1000), rtol=1e-12)


@pytest.mark.parametrize("n_steps", N_STEPS)
def test_vp_final_alpha_bar(n_steps):
    abar_final = NoiseSchedule("vp", n_steps).alphas_cumprod[-1]
    np.testing.assert_allclose(abar_final, np.exp(-(0.1 + 10.0) / 2), rtol=1e-9)


@pytest.mark.parametrize("n_steps", [2, 5, 10, 20])
def test_geometric_noise_levels(n_steps):
    # sqrt(1 - abar_t) runs geometrically from 0.05 to vp's last noise level: one ratio between every two steps.
    sigmas = np.sqrt(1.0 - NoiseSchedule("geometric", n_steps).alphas_cumprod)
    np.testing.assert_allclose(sigmas[0], 0.05, rtol=1e-6)
    np.testing.assert_allclose(sigmas[-1], np.sqrt(1.0 - NoiseSchedule("vp", n_steps).alphas_cumprod[-1]), rtol=1e-6)
    ratios = sigmas[1:] / sigmas[:-1]
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-5)


@pytest.mark.parametrize("sigma_min", [0.02, 0.1])
def test_geometric_finest_level_is_a_parameter(sigma_min):
    sigmas = np.sqrt(1.0 - NoiseSchedule("geometric", 10, sigma_min=sigma_min).alphas_cumprod)
    np.testing.assert_allclose(sigmas[0], sigma_min, rtol=1e-6)
    # The other schedules have no such level: the same betas whatever it is.
    np.testing.assert_array_equal(make_beta_schedule("vp", 10, sigma_min), make_beta_schedule("vp", 10))


@pytest.mark.parametrize("sigma_min", [0.0, -0.1, 1.0])
def test_geometric_finest_level_out_of_range(sigma_min):
    with pytest.raises(ValueError, match=r"sigma_min must be in \(0, 0\.99"):
        make_beta_schedule("geometric", 10, sigma_min)


def test_package_default_schedule():
    """One default noise schedule: DiffusionQL's, the policies', the actor's and the distilled average's."""
    import inspect

    from sb3_difffp import DiffusionQL
    from sb3_difffp.diffusion.actor import DiffusionActor
    from sb3_difffp.diffusion.ddpm import DEFAULT_BETA_SCHEDULE, DEFAULT_DIFFUSION_STEPS
    from sb3_difffp.diffusion.policies import DiffusionPolicy
    from sb3_difffp.fictitious_play.distillation import POLICY_DEFAULTS

    for owner in (DiffusionQL, DiffusionActor, DiffusionPolicy):
        parameters = inspect.signature(owner.__init__).parameters
        assert parameters["n_diffusion_steps"].default == DEFAULT_DIFFUSION_STEPS == 10
        assert parameters["beta_schedule"].default == DEFAULT_BETA_SCHEDULE == "geometric"
    assert POLICY_DEFAULTS["diffusion"]["n_diffusion_steps"] == DEFAULT_DIFFUSION_STEPS
    assert POLICY_DEFAULTS["diffusion"]["beta_schedule"] == DEFAULT_BETA_SCHEDULE


def test_unknown_schedule():
    with pytest.raises(ValueError, match="'vp', 'cosine', 'linear'"):
        make_beta_schedule("quadratic", 5)
    with pytest.raises(ValueError, match="'vp', 'cosine', 'linear'"):
        NoiseSchedule("quadratic", 5)


@pytest.mark.parametrize("n_steps", [0, -1, 2.5, True])
def test_bad_number_of_steps(n_steps):
    with pytest.raises(ValueError, match="integer >= 1"):
        make_beta_schedule("vp", n_steps)


@pytest.mark.parametrize("name", BETA_SCHEDULES)
def test_posterior_mean_forms_agree(name):
    # The x0 form (Ho et al. Eq. 7) and the noise form (Eq. 11) of the posterior mean are the same quantity.
    schedule = NoiseSchedule(name, 10)
    rng = np.random.default_rng(0)
    x, eps = rng.normal(size=(2, 32))
    for t in range(schedule.n_steps):
        x0 = schedule.recip_sqrt_abar[t] * x - schedule.sqrt_recipm1_abar[t] * eps
        mean_x0 = schedule.posterior_coef_x0[t] * x0 + schedule.posterior_coef_xt[t] * x
        mean_eps = schedule.recip_sqrt_alpha[t] * (x - schedule.eps_coef[t] * eps)
        np.testing.assert_allclose(mean_x0, mean_eps, rtol=1e-9, atol=1e-9)


def test_time_embedding_dim():
    embedding = SinusoidalTimeEmbedding(8)
    assert embedding(th.arange(5)).shape == (5, 8)
    for dim in (0, 1, 7):
        with pytest.raises(ValueError, match="even integer >= 2"):
            SinusoidalTimeEmbedding(dim)


def test_denoiser_without_hidden_layer_is_linear():
    # net_arch=[] as SB3's TD3 takes it (a linear actor): one linear layer of [a_t, emb(t), features]
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=5, net_arch=[])
    assert [type(m) for m in denoiser.body] == []
    x, t, features = th.randn(4, 2), th.tensor([0, 1, 2, 4]), th.randn(4, 3)
    emb = denoiser.time_mlp(t)
    assert th.allclose(denoiser(x, t, features), denoiser.input_layer(th.cat([x, emb, features], dim=1)), atol=1e-6)
    schedule = NoiseSchedule("vp", 5)
    assert ddpm_sample(denoiser, schedule, features).shape == (4, 2)


@pytest.mark.parametrize("net_arch", [[16], [16, 8]])
def test_denoiser_split_first_layer(net_arch):
    th.manual_seed(0)
    n_steps, batch_size = 7, 11
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=n_steps, net_arch=net_arch, activation_fn=th.nn.Mish)
    x = th.randn(batch_size, 2)
    t = th.randint(0, n_steps, (batch_size,))
    features = th.randn(batch_size, 3)
    naive = denoiser.body(denoiser.input_layer(th.cat([x, denoiser.time_mlp(t), features], dim=-1)))
    th.testing.assert_close(denoiser(x, t, features), naive, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("net_arch", [[], [16], [16, 8]])
def test_chain_functions_compute_what_the_modules_compute_to_the_bit(net_arch):
    # The chain looks its weights up once and calls the layers as functions: the same numbers as the modules, and the
    # same gradients.
    th.manual_seed(0)
    n_steps, action_dim = 7, 2
    denoiser = Denoiser(action_dim=action_dim, features_dim=3, n_steps=n_steps, net_arch=net_arch, activation_fn=th.nn.Mish)
    weight = denoiser.input_layer.weight
    x, features = th.randn(11, action_dim, requires_grad=True), th.randn(11, 3)
    table = th.nn.functional.linear(denoiser.time_mlp(th.arange(n_steps)), weight[:, action_dim : action_dim + 16])
    assert th.equal(denoiser.time_table(), table)
    condition = denoiser.condition(features)
    expected = denoiser.body(th.nn.functional.linear(x, weight[:, :action_dim]) + table[3] + condition)
    output = denoiser.denoise_function()(x, denoiser.time_table()[3], condition)
    assert th.equal(output, expected) and th.equal(denoiser.denoise(x, table[3], condition), expected)
    grads = th.autograd.grad(output.square().sum(), [x, *denoiser.parameters()], allow_unused=True, retain_graph=True)
    expected_grads = th.autograd.grad(expected.square().sum(), [x, *denoiser.parameters()], allow_unused=True)
    for grad, expected_grad in zip(grads, expected_grads, strict=True):
        assert (grad is None and expected_grad is None) or th.equal(grad, expected_grad)


def test_chain_runs_a_replaced_denoise():
    # A subclass's or an instance's own denoise is what a chain calls (the oracle denoisers of these tests are such).
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=5, net_arch=[16])
    calls = []
    denoiser.denoise = lambda x_t, time_part, condition: calls.append(len(x_t)) or th.zeros_like(x_t)
    ddpm_sample(denoiser, NoiseSchedule("vp", 5), th.zeros(4, 3))
    assert calls == [4] * 5


def test_q_sample():
    schedule = NoiseSchedule("cosine", 10)
    x0 = th.randn(6, 2)
    noise = th.randn(6, 2)
    t = th.tensor([0, 1, 3, 5, 8, 9])
    abar = th.as_tensor(schedule.alphas_cumprod[t.numpy()], dtype=th.float32).unsqueeze(-1)
    expected = abar.sqrt() * x0 + (1 - abar).sqrt() * noise
    th.testing.assert_close(schedule.q_sample(x0, t, noise), expected)


@pytest.mark.parametrize("prediction", PREDICTIONS)
@pytest.mark.parametrize("clip", SAMPLE_CLIPS)
@pytest.mark.parametrize("name", BETA_SCHEDULES)
@pytest.mark.parametrize("n_steps", [1, 5, 20])
def test_oracle_denoiser_samples_the_point_mass(clip, name, n_steps, prediction):
    schedule = NoiseSchedule(name, n_steps)
    target = np.array([0.3, -0.7])
    oracle = PointMassOracle(schedule, target, prediction)
    generator = th.Generator().manual_seed(0)
    samples = ddpm_sample(oracle, schedule, th.zeros(64, 1), generator=generator, clip=clip)
    assert samples.shape == (64, 2)
    np.testing.assert_allclose(samples.numpy(), np.broadcast_to(target, (64, 2)), atol=1e-4)


@pytest.mark.parametrize("prediction", PREDICTIONS)
@pytest.mark.parametrize("clip", SAMPLE_CLIPS)
@pytest.mark.parametrize("name", BETA_SCHEDULES)
@pytest.mark.parametrize("n_steps", [1, 5, 20])
def test_ddim_chain_maps_any_start_to_the_point_mass(clip, name, n_steps, prediction):
    schedule = NoiseSchedule(name, n_steps)
    target = np.array([0.3, -0.7])
    noise = th.zeros(n_steps + 1, 64, 2)
    noise[n_steps] = 3 * th.randn(64, 2, generator=th.Generator().manual_seed(0))
    oracle = PointMassOracle(schedule, target, prediction)
    samples = ddpm_sample(oracle, schedule, th.zeros(64, 1), noise=noise, clip=clip, ddim=True)
    np.testing.assert_allclose(samples.numpy(), np.broadcast_to(target, (64, 2)), atol=1e-4)


@pytest.mark.parametrize("n_steps", [1, 2, 10])
def test_strided_ddim_chain_maps_any_start_to_the_point_mass(n_steps):
    schedule = NoiseSchedule("geometric", 10)
    start = 3 * th.randn(1, 64, 2, generator=th.Generator().manual_seed(0))
    oracle = PointMassOracle(schedule, np.array([0.3, -0.7]))
    samples = ddpm_sample(oracle, schedule, th.zeros(64, 1), noise=start, ddim=True, ddim_steps=n_steps)
    np.testing.assert_allclose(samples.numpy(), np.broadcast_to([0.3, -0.7], (64, 2)), atol=1e-4)


def test_ddim_timesteps_run_from_the_coarsest_step_to_the_finest():
    schedule = NoiseSchedule("geometric", 10)
    assert schedule.ddim_timesteps() == list(range(9, -1, -1)) == schedule.ddim_timesteps(10) == schedule.ddim_timesteps(50)
    assert schedule.ddim_timesteps(1) == [9]
    assert schedule.ddim_timesteps(2) == [9, 0]
    assert schedule.ddim_timesteps(3) == [9, 4, 0]


def test_strided_ddim_chain_of_every_step_is_the_full_one():
    schedule = NoiseSchedule("geometric", 10)
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=10, net_arch=[16])
    features = th.randn(8, 3, generator=th.Generator().manual_seed(1))
    noise = th.randn(11, 8, 2, generator=th.Generator().manual_seed(2))
    with th.no_grad():
        full = ddpm_sample(denoiser, schedule, features, noise=noise, ddim=True)
        strided = ddpm_sample(denoiser, schedule, features, noise=noise[-1:], ddim=True, ddim_steps=10)
        short = ddpm_sample(denoiser, schedule, features, noise=noise, ddim=True, ddim_steps=2)
    assert th.equal(full, strided)
    assert not th.allclose(full, short)


def test_ddim_chain_uses_only_the_start():
    schedule = NoiseSchedule("vp", 5)
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=5, net_arch=[16])
    features = th.randn(8, 3, generator=th.Generator().manual_seed(1))
    noise = th.randn(6, 8, 2, generator=th.Generator().manual_seed(2))
    other = noise.clone()
    other[:5] = th.randn(5, 8, 2, generator=th.Generator().manual_seed(3))
    with th.no_grad():
        first = ddpm_sample(denoiser, schedule, features, noise=noise, ddim=True)
        second = ddpm_sample(denoiser, schedule, features, noise=other, ddim=True)
    th.testing.assert_close(first, second)


@pytest.mark.parametrize("prediction", PREDICTIONS)
@pytest.mark.parametrize("name", BETA_SCHEDULES)
def test_oracle_denoiser_has_zero_loss(name, prediction):
    schedule = NoiseSchedule(name, 5)
    target = np.array([0.3, -0.7])
    oracle = PointMassOracle(schedule, target, prediction)
    th.manual_seed(0)
    actions = th.as_tensor(target, dtype=th.float32).expand(256, 2)
    assert ddpm_loss(oracle, schedule, actions, th.zeros(256, 1)).item() < 1e-6


@pytest.mark.parametrize("clip", SAMPLE_CLIPS)
def test_samples_in_bounds(clip):
    th.manual_seed(0)
    schedule = NoiseSchedule("vp", 5)
    denoiser = Denoiser(action_dim=3, features_dim=4, n_steps=5, net_arch=[32, 32])
    with th.no_grad():
        for param in denoiser.parameters():
            param.mul_(10.0)  # a wild, untrained denoiser still gives actions in [-1, 1]
    with th.inference_mode():
        samples = ddpm_sample(denoiser, schedule, 10 * th.randn(128, 4), clip=clip)
    assert samples.shape == (128, 3)
    assert samples.min() >= -1.0 and samples.max() <= 1.0


@pytest.mark.parametrize("clip", SAMPLE_CLIPS)
def test_samples_seeded(clip):
    th.manual_seed(0)
    schedule = NoiseSchedule("vp", 5)
    denoiser = Denoiser(action_dim=3, features_dim=4, n_steps=5, net_arch=[32, 32])
    with th.no_grad():
        for param in denoiser.parameters():
            param.mul_(0.1)  # keeps the chain inside [-1, 1], where different noise gives different actions
    features = th.randn(128, 4)
    with th.inference_mode():
        first = ddpm_sample(denoiser, schedule, features, generator=th.Generator().manual_seed(3), clip=clip)
        second = ddpm_sample(denoiser, schedule, features, generator=th.Generator().manual_seed(3), clip=clip)
        other = ddpm_sample(denoiser, schedule, features, generator=th.Generator().manual_seed(4), clip=clip)
    assert th.equal(first, second)
    assert not th.allclose(first, other)


def test_given_noise_matches_generator():
    # The chain's noise is one (T + 1, batch, action_dim) draw: passing it is the same as passing the generator.
    th.manual_seed(0)
    schedule = NoiseSchedule("vp", 5)
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=5, net_arch=[16])
    features = th.randn(8, 3)
    noise = th.randn(6, 8, 2, generator=th.Generator().manual_seed(1))
    with th.inference_mode():
        from_noise = ddpm_sample(denoiser, schedule, features, noise=noise)
        from_generator = ddpm_sample(denoiser, schedule, features, generator=th.Generator().manual_seed(1))
    assert th.equal(from_noise, from_generator)


def test_sample_is_differentiable():
    th.manual_seed(0)
    schedule = NoiseSchedule("vp", 5)
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=5, net_arch=[16])
    with th.no_grad():
        for param in denoiser.parameters():
            param.mul_(0.1)
    ddpm_sample(denoiser, schedule, th.randn(8, 3), clip="x0").sum().backward()
    assert denoiser.input_layer.weight.grad is not None
    assert denoiser.input_layer.weight.grad.abs().sum() > 0


def test_unknown_clip():
    schedule = NoiseSchedule("vp", 5)
    denoiser = Denoiser(action_dim=2, features_dim=3, n_steps=5, net_arch=[16])
    with pytest.raises(ValueError, match="'x0', 'xt', 'none'"):
        ddpm_sample(denoiser, schedule, th.zeros(4, 3), clip="x_0")


def test_observation_noise_is_a_function_of_the_observation():
    rng = np.random.default_rng(0)
    observations = rng.normal(size=(6, 3)).astype(np.float32)
    noise = observation_noise(observations, seed=0, dim=2)
    assert noise.shape == (6, 2) and noise.dtype == np.float32
    # The same row gives the same noise alone, in another batch, in float64; another seed gives other noise.
    np.testing.assert_array_equal(observation_noise(observations[2:3], seed=0, dim=2), noise[2:3])
    np.testing.assert_array_equal(observation_noise(observations[::-1].astype(np.float64), seed=0, dim=2), noise[::-1])
    assert not np.any(observation_noise(observations, seed=1, dim=2) == noise)
    assert len(np.unique(noise)) == noise.size
    np.testing.assert_array_equal(observation_noise(np.array([[-0.0]]), 0, 1), observation_noise(np.array([[0.0]]), 0, 1))


def test_observation_noise_of_images_and_reordered_rows():
    # A row of 84x84x3 words (an image) hashes in a few vectorised passes; every pixel and the order of values count.
    images = np.random.default_rng(1).integers(0, 256, size=(4, 84, 84, 3)).astype(np.uint8)
    noise = observation_noise(images, seed=0, dim=2)
    np.testing.assert_array_equal(observation_noise(images[1:2], seed=0, dim=2), noise[1:2])
    changed = images.copy()
    changed[:, 83, 83, 2] ^= 1  # the last pixel of each image
    assert not np.any(observation_noise(changed, seed=0, dim=2) == noise)
    rows = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0], [2.0, 1.0, 3.0], [1.0, 3.0, 2.0]], dtype=np.float32)
    assert len(np.unique(observation_noise(rows, seed=0, dim=1))) == 4
    # Rows of odd and of one word, and no word at all, are rows too.
    assert observation_noise(np.zeros((3, 5)), 0, 1).shape == observation_noise(np.zeros((3, 0)), 0, 1).shape == (3, 1)


def test_observation_noise_is_standard_normal():
    observations = np.random.default_rng(0).normal(size=(20_000, 4))
    noise = observation_noise(observations, seed=0, dim=3).astype(np.float64)
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=0.03)
    np.testing.assert_allclose(noise.std(axis=0), 1.0, atol=0.02)
    # Kolmogorov-Smirnov against N(0, 1): at 60k values a real Gaussian stays well below 0.01.
    from scipy import stats

    assert stats.kstest(noise.ravel(), "norm").statistic < 0.01
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.03


@pytest.mark.parametrize("name", BETA_SCHEDULES)
def test_v_is_read_as_the_noise_it_stands_for(name):
    # v = sqrt(abar_t) eps - sqrt(1 - abar_t) a_0 (Salimans & Ho 2022) gives back eps from a_t, at one step or one per row.
    schedule = NoiseSchedule(name, 10)
    generator = th.Generator().manual_seed(0)
    actions, noise = th.rand(64, 2, generator=generator) * 2 - 1, th.randn(64, 2, generator=generator)
    t = th.randint(0, 10, (64,), generator=generator)
    noised = schedule.q_sample(actions, t, noise)
    signal, spread = schedule.sqrt_alphas_cumprod[t].unsqueeze(-1), schedule.sqrt_one_minus_alphas_cumprod[t].unsqueeze(-1)
    th.testing.assert_close(schedule.noise_from_output(signal * noise - spread * actions, noised, t, "v"), noise)
    rows = t == int(t[0])
    one_step = schedule.noise_from_output((signal * noise - spread * actions)[rows], noised[rows], int(t[0]), "v")
    th.testing.assert_close(one_step, noise[rows])
    assert schedule.noise_from_output(noise, noised, t, "epsilon") is noise


def test_an_unknown_prediction_is_refused_with_the_choices():
    with pytest.raises(ValueError, match=r"Unknown prediction 'x0'.*'epsilon', 'v'"):
        Denoiser(action_dim=1, features_dim=1, n_steps=5, net_arch=[4], prediction="x0")


class TwoPointOracle(PointMassOracle):
    """The exact noise estimate of two points ``-c`` and ``+c`` at weights ``w`` and ``1 - w``, from the posterior."""

    def __init__(self, schedule: NoiseSchedule, c: float, w: float):
        super().__init__(schedule, np.zeros(1))
        self.points = th.tensor([-c, c], dtype=th.float64)
        self.log_weights = th.log(th.tensor([w, 1 - w], dtype=th.float64))

    def denoise(self, x_t: th.Tensor, time_part: th.Tensor, condition: th.Tensor) -> th.Tensor:
        t = (time_part + condition).round().long().squeeze(-1)
        signal, spread = self.sqrt_abar[t].unsqueeze(-1), self.sqrt_one_minus_abar[t].unsqueeze(-1)
        x = x_t.double()
        posterior = th.softmax(self.log_weights - (x - signal * self.points) ** 2 / (2 * spread**2), dim=-1)
        x0 = (posterior * self.points).sum(-1, keepdim=True)
        return ((x - signal * x0) / spread).to(x_t.dtype)


def test_the_fitted_x0_variances_keep_the_masses_of_unequal_modes():
    # Two points at 1/3 and 2/3 with the exact noise estimate: the posterior's variance alone makes the first steps too
    # narrow (the 1/3 point gets 0.28 of the mass); widened by the estimate's error, fitted from data, 1/3 again.
    schedule = NoiseSchedule("geometric", 10)
    oracle = TwoPointOracle(schedule, c=1.0, w=1 / 3)
    generator = th.Generator().manual_seed(0)
    data = th.where(th.rand(100_000, 1, generator=generator) < 1 / 3, -1.0, 1.0)
    variances = x0_variances(oracle, schedule, data, th.zeros(len(data), 1), generator)
    assert variances.shape == (10, 1)
    assert variances[0, 0] < 1e-3 < 0.8 < variances[-1, 0] < 1  # known at the finest step, about 8/9 at the coarsest
    features = th.zeros(200_000, 1)
    narrow = ddpm_sample(oracle, schedule, features, generator=th.Generator().manual_seed(1))
    widened = ddpm_sample(oracle, schedule, features, generator=th.Generator().manual_seed(1), x0_variances=variances)
    assert (narrow < 0).double().mean().item() == pytest.approx(0.284, abs=0.01)
    assert (widened < 0).double().mean().item() == pytest.approx(1 / 3, abs=0.015)
    # zero variances are the posterior's; the DDIM chain ignores them
    zero = ddpm_sample(oracle, schedule, features[:64], generator=th.Generator().manual_seed(1), x0_variances=th.zeros(10, 1))
    th.testing.assert_close(zero, ddpm_sample(oracle, schedule, features[:64], generator=th.Generator().manual_seed(1)))
    start = th.randn(11, 64, 1, generator=th.Generator().manual_seed(2))
    th.testing.assert_close(
        ddpm_sample(oracle, schedule, features[:64], noise=start, ddim=True, x0_variances=variances),
        ddpm_sample(oracle, schedule, features[:64], noise=start, ddim=True),
    )


@pytest.mark.parametrize("bad", [[[0.1]] * 9, [[-0.1]] * 10, [[float("nan")]] * 10, "0.1", [["a"]] * 10, [[0.1, 0.2]] * 10])
def test_bad_x0_variances_are_refused_with_the_shape_they_need(bad):
    from gymnasium import spaces

    from sb3_difffp.diffusion.policies import DiffusionPolicy

    box = spaces.Box(-1, 1, (1,))
    with pytest.raises(ValueError, match=r"x0_variances must be None or 10 rows \(one per diffusion step\) of 1 finite"):
        DiffusionPolicy(box, box, lambda _: 1e-3, n_diffusion_steps=10, x0_variances=bad)
