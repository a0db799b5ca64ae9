"""Layers called as functions: the numbers of calling the modules, without ``nn.Module.__call__`` on the hot paths.

The diffusion chain calls its denoiser's layers T times per action and per target action, and the critics run several
passes an update, all on small networks and small batches, where a module call costs about as much as the product it
wraps.
"""

from collections.abc import Callable, Iterable

import torch as th
from torch import nn
from torch.nn import functional as F


def sequential_function(modules: Iterable[nn.Module]) -> Callable[[th.Tensor], th.Tensor]:
    """
    The modules applied in order, as one function: ``F.linear`` with a linear layer's weights, the module's own
    ``forward`` otherwise. The same numbers as calling the modules, without the per-call work of ``nn.Module.__call__``
    (hooks are not run), which at a chain's small batches costs as much as the layers. The weights are looked up once,
    when the function is made.
    """
    functions = [
        _bound_linear(module.weight, module.bias) if type(module) is nn.Linear else module.forward for module in modules
    ]

    def forward(x: th.Tensor) -> th.Tensor:
        for function in functions:
            x = function(x)
        return x

    return forward


def _bound_linear(weight: th.Tensor, bias: th.Tensor | None) -> Callable[[th.Tensor], th.Tensor]:
    # A closure: a partial of F.linear with keywords parses them at every call, and costs twice as much.
    def linear(x: th.Tensor) -> th.Tensor:
        return F.linear(x, weight, bias)

    return linear
