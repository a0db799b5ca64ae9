"""
A policy file's architecture checked before the policy is built: its policy is laid out on torch's meta device
(shapes, no memory) and compared with the tensors that the weights file's header declares, so that a file asking for
a network larger than its weights is refused before a byte of that network is allocated.
"""

import contextlib
import threading
from collections.abc import Callable, Iterator
from typing import Any

import torch as th
from stable_baselines3.common.policies import BasePolicy
from torch.overrides import TorchFunctionMode

from sb3_difffp.common.io import DamagedFileError, one_line, parse_json, quote
from sb3_difffp.common.predict import global_rngs_preserved
from sb3_difffp.common.validation import is_int
from sb3_difffp.store.inert import CheckpointIntegrityError


def declared_shapes(data: bytes, where: Any) -> dict[str, tuple[int, ...]]:
    """
    The shape of each tensor that the safetensors file ``data`` declares, read from its header alone (8 bytes, the
    header's length little-endian, then that many bytes of JSON): no tensor is decoded.

    :param where: the file, for messages
    :raises CheckpointIntegrityError: naming ``where`` if the header is cut short, is not JSON, or gives a tensor no
        shape
    """
    if len(data) < 8:
        raise CheckpointIntegrityError(f"{where} is not a safetensors file: it holds {len(data)} bytes, not even a header.")
    length = int.from_bytes(data[:8], "little")
    if length > len(data) - 8:
        raise CheckpointIntegrityError(
            f"{where} is not a safetensors file: its header would be {length} bytes long, and the file holds {len(data)}."
        )
    try:
        header = parse_json(data[8 : 8 + length], f"the header of {where}")
    except DamagedFileError as error:
        raise CheckpointIntegrityError(f"{where} is not a safetensors file: {error}") from None
    if not isinstance(header, dict):
        raise CheckpointIntegrityError(f"{where} is not a safetensors file: its header is not a JSON object.")
    shapes = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not (isinstance(shape, list) and all(is_int(size, 0) for size in shape)):
            raise CheckpointIntegrityError(f"{where} is not a safetensors file: its header gives {quote(name)} no shape.")
        shapes[name] = tuple(int(size) for size in shape)
    return shapes


def _tensor_constructors() -> frozenset[Callable[..., Any]]:
    from torch.utils._device import _device_constructors  # what ``with torch.device(...)`` redirects

    return frozenset(_device_constructors())


_MOVES = frozenset({th.Tensor.to, th.Tensor.cpu, th.Tensor.cuda})


class _OnMeta(TorchFunctionMode):
    """
    While it is active, every tensor made lies on torch's meta device (a shape and a dtype, no memory), and moving one
    (``.to``, ``.cpu``, ``.cuda``) leaves it there: a policy's constructor lays out its network at no cost. (``with
    torch.device("meta")`` does the first, not the second: a policy that moves its modules to its device fails.)
    """

    def __init__(self) -> None:
        super().__init__()
        self.constructors = _tensor_constructors()

    def __torch_function__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        kwargs = dict(kwargs or {})
        if func in self.constructors:
            kwargs["device"] = "meta"
        elif func in _MOVES and args and isinstance(args[0], th.Tensor) and args[0].is_meta:
            tensor, dtype = args[0], None
            if func is th.Tensor.to:
                kwargs.pop("copy", None)
                dtype = th._C._nn._parse_to(*args[1:], **kwargs)[1]
            return tensor if dtype is None or dtype == tensor.dtype else tensor.to(dtype=dtype)
        return func(*args, **kwargs)


class ArchitectureError(CheckpointIntegrityError):
    """A policy file whose architecture is not the one its weights file declares (or far larger)."""


@contextlib.contextmanager
def _registrations_at_most(limit: int, refusal: Callable[[], ArchitectureError]) -> Iterator[None]:
    """
    Refuse, in this thread, more than ``limit`` registrations of parameters, buffers and modules while the block runs:
    laying out a policy costs time and memory for each module even on the meta device, and ``net_arch`` may list
    millions of layers.
    """
    from torch.nn.modules import module as modules

    thread = threading.get_ident()
    count = 0

    def hook(*_: Any) -> None:
        nonlocal count
        if threading.get_ident() == thread:
            count += 1
            if count > limit:
                raise refusal()

    handles = [
        modules.register_module_parameter_registration_hook(hook),
        modules.register_module_buffer_registration_hook(hook),
        modules.register_module_module_registration_hook(hook),
    ]
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


@contextlib.contextmanager
def _distributions_unchecked() -> Iterator[None]:
    """
    torch's distributions do not check their arguments while the block runs: a check reads a tensor's values, which a
    tensor on the meta device has none of (SB3's gSDE builds a ``Normal`` of its noise weights in its constructor).
    """
    from torch.distributions import Distribution

    checking = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(checking)


def check_architecture(
    policy_class: type[BasePolicy],
    arguments: Any,
    declared: dict[str, tuple[int, ...]],
    weights_path: Any,
    arguments_path: Any,
    registered: bool = True,
) -> None:
    """
    Refuse a policy file whose policy would not hold exactly the tensors (names and shapes) that its weights file
    declares, before the policy is built: the policy is laid out on the meta device, which allocates no tensor, and at
    most a few registrations per declared tensor are let through (:func:`_registrations_at_most`).

    A class outside the package's registered ones (accepted through ``trust_classes``) that cannot be laid out on the
    meta device is not checked: its code is trusted.

    :param arguments: the file's :class:`~sb3_difffp.store.policy_files.PolicyArguments`
    :param declared: the shapes of the weights file's header (:func:`declared_shapes`)
    :param registered: whether the policy class is one of the registered ones (else one the reader trusts)
    :raises ArchitectureError: naming both files, if the shapes differ or the layout goes past its bound
    :raises CheckpointIntegrityError: if a registered class cannot be laid out from the arguments
    """

    def too_large() -> ArchitectureError:
        return ArchitectureError(
            f"{arguments_path} describes a policy with far more parameters and modules than the {len(declared)} tensors "
            f"of {weights_path}: the files do not belong together, and the policy was not built."
        )

    try:
        limit = _registrations_at_most(8 * len(declared) + 256, too_large)
        with global_rngs_preserved(), limit, _distributions_unchecked(), _OnMeta():
            laid_out = policy_class(
                arguments.observation_space, arguments.action_space, BasePolicy._dummy_schedule, **arguments.policy_kwargs
            )
            expected = {name: tuple(tensor.shape) for name, tensor in laid_out.state_dict().items()}
    except ArchitectureError:
        raise
    except Exception as error:
        if not registered:
            return
        raise CheckpointIntegrityError(
            f"{arguments_path} does not describe a policy that can be built: {type(error).__name__}: {quote(one_line(error))}"
        ) from error
    if expected == declared:
        return
    differ = [name for name in expected if name in declared and expected[name] != declared[name]]
    missing = [name for name in expected if name not in declared]
    unexpected = [name for name in declared if name not in expected]

    def some(names: list[str]) -> str:
        return ", ".join(quote(name, 80) for name in names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")

    found = [f"{quote(name, 80)} is {list(declared[name])} in the weights, {list(expected[name])} here" for name in differ[:3]]
    found += [f"{len(missing)} tensors of the policy are missing ({some(missing)})"] if missing else []
    found += [f"{len(unexpected)} are not the policy's ({some(unexpected)})"] if unexpected else []
    raise ArchitectureError(
        f"{weights_path} does not hold the tensors of the policy that {arguments_path} describes: {'; '.join(found)}. "
        "The files do not belong together; the policy was not built."
    )
