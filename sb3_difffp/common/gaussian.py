"""A squashed Gaussian policy of SAC's actor shape, fitted by maximum likelihood: the control of a distilled average.

SAC's actor (Haarnoja et al. 2018, arXiv 1801.01290, Appendix C) is an MLP whose last hidden layer gives the mean and
the log standard deviation (clamped to [-20, 2]) of a diagonal Gaussian, its samples squashed by tanh into [-1, 1].
:class:`SquashedGaussianPolicy` is that actor alone, without critics, as an SB3 policy that a policy file rebuilds
(:mod:`~sb3_difffp.store.policy_files`): fictitious play fits it, as it fits a diffusion policy, to the actions of an
average strategy (:mod:`~sb3_difffp.fictitious_play.distillation`), to measure what the diffusion model adds. One
Gaussian has one mode in the squashed space's interior, so a mixture of sharp strategies is beyond it.
"""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

# SAC's bounds of the log standard deviation (stable_baselines3's sac/policies.py).
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class SquashedGaussianPolicy(BasePolicy):
    """
    SAC's actor as a policy: ``a = tanh(mu(s) + sigma(s) * xi)``, ``xi ~ N(0, I)``, in SB3's action scale [-1, 1].

    :param observation_space: a Box observation space
    :param action_space: a bounded Box action space
    :param lr_schedule: learning-rate schedule of :attr:`optimizer`
    :param net_arch: hidden layers of the MLP
    :param activation_fn: activation of the hidden layers
    :param optimizer_class: optimizer of the policy's parameters
    :param optimizer_kwargs: keyword arguments of the optimizer, besides the learning rate
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        super().__init__(
            observation_space,
            action_space,
            FlattenExtractor,
            None,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
        )
        self.net_arch = [256, 256] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self.features_extractor = self.make_features_extractor()
        features_dim = self.features_extractor.features_dim
        self.latent = nn.Sequential(*create_mlp(features_dim, -1, self.net_arch, activation_fn))
        latent_dim = self.net_arch[-1] if self.net_arch else features_dim
        action_dim = get_action_dim(action_space)
        self.mu = nn.Linear(latent_dim, action_dim)
        self.log_std = nn.Linear(latent_dim, action_dim)
        self.action_dist = SquashedDiagGaussianDistribution(action_dim)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(dict(net_arch=self.net_arch, activation_fn=self.activation_fn, lr_schedule=self._dummy_schedule))
        return data

    def distribution(self, obs: PyTorchObs) -> SquashedDiagGaussianDistribution:
        """The squashed Gaussian of each row's observation."""
        latent = self.latent(self.extract_features(obs, self.features_extractor))
        log_std = th.clamp(self.log_std(latent), LOG_STD_MIN, LOG_STD_MAX)
        return self.action_dist.proba_distribution(self.mu(latent), log_std)

    def loss(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """The negative log-likelihood of ``actions`` (in [-1, 1]), the mean over rows: maximum likelihood's loss."""
        return -self.distribution(obs).log_prob(actions).mean()

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.distribution(observation).get_actions(deterministic=deterministic)
