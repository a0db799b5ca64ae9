"""Twin (or n) Q networks evaluated as one module: their weights stacked, every layer one batched product.

DiffusionQL and QSM run their critics on the same batch several times per gradient step (the critic update, the
target, and DiffusionQL's action refinement). Separate networks cost one call per layer and per network; stacked,
each layer is one ``torch.baddbmm`` over all of them, which saves that per-call overhead on these small networks
(benchmarks/studies/1_learners.md, "Speed again"). The module keeps SB3's ``ContinuousCritic`` interface (``forward`` gives one
Q-value tensor per network, ``q1_forward`` the first), so tools written for SAC and TD3 critics still work.
"""

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from torch import nn

from sb3_difffp.diffusion.layers import sequential_function


class StackedLinear(nn.Module):
    """
    ``n`` linear layers of one shape applied to ``n`` inputs at once: ``y_j = x_j W_j^T + b_j`` (the stacked critics'
    layers, and the hidden layers of :class:`~sb3_difffp.diffusion.stacking.StackedDenoiser`).

    The weights keep ``nn.Linear``'s layout per network (``weight[j]`` is network j's ``(out, in)`` matrix).

    :param layers: the networks' layers, whose weights (copied) start the stacked ones
    """

    def __init__(self, layers: list[nn.Linear]):
        super().__init__()
        self.in_features, self.out_features = layers[0].in_features, layers[0].out_features
        self.weight = nn.Parameter(th.stack([layer.weight.detach() for layer in layers]))
        self.bias = nn.Parameter(th.stack([layer.bias.detach() for layer in layers]).unsqueeze(1))

    def forward(self, x: th.Tensor) -> th.Tensor:
        """``x`` of shape (n, batch, in), or (batch, in) for the same input to every network -> (n, batch, out)."""
        if x.dim() == 2:
            x = x.expand(len(self.weight), *x.shape)
        return th.baddbmm(self.bias, x, self.weight.transpose(1, 2))


class StackedCritic(BaseModel):
    """
    ``n_critics`` Q networks ``Q_j(s, a)`` on ``[features(s), a]``, evaluated together (:class:`StackedLinear`).

    Each network starts from the weights SB3's ``ContinuousCritic`` would draw for it (the same layers, drawn in the
    same order), so that a seed gives the critics it gave before they were stacked.

    :param observation_space: observation space
    :param action_space: action space
    :param net_arch: hidden layers of each network
    :param features_extractor: network that extracts features from the observation
    :param features_dim: number of features
    :param activation_fn: activation of the hidden layers
    :param normalize_images: whether to divide image observations by 255
    :param n_critics: number of Q networks
    :param share_features_extractor: whether the features extractor is the actor's (it then learns from the actor's
        loss only, and the critics compute their features without gradient, as in SB3)
    """

    features_extractor: BaseFeaturesExtractor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.share_features_extractor = share_features_extractor
        self.n_critics = n_critics
        input_dim = features_dim + get_action_dim(self.action_space)
        networks = [create_mlp(input_dim, 1, net_arch, activation_fn) for _ in range(n_critics)]
        self.q_net = nn.Sequential(
            *(
                StackedLinear([network[i] for network in networks]) if isinstance(module, nn.Linear) else module
                for i, module in enumerate(networks[0])
            )
        )

    def stacked_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Every network's ``Q_j(s, a)``, shape (n_critics, batch, 1)."""
        with th.set_grad_enabled(not self.share_features_extractor and th.is_grad_enabled()):
            features = self.extract_features(obs, self.features_extractor)
        return self._q_values(th.cat([features, actions], dim=1))

    def _q_values(self, inputs: th.Tensor) -> th.Tensor:
        # The layers as functions: the same numbers as calling q_net, without a module call per layer (several critic
        # passes an update, each of a few small layers).
        return sequential_function(self.q_net)(inputs)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """One (batch, 1) tensor per network, as SB3's ``ContinuousCritic`` returns them."""
        return tuple(self.stacked_forward(obs, actions).unbind(0))

    def min_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``min_j Q_j(s, a)``, shape (batch, 1): the clipped double-Q estimate (Fujimoto et al. 2018, Eq. 10)."""
        return self.stacked_forward(obs, actions).min(dim=0).values

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """The first network's ``Q_1(s, a)``, taken from the one stacked pass of all networks."""
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return self._q_values(th.cat([features, actions], dim=1))[0]
