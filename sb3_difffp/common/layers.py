"""Layers called as functions: the numbers of calling the modules, without ``nn.Module.__call__`` on the hot paths.

The diffusion chain calls its denoiser's layers T times per action and per target action, and the critics run several
passes an update, all on small networks and small batches, where a module call costs about as much as the product it
wraps.
"""

from collections.abc import Callable, Iterable

import torch as th
from torch import nn
from torch.nn import functional as F


def layer_functions(modules: Iterable[nn.Module]) -> list[Callable[[th.Tensor], th.Tensor]]:
    """
    Each layer's computation as a function: ``F.linear`` with a linear layer's weights, the module's own ``forward``
    otherwise. The same numbers as calling the modules, without the per-call work of ``nn.Module.__call__`` (hooks are
    not run), which at a chain's small batches costs as much as the layers.
    """
    functions: list[Callable[[th.Tensor], th.Tensor]] = []
    for module in modules:
        if type(module) is nn.Linear:
            functions.append(_bound_linear(module.weight, module.bias))
        else:
            functions.append(module.forward)
    return functions


def _bound_linear(weight: th.Tensor, bias: th.Tensor | None) -> Callable[[th.Tensor], th.Tensor]:
    # A closure: a partial of F.linear with keywords parses them at every call, and costs twice as much.
    def linear(x: th.Tensor) -> th.Tensor:
        return F.linear(x, weight, bias)

    return linear
