"""The diffusion pieces shared by every diffusion policy of the package.

A DDPM (Ho et al. 2020, arXiv 2006.11239) over actions in SB3's normalised action scale [-1, 1],
conditioned on the observation's features:

- :func:`make_beta_schedule`: the noise schedules ("vp", "cosine", "linear"), each reaching
  ``abar_T`` close to 0 for any number of steps T, so that the reverse chain may start from N(0, I);
- :class:`NoiseSchedule`: the schedule's constants, the forward process ``q(a_t | a_0)`` and the
  DDPM loss;
- :func:`ddpm_sample`: the reverse chain, the one sampler of the package (DiffusionQL, QSM, opponent inference), of
  a :class:`~sb3_difffp.diffusion.denoiser.Denoiser` ``eps_theta(a_t, t, s)``;
- :func:`x0_variances` and :func:`ddpm_loss`: the clean-action estimate's error and the training loss.

Several denoisers stacked into one chain (``StackedDenoiser``) are in :mod:`~sb3_difffp.diffusion.stacking`.

Speed: the chain runs the denoiser T times per action and per target action, so it computes the first layer's
observation and time parts once per chain and looks the weights up once (see :mod:`~sb3_difffp.diffusion.denoiser`).
"""

import math
from typing import Any, Literal

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_difffp.common.validation import is_int
from sb3_difffp.diffusion.denoiser import Denoiser, Prediction

BETA_SCHEDULES = ("vp", "cosine", "linear", "geometric")
SAMPLE_CLIPS = ("x0", "xt", "none")
SampleClip = Literal["x0", "xt", "none"]

# Diffusion-QL's variance-preserving SDE: beta(t) from VP_BETA_MIN to VP_BETA_MAX, so abar_T = exp(-(b_min + b_max) / 2).
VP_BETA_MIN, VP_BETA_MAX = 0.1, 10.0
# The geometric schedule's finest noise level (on actions in [-1, 1]) and its coarsest, vp's sqrt(1 - abar_T).
GEOMETRIC_SIGMA_MIN = 0.05
GEOMETRIC_SIGMA_MAX = math.sqrt(1.0 - math.exp(-(VP_BETA_MIN + VP_BETA_MAX) / 2))

# Largest single-step beta: keeps every posterior coefficient finite while letting short schedules reach abar_T ~ 0.
MAX_BETA = 0.999
MAX_DIFFUSION_STEPS = 1_000
DEFAULT_DIFFUSION_STEPS = 10
DEFAULT_BETA_SCHEDULE = "geometric"
"""The noise schedule a diffusion policy of the package has unless told otherwise (DiffusionQL, the distilled average, a
policy built on its own): 10 steps, the geometric schedule, whose finest level (0.05) is narrower than a sharp mode.
QSM keeps the vp schedule of its official code (:class:`~sb3_difffp.qsm.QSM`)."""
"""The most diffusion steps a schedule has (DDPM's own T; DIPO uses 100): each step is a denoiser pass per action, and
the schedule's arrays and a policy file's chain are sized by it."""


def make_beta_schedule(name: str, n_steps: int, sigma_min: float = GEOMETRIC_SIGMA_MIN) -> np.ndarray:
    """
    The variances ``beta_1..beta_T`` of the forward process, in float64.

    - ``"vp"``: the discretised variance-preserving SDE of Diffusion-QL (arXiv 2208.06193), with
      ``b_min = 0.1`` and ``b_max = 10``: ``alpha_t = exp(-b_min / T - (b_max - b_min) (2t - 1) / (2 T^2))``,
      so ``abar_T = exp(-(b_min + b_max) / 2) ~ 0.0064`` whatever T.
    - ``"cosine"``: Nichol & Dhariwal (arXiv 2102.09672), ``s = 0.008``, as in DIPO; ``abar_T ~ 0`` by construction.
    - ``"linear"``: DDPM's 1e-4 .. 0.02, scaled by ``1000 / T`` (Nichol & Dhariwal §3.2). Unscaled, T = 5 gives
      ``abar_5 = 0.95``: the chain would start far from N(0, I).
    - ``"geometric"``: the noise levels ``sigma_t = sqrt(1 - abar_t)`` spaced geometrically from 0.05 to vp's
      ``sigma_T`` (``abar_T ~ 0.0064``), so every reverse step shrinks the noise by the same factor (1.39 at
      T = 10), in the spirit of the log-spaced noise levels of Karras et al. (arXiv 2206.00364). The last step
      of a chain returns ``E[a_0 | a_1]``, which averages the modes that lie within about ``sigma_1`` of each
      other; vp's ``sigma_1`` is 0.24 at T = 10 (0.44 at T = 5), wider than a sharp mode, and this schedule's
      is 0.05.

    Every beta is clipped to at most 0.999.

    :param name: one of ``"vp"``, ``"cosine"``, ``"linear"``, ``"geometric"``
    :param n_steps: the number of diffusion steps T (at least 1)
    :param sigma_min: the geometric schedule's finest noise level ``sigma_1``, in (0, ``sigma_T``) (unused by the others)
    :return: array of shape (T,)
    """
    if not is_int(n_steps, 1) or n_steps > MAX_DIFFUSION_STEPS:
        raise ValueError(f"n_diffusion_steps must be an integer >= 1 and <= {MAX_DIFFUSION_STEPS}, got {n_steps!r}.")
    t_count = int(n_steps)
    if name == "vp":
        b_min, b_max = VP_BETA_MIN, VP_BETA_MAX
        t = np.arange(1, t_count + 1, dtype=np.float64)
        alphas = np.exp(-b_min / t_count - 0.5 * (b_max - b_min) * (2 * t - 1) / t_count**2)
        betas = 1.0 - alphas
    elif name == "cosine":
        s = 0.008
        steps = np.linspace(0, t_count, t_count + 1, dtype=np.float64)
        alphas_cumprod = np.cos((steps / t_count + s) / (1 + s) * math.pi * 0.5) ** 2
        alphas_cumprod = alphas_cumprod / alphas_cumprod[0]
        betas = 1.0 - alphas_cumprod[1:] / alphas_cumprod[:-1]
    elif name == "linear":
        scale = 1000.0 / t_count
        # With T = 1 the single step takes the schedule's end value, so abar_1 is small too.
        betas = np.linspace(scale * 1e-4, scale * 0.02, t_count, dtype=np.float64) if t_count > 1 else np.array([scale * 0.02])
    elif name == "geometric":
        if not 0.0 < sigma_min < GEOMETRIC_SIGMA_MAX:
            raise ValueError(f"sigma_min must be in (0, {GEOMETRIC_SIGMA_MAX:.4f}) (vp's coarsest level), got {sigma_min!r}.")
        # With T = 1 the single step goes to the coarsest level, as the other schedules' single step does.
        sigmas = np.geomspace(sigma_min, GEOMETRIC_SIGMA_MAX, t_count) if t_count > 1 else np.array([GEOMETRIC_SIGMA_MAX])
        alphas_cumprod = 1.0 - sigmas**2
        betas = 1.0 - alphas_cumprod / np.concatenate([[1.0], alphas_cumprod[:-1]])
    else:
        raise ValueError(f"Unknown beta_schedule {name!r}: choose one of {', '.join(map(repr, BETA_SCHEDULES))}.")
    return np.clip(betas, 1e-8, MAX_BETA)


def check_diffusion_arguments(n_diffusion_steps: Any, beta_schedule: Any) -> None:
    """Refuse an unknown noise schedule or a number of diffusion steps below 1, before any environment is built."""
    if beta_schedule not in BETA_SCHEDULES:
        raise ValueError(f"Unknown beta_schedule {beta_schedule!r}: choose one of {', '.join(map(repr, BETA_SCHEDULES))}.")
    make_beta_schedule(beta_schedule, n_diffusion_steps)  # raises on n_diffusion_steps < 1 or a non-integer


class NoiseSchedule(nn.Module):
    """
    The constants of a DDPM with T steps, the forward process and the training loss.

    Tensors that enter batched arithmetic are buffers (they follow ``.to(device)``); the per-step
    coefficients of the reverse chain are also kept as Python floats, because the chain indexes
    one step at a time and a float multiplies a tensor without a device round trip.

    :param beta_schedule: ``"vp"``, ``"cosine"``, ``"linear"`` or ``"geometric"`` (see :func:`make_beta_schedule`)
    :param n_steps: the number of diffusion steps T
    :param sigma_min: the geometric schedule's finest noise level (:func:`make_beta_schedule`)
    """

    sqrt_alphas_cumprod: th.Tensor
    sqrt_one_minus_alphas_cumprod: th.Tensor

    def __init__(self, beta_schedule: str, n_steps: int, sigma_min: float = GEOMETRIC_SIGMA_MIN):
        super().__init__()
        betas = make_beta_schedule(beta_schedule, n_steps, sigma_min)
        self.beta_schedule = beta_schedule
        self.n_steps = len(betas)
        alphas = 1.0 - betas
        alphas_cumprod = np.cumprod(alphas)
        alphas_cumprod_prev = np.append(1.0, alphas_cumprod[:-1])
        self.betas = betas
        self.alphas_cumprod = alphas_cumprod

        self.register_buffer("sqrt_alphas_cumprod", th.as_tensor(np.sqrt(alphas_cumprod), dtype=th.float32), persistent=False)
        self.register_buffer(
            "sqrt_one_minus_alphas_cumprod", th.as_tensor(np.sqrt(1.0 - alphas_cumprod), dtype=th.float32), persistent=False
        )
        # Reverse chain (Ho et al. Eq. 7 and 15): x0 = a_t / sqrt(abar_t) - sqrt(1 / abar_t - 1) eps,
        # posterior mean = c0 x0 + ct a_t, posterior variance beta_t (1 - abar_{t-1}) / (1 - abar_t).
        self.recip_sqrt_abar = np.sqrt(1.0 / alphas_cumprod).tolist()
        self.sqrt_recipm1_abar = np.sqrt(1.0 / alphas_cumprod - 1.0).tolist()
        self.posterior_coef_x0 = (betas * np.sqrt(alphas_cumprod_prev) / (1.0 - alphas_cumprod)).tolist()
        self.posterior_coef_xt = ((1.0 - alphas_cumprod_prev) * np.sqrt(alphas) / (1.0 - alphas_cumprod)).tolist()
        # Same mean in the noise form (Ho et al. Eq. 11), used when x0 is not clipped.
        self.eps_coef = (betas / np.sqrt(1.0 - alphas_cumprod)).tolist()
        self.recip_sqrt_alpha = (1.0 / np.sqrt(alphas)).tolist()
        # DDIM's deterministic step (Song et al. Eq. 12, eta = 0), from step t to any earlier step of the chain.
        self.sqrt_alphas_cumprod_list = np.sqrt(alphas_cumprod).tolist()
        self.sqrt_one_minus_alphas_cumprod_list = np.sqrt(1.0 - alphas_cumprod).tolist()
        posterior_variance = betas * (1.0 - alphas_cumprod_prev) / (1.0 - alphas_cumprod)
        self.posterior_std = np.sqrt(posterior_variance).tolist()
        # The widened steps' variance beta~_t + c0_t^2 x0_variances[t] (ddpm_sample), as (T, 1) columns.
        columns = {"posterior_variance": posterior_variance, "posterior_coef_x0_squared": np.square(self.posterior_coef_x0)}
        for name, values in columns.items():
            self.register_buffer(name, th.as_tensor(values, dtype=th.float32).unsqueeze(-1), persistent=False)

    def q_sample(self, x0: th.Tensor, t: th.Tensor, noise: th.Tensor) -> th.Tensor:
        """Forward process: ``a_t = sqrt(abar_t) a_0 + sqrt(1 - abar_t) eps`` (Ho et al. Eq. 4), ``t`` 0-based."""
        return self.sqrt_alphas_cumprod[t].unsqueeze(-1) * x0 + self.sqrt_one_minus_alphas_cumprod[t].unsqueeze(-1) * noise

    def ddim_timesteps(self, n_steps: int | None = None) -> list[int]:
        """
        The 0-based steps a DDIM chain of ``n_steps`` denoiser passes visits, from the coarsest (T - 1) to the finest
        (0), spread evenly over the chain (Song et al. 2020 §4.2: DDIM may skip steps of the chain it was trained
        on). None: every step.
        """
        if n_steps is None or n_steps >= self.n_steps:
            return list(reversed(range(self.n_steps)))
        return sorted({round(t) for t in np.linspace(self.n_steps - 1, 0, n_steps)}, reverse=True)

    def clean_action(self, x_t: th.Tensor, eps: th.Tensor, t: int) -> th.Tensor:
        """The clean action a noise estimate implies at step ``t``: ``x0 = a_t / sqrt(abar_t) - sqrt(1 / abar_t - 1) eps``."""
        return self.recip_sqrt_abar[t] * x_t - self.sqrt_recipm1_abar[t] * eps

    def noise_from_output(self, output: th.Tensor, x_t: th.Tensor, t: "int | th.Tensor", prediction: Prediction) -> th.Tensor:
        """The noise estimate a denoiser's output stands for: itself (``"epsilon"``), or from ``v`` (Salimans & Ho 2022,
        arXiv 2202.00512, §4) ``eps = sqrt(abar_t) v + sqrt(1 - abar_t) a_t``; ``t`` one 0-based step or one per row."""
        if prediction == "epsilon":
            return output
        if isinstance(t, int):
            return self.sqrt_alphas_cumprod_list[t] * output + self.sqrt_one_minus_alphas_cumprod_list[t] * x_t
        return self.sqrt_alphas_cumprod[t].unsqueeze(-1) * output + self.sqrt_one_minus_alphas_cumprod[t].unsqueeze(-1) * x_t

    def sample_timesteps(self, batch_size: int, device: th.device) -> th.Tensor:
        """Uniform step indices in ``{0, ..., T - 1}``, one per row."""
        return th.randint(0, self.n_steps, (batch_size,), device=device)


def ddpm_sample(
    denoiser: Denoiser,
    schedule: NoiseSchedule,
    features: th.Tensor,
    noise: th.Tensor | None = None,
    generator: th.Generator | None = None,
    clip: SampleClip = "x0",
    ddim: bool = False,
    ddim_steps: int | None = None,
    x0_variances: th.Tensor | None = None,
) -> th.Tensor:
    """
    Ancestral sampling of the reverse chain (Ho et al. Algorithm 2) from ``a_T ~ N(0, I)``, or with ``ddim=True``
    the deterministic DDIM chain (Song et al. 2020, arXiv 2010.02502, Eq. 12 with eta = 0):
    ``a_{s} = sqrt(abar_{s}) x0 + sqrt(1 - abar_{s}) eps`` from step t to the chain's next step s (t - 1, or fewer
    steps with ``ddim_steps``), which maps its start to a sample without adding noise on the way (an ancestral chain
    run without its noise drifts to the mean of the modes instead).

    Gradients flow through the chain when grad mode is on (Diffusion-QL's Q-loss needs them);
    callers that only act wrap the call in ``th.inference_mode()``.

    :param denoiser: the noise predictor
    :param schedule: the noise schedule (with the same T as the denoiser)
    :param features: observation features, shape (batch, features_dim)
    :param noise: optional Gaussian noise of shape (T + 1, batch, action_dim): row T starts the chain and
        row t (t >= 1) perturbs step t. Drawn here (from ``generator``) when not given.
    :param generator: torch generator for the noise (the global RNG if None)
    :param clip: ``"x0"`` clamps the predicted clean action to [-1, 1] at each step (Diffusion-QL, DIPO);
        ``"xt"`` clamps the iterate itself (QSM); ``"none"`` clamps only the final action.
    :param ddim: the deterministic DDIM chain: only row T of ``noise`` is used
    :param ddim_steps: with ``ddim``, the number of denoiser passes (:meth:`NoiseSchedule.ddim_timesteps`); None: T
    :param x0_variances: optional (T, action_dim): the clean-action estimate's mean squared error per step
        (:func:`x0_variances`); each ancestral step's variance is then ``beta~_t + c0_t^2 x0_variances[t]`` (Bao et al.
        2022, Analytic-DPM), where ``beta~_t`` alone assumes the clean action known and makes the first steps too narrow
        (two points at 1/3 and 2/3, exact noise estimate: 0.28 of the mass on the first, 0.34 with it). DDIM ignores it.
    :return: actions in [-1, 1], shape (batch, action_dim)
    """
    if clip not in SAMPLE_CLIPS:
        raise ValueError(f"Unknown sample clip {clip!r}: choose one of {', '.join(map(repr, SAMPLE_CLIPS))}.")
    n_steps = schedule.n_steps
    batch_size = features.shape[0]
    if noise is None:
        # One draw for the whole chain: T calls to randn would cost more than the small tensors they fill. A DDIM chain
        # uses only its start (the row of step T) but draws the same: a seed's stream of random numbers is then the same
        # whatever chain a caller runs, and chains of other lengths are compared on the same draws.
        noise = th.randn(
            (n_steps + 1, batch_size, denoiser.action_dim), device=features.device, dtype=features.dtype, generator=generator
        )
    condition = denoiser.condition(features)
    # One unbind for the T rows of each table, where indexing would be a call per step.
    time_parts = denoiser.time_table().unbind(0)
    denoise = denoiser.denoise_function()
    if x0_variances is None or ddim:
        step_std: list[float] | tuple[th.Tensor, ...] = schedule.posterior_std
    else:
        widened = th.addcmul(schedule.posterior_variance, schedule.posterior_coef_x0_squared, x0_variances)
        step_std = widened.sqrt_().unbind(0)
    noise_rows = noise.unbind(0)
    x = noise_rows[-1]
    timesteps = schedule.ddim_timesteps(ddim_steps) if ddim else list(reversed(range(n_steps)))
    for t, s in zip(timesteps, [*timesteps[1:], None]):
        eps = schedule.noise_from_output(denoise(x, time_parts[t], condition), x, t, denoiser.prediction)
        if ddim:
            x0 = schedule.clean_action(x, eps, t)
            if clip == "x0":
                x0 = x0.clamp(-1.0, 1.0)
                # The noise that the clamped x0 implies, so that the step stays on the line from x0 through a_t.
                eps = (x - schedule.sqrt_alphas_cumprod_list[t] * x0) / schedule.sqrt_one_minus_alphas_cumprod_list[t]
            if s is None:
                x = x0
            else:
                x = schedule.sqrt_alphas_cumprod_list[s] * x0 + schedule.sqrt_one_minus_alphas_cumprod_list[s] * eps
            if clip == "xt":
                x = x.clamp(-1.0, 1.0)
            continue
        if clip == "x0":
            x0 = schedule.clean_action(x, eps, t).clamp(-1.0, 1.0)
            mean = schedule.posterior_coef_x0[t] * x0 + schedule.posterior_coef_xt[t] * x
        else:
            mean = schedule.recip_sqrt_alpha[t] * (x - schedule.eps_coef[t] * eps)
        x = mean + step_std[t] * noise_rows[t] if t > 0 else mean
        if clip == "xt":
            x = x.clamp(-1.0, 1.0)
    return x.clamp(-1.0, 1.0)


def x0_variances(
    denoiser: Denoiser, schedule: NoiseSchedule, actions: th.Tensor, features: th.Tensor, generator: th.Generator
) -> th.Tensor:
    """
    The ``x0_variances`` of :func:`ddpm_sample`, shape (T, action_dim), estimated from data as Analytic-DPM's (Bao et al.
    2022): the mean squared error of the clean-action estimate (clamped as the chain clamps it) at every step and action
    dimension, over the given (action, observation) pairs noised by the forward process.
    """
    rows = []
    with th.no_grad():
        condition = denoiser.condition(features)
        time_parts = denoiser.time_table().unbind(0)
        denoise = denoiser.denoise_function()
        for t in range(schedule.n_steps):
            noise = th.randn(actions.shape, generator=generator, dtype=actions.dtype, device=actions.device)
            noised = schedule.sqrt_alphas_cumprod_list[t] * actions + schedule.sqrt_one_minus_alphas_cumprod_list[t] * noise
            output = denoise(noised, time_parts[t], condition)
            eps = schedule.noise_from_output(output, noised, t, denoiser.prediction)
            x0 = schedule.clean_action(noised, eps, t).clamp(-1.0, 1.0)
            rows.append(((x0 - actions) ** 2).mean(dim=0))
    return th.stack(rows)


def ddpm_loss(
    denoiser: Denoiser,
    schedule: NoiseSchedule,
    actions: th.Tensor,
    features: th.Tensor,
) -> th.Tensor:
    """
    The DDPM loss ``E || eps - eps_theta(sqrt(abar_t) a + sqrt(1 - abar_t) eps, t, s) ||^2`` (Ho et al. Eq. 14),
    with t uniform over the steps, averaged over the batch and the action dimensions. A ``"v"`` denoiser regresses
    ``v = sqrt(abar_t) eps - sqrt(1 - abar_t) a`` instead: in terms of the noise estimate, the same loss weighted by
    ``1 / abar_t``, with the skip ``sqrt(1 - abar_t) a_t`` built into the estimate. At the coarsest step, where
    ``a_0`` is read from ``eps`` with its error multiplied by ``sqrt(1 / abar_T - 1)`` (12.5 for the default
    schedules), the network then predicts ``a_0`` directly, and the masses of the modes follow the data.
    """
    t = schedule.sample_timesteps(actions.shape[0], actions.device)
    noise = th.randn_like(actions)
    output = denoiser(schedule.q_sample(actions, t, noise), t, features)
    if denoiser.prediction == "v":
        signal, spread = schedule.sqrt_alphas_cumprod[t].unsqueeze(-1), schedule.sqrt_one_minus_alphas_cumprod[t].unsqueeze(-1)
        return F.mse_loss(output, signal * noise - spread * actions)
    return F.mse_loss(output, noise)
