"""The diffusion actor: a DDPM over actions in [-1, 1] conditioned on the observation, with SB3's policy interface."""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_difffp.diffusion.ddpm import (
    DEFAULT_BETA_SCHEDULE,
    DEFAULT_DIFFUSION_STEPS,
    SAMPLE_CLIPS,
    NoiseSchedule,
    SampleClip,
    ddpm_loss,
    ddpm_sample,
)
from sb3_difffp.diffusion.denoiser import Denoiser, Prediction
from sb3_difffp.diffusion.observation_noise import observation_noise


def check_x0_variances(values: Any, n_steps: int, action_dim: int) -> list[list[float]] | None:
    """``x0_variances`` as a (T, action_dim) list of finite numbers >= 0, or None; anything else is refused."""
    if values is None:
        return None
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):  # not numbers: refused below with what is allowed
        array = np.empty(0)
    if array.shape != (n_steps, action_dim) or not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(
            f"x0_variances must be None or {n_steps} rows (one per diffusion step) of {action_dim} finite numbers >= 0, "
            f"got {values!r}."
        )
    return array.tolist()


class DiffusionActor(BasePolicy):
    """
    A diffusion policy: a DDPM over actions in [-1, 1] conditioned on the observation.

    Acting runs the reverse chain (:func:`~sb3_difffp.diffusion.ddpm.ddpm_sample`). With
    ``deterministic=True`` the action is the deterministic DDIM chain (no noise added on the way) started
    from noise that is a function of the observation (:func:`~sb3_difffp.diffusion.observation_noise.observation_noise`,
    keyed by ``deterministic_seed``). The same observation gives the same action at every call and in any
    batch, and the action is a sample of the policy: on a reward with two peaks it ends on one of them as often as
    the policy's samples do, where a chain started from zero, or an ancestral chain run without its noise, ends in
    the valley between them.

    :param observation_space: observation space
    :param action_space: action space (a bounded Box)
    :param net_arch: hidden layers of the denoiser
    :param features_extractor: network that extracts features from the observation
    :param features_dim: number of features
    :param n_diffusion_steps: number of diffusion steps T (the package's default, 10)
    :param beta_schedule: ``"geometric"`` (the package's default), ``"vp"``, ``"cosine"`` or ``"linear"``
    :param sample_clip: ``"x0"``, ``"xt"`` or ``"none"`` (see :func:`~sb3_difffp.diffusion.ddpm.ddpm_sample`)
    :param activation_fn: activation of the denoiser
    :param time_embedding_dim: size of the diffusion-step embedding
    :param deterministic_seed: key of the observation-seeded start of deterministic predictions
    :param normalize_images: whether to divide image observations by 255
    :param prediction: what the denoiser outputs, ``"epsilon"`` (the noise) or ``"v"`` (see
        :class:`~sb3_difffp.diffusion.denoiser.Denoiser`)
    :param x0_variances: None, or per step and action dimension the fitted error of the clean-action estimate, which
        widens the ancestral steps (see :func:`~sb3_difffp.diffusion.ddpm.ddpm_sample`)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        n_diffusion_steps: int = DEFAULT_DIFFUSION_STEPS,
        beta_schedule: str = DEFAULT_BETA_SCHEDULE,
        sample_clip: SampleClip = "x0",
        activation_fn: type[nn.Module] = nn.ReLU,
        time_embedding_dim: int = 16,
        deterministic_seed: int = 0,
        normalize_images: bool = True,
        prediction: Prediction = "epsilon",
        x0_variances: list[list[float]] | None = None,
    ):
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        if sample_clip not in SAMPLE_CLIPS:
            raise ValueError(f"Unknown sample_clip {sample_clip!r}: choose one of {', '.join(map(repr, SAMPLE_CLIPS))}.")
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.n_diffusion_steps = n_diffusion_steps
        self.beta_schedule = beta_schedule
        self.sample_clip = sample_clip
        self.activation_fn = activation_fn
        self.time_embedding_dim = time_embedding_dim
        self.deterministic_seed = deterministic_seed
        self.schedule = NoiseSchedule(beta_schedule, n_diffusion_steps)
        self.prediction = prediction
        self.x0_variances = x0_variances
        self.denoiser = Denoiser(
            get_action_dim(self.action_space), features_dim, n_diffusion_steps, net_arch, activation_fn, time_embedding_dim,
            prediction,
        )  # fmt: skip

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                n_diffusion_steps=self.n_diffusion_steps,
                beta_schedule=self.beta_schedule,
                sample_clip=self.sample_clip,
                activation_fn=self.activation_fn,
                time_embedding_dim=self.time_embedding_dim,
                deterministic_seed=self.deterministic_seed,
                prediction=self.prediction,
                x0_variances=self.x0_variances,
                features_extractor=self.features_extractor,
            )
        )
        return data

    @property
    def x0_variances(self) -> list[list[float]] | None:
        """The fitted error of the clean-action estimate per step and action dimension (None: not widened)."""
        return self._x0_variances_list

    @x0_variances.setter
    def x0_variances(self, values: Any) -> None:
        checked = check_x0_variances(values, self.n_diffusion_steps, get_action_dim(self.action_space))
        self._x0_variances_list = checked
        # As a tensor once: the chain runs at every action, and a conversion per call costs as much as a step.
        self._x0_variances = None if checked is None else th.as_tensor(checked, dtype=th.float32)

    def sample(
        self, obs: PyTorchObs, noise: th.Tensor | None = None, ddim: bool = False, ddim_steps: int | None = None
    ) -> th.Tensor:
        """
        Actions in [-1, 1] from the reverse chain (the DDIM chain with ``ddim``, of ``ddim_steps`` denoiser passes if
        given); differentiable when grad mode is on.
        """
        features = self.extract_features(obs, self.features_extractor)
        variances = None if self._x0_variances is None else self._x0_variances.to(features.device)
        return ddpm_sample(
            self.denoiser, self.schedule, features, noise=noise, clip=self.sample_clip, ddim=ddim, ddim_steps=ddim_steps,
            x0_variances=variances,
        )  # fmt: skip

    def deterministic_noise(self, obs: PyTorchObs, candidates: int = 1) -> th.Tensor:
        """
        The chain's noise of a deterministic action, shape (T + 1, batch * candidates, action_dim): the start ``a_T`` is
        :func:`~sb3_difffp.diffusion.observation_noise.observation_noise` of each row's observation, every later step's
        noise is 0.
        With several ``candidates`` each row gets that many starts in a row (the first the one of ``candidates=1``).
        A Dict observation is hashed as the row of all its keys' arrays in sorted key order, an image as its pixels
        (before ``normalize_images``): both as float32 values, as a Box observation is.
        """
        if isinstance(obs, dict):
            # Every key's array, in sorted key order (fixed whatever order the dict was built in), as one row.
            rows = th.cat([obs[key].reshape(len(obs[key]), -1).to(th.float32) for key in sorted(obs)], dim=1)
        else:
            rows = obs
        action_dim = self.denoiser.action_dim
        start = observation_noise(rows.detach().cpu().numpy(), self.deterministic_seed, candidates * action_dim)
        start = start.reshape(len(start) * candidates, action_dim)
        noise = th.zeros((self.n_diffusion_steps + 1, *start.shape), device=self.device)
        noise[self.n_diffusion_steps] = th.as_tensor(start, device=self.device)
        return noise

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        if not deterministic:
            return self.sample(obs)
        return self.sample(obs, noise=self.deterministic_noise(obs), ddim=True)

    def loss(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """The DDPM loss of ``actions`` (in [-1, 1]) given the observations (Ho et al. Eq. 14)."""
        features = self.extract_features(obs, self.features_extractor)
        return ddpm_loss(self.denoiser, self.schedule, actions, features)

    def noise_prediction(self, obs: PyTorchObs, noisy_actions: th.Tensor, t: th.Tensor) -> th.Tensor:
        """``eps_theta(a_t, t, s)`` of noised actions ``a_t`` at 0-based steps ``t`` (one per row), whatever the net gives."""
        features = self.extract_features(obs, self.features_extractor)
        output = self.denoiser(noisy_actions, t, features)
        return self.schedule.noise_from_output(output, noisy_actions, t, self.prediction)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        # inference_mode skips autograd's version counters as well as the graph: the chain is T passes per action.
        with th.inference_mode():
            return self(observation, deterministic=deterministic)
