"""The noise predictor of every diffusion policy of the package, ``eps_theta(a_t, t, s)`` (or ``v_theta``).

- :class:`SinusoidalTimeEmbedding`: the embedding of the diffusion step;
- :class:`Denoiser`: the network;
- :func:`bound_denoise`: one denoising pass with the weights bound, shared with the stacked denoisers of
  :mod:`~sb3_difffp.diffusion.stacking`.

Speed: the chain (:func:`~sb3_difffp.diffusion.ddpm.ddpm_sample`) runs the denoiser T times per action and per target
action, so the first layer is split: its observation and time parts do not depend on ``a_t`` and are computed once per
chain (the time part for the T steps only); each denoising step adds only the small ``W_a a_t`` term before the hidden
layers. The chain also looks the weights up once and calls the layers as functions (:meth:`Denoiser.denoise_function`,
:func:`~sb3_difffp.diffusion.layers.sequential_function`): at one row and 2 x 64 layers module calls cost more than the
products, and a chain takes about 0.6x the time it took through them, with the same numbers to the bit.
"""

import itertools
import math
from collections.abc import Callable
from typing import Literal

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_difffp.diffusion.layers import sequential_function

PREDICTIONS = ("epsilon", "v")
Prediction = Literal["epsilon", "v"]


def bound_denoise(
    action_part: Callable[[th.Tensor], th.Tensor], body: Callable[[th.Tensor], th.Tensor]
) -> Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]:
    """
    A denoising pass from the first layer's precomputed parts, ``body(action_part(a_t) + time_part + condition)``,
    with the weights already bound (``action_part`` the first layer's ``W_a a_t``; ``body`` the hidden layers, from
    :func:`~sb3_difffp.diffusion.layers.sequential_function`): :class:`Denoiser`'s and the stacked denoisers' pass.
    """

    def denoise(x_t: th.Tensor, time_part: th.Tensor, condition: th.Tensor) -> th.Tensor:
        return body(action_part(x_t) + time_part + condition)

    return denoise


class SinusoidalTimeEmbedding(nn.Module):
    """Transformer-style sinusoidal embedding of the (0-based) diffusion step, as in DDPM and Diffusion-QL."""

    def __init__(self, dim: int):
        super().__init__()
        if dim < 2 or dim % 2:
            raise ValueError(f"time_embedding_dim must be an even integer >= 2, got {dim!r}.")
        self.dim = dim

    def forward(self, t: th.Tensor) -> th.Tensor:
        half = self.dim // 2
        freqs = th.exp(-math.log(10000.0) * th.arange(half, device=t.device, dtype=th.float32) / max(half - 1, 1))
        angles = t.float().unsqueeze(-1) * freqs
        return th.cat([angles.sin(), angles.cos()], dim=-1)


class Denoiser(nn.Module):
    """
    The noise predictor ``eps_theta(a_t, t, s)`` of Diffusion-QL and DIPO: a small MLP embeds the
    sinusoidal step embedding, which is concatenated with ``a_t`` and the observation features and
    passed through an MLP that outputs a noise estimate of the action's shape.

    The first layer acts on ``[a_t, emb(t), features]``; it is stored as one ``nn.Linear`` but applied
    in parts (see the module docstring): ``W [a; e; f] + b = W_a a + W_e e + (W_f f + b)``.

    :param action_dim: dimension of the action
    :param features_dim: dimension of the observation features
    :param n_steps: number of diffusion steps T
    :param net_arch: hidden layer sizes; ``[]``: no hidden layer, a linear noise estimate
    :param activation_fn: activation of the hidden layers and of the time MLP
    :param time_embedding_dim: size of the sinusoidal embedding and of the time MLP's output
    :param prediction: what the network outputs: ``"epsilon"``, the noise (Ho et al.), or ``"v"``, the velocity
        ``sqrt(abar_t) eps - sqrt(1 - abar_t) a_0`` (Salimans & Ho 2022); the chain and the loss convert
        (:meth:`~sb3_difffp.diffusion.ddpm.NoiseSchedule.noise_from_output`)
    """

    def __init__(
        self,
        action_dim: int,
        features_dim: int,
        n_steps: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        time_embedding_dim: int = 16,
        prediction: Prediction = "epsilon",
    ):
        super().__init__()
        if prediction not in PREDICTIONS:
            raise ValueError(f"Unknown prediction {prediction!r}: choose one of {', '.join(map(repr, PREDICTIONS))}.")
        self.prediction: Prediction = prediction
        self.action_dim = action_dim
        self.features_dim = features_dim
        self.n_steps = n_steps
        self.time_mlp = nn.Sequential(
            SinusoidalTimeEmbedding(time_embedding_dim),
            nn.Linear(time_embedding_dim, 2 * time_embedding_dim),
            activation_fn(),
            nn.Linear(2 * time_embedding_dim, time_embedding_dim),
        )
        if len(net_arch) == 0:
            # No hidden layer (SB3's TD3 with net_arch=[] has a linear actor): the first layer is the output layer,
            # and the noise estimate is linear in [a_t, emb(t), features].
            self.input_layer = nn.Linear(action_dim + time_embedding_dim + features_dim, action_dim)
            self.body = nn.Sequential()
        else:
            self.input_layer = nn.Linear(action_dim + time_embedding_dim + features_dim, net_arch[0])
            layers: list[nn.Module] = [activation_fn()]
            for in_size, out_size in itertools.pairwise(net_arch):
                layers += [nn.Linear(in_size, out_size), activation_fn()]
            layers.append(nn.Linear(net_arch[-1], action_dim))
            self.body = nn.Sequential(*layers)
        # The steps' sinusoidal embeddings are constants: made once, not at every chain.
        self.register_buffer("step_embedding", self.time_mlp[0](th.arange(n_steps)), persistent=False)
        self._time_slice = slice(action_dim, action_dim + time_embedding_dim)
        self._features_slice = slice(action_dim + time_embedding_dim, None)

    def condition(self, features: th.Tensor) -> th.Tensor:
        """The first layer's observation part, ``W_f f + b``: once per chain, not once per step."""
        return F.linear(features, self.input_layer.weight[:, self._features_slice], self.input_layer.bias)

    def time_table(self) -> th.Tensor:
        """The first layer's time part ``W_e emb(t)`` for every step t, shape (T, hidden): T rows, not one per sample."""
        embedding = sequential_function(list(self.time_mlp)[1:])(self.step_embedding)
        return F.linear(embedding, self.input_layer.weight[:, self._time_slice])

    def denoise_function(self) -> Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]:
        """
        :meth:`denoise` with the weights looked up once, for the T calls of one chain: at batch 1 and 2 x 64 layers
        the lookups and module calls cost twice the products themselves. It computes what :meth:`denoise` computes,
        to the bit; where ``denoise`` is replaced (by a subclass, or on the instance), it is that ``denoise``.
        """
        if getattr(self.denoise, "__func__", None) is not Denoiser.denoise:
            return self.denoise
        return self._bound_denoise()

    def _bound_denoise(self) -> Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]:
        action_weight = self.input_layer.weight[:, : self.action_dim]
        return bound_denoise(lambda x_t: F.linear(x_t, action_weight), sequential_function(self.body))

    def denoise(self, x_t: th.Tensor, time_part: th.Tensor, condition: th.Tensor) -> th.Tensor:
        """Noise estimate from the precomputed parts: ``body(W_a a_t + time_part + condition)``."""
        return self._bound_denoise()(x_t, time_part, condition)

    def forward(self, x_t: th.Tensor, t: th.Tensor, features: th.Tensor) -> th.Tensor:
        """The network's output, ``eps_theta(a_t, t, s)`` (or ``v_theta``, ``prediction="v"``), one 0-based step per row."""
        return self.denoise(x_t, self.time_table()[t], self.condition(features))
