"""A policy on disk as inert files: its tensors in safetensors, the arguments that rebuild it in JSON.

Nothing here unpickles. A saved policy is two files:

- ``<stem>.safetensors``: the policy's ``state_dict`` (tensors only);
- ``<stem>.json``: the policy class as ``"module:QualName"``, its observation and action spaces, its
  ``policy_kwargs`` (classes such as activation functions by name, tuples tagged) and, for information, the
  algorithm class that trained it.

Rebuilding a policy imports only classes of an allowlist (the learners' policy classes, registered by
:func:`register_learner`, and :data:`ARGUMENT_CLASSES`), builds
``policy_class(observation_space, action_space, lr_schedule, **policy_kwargs)`` as the algorithm built it, then loads
the tensors. It acts through the policy's own ``predict``, which is all an SB3 algorithm's ``predict`` calls: a
rebuilt policy gives the loaded algorithm's actions for the same observations and torch seed.

Every read is checked against the sha256 of the file's bytes that the caller recorded (a pool's manifest, a staged
best response's record) before anything is decoded; the bytes that were hashed are the bytes decoded. Before a policy
is built, its architecture is laid out on torch's meta device (shapes, no memory) and compared with the tensors the
weights file's header declares: a file that asks for a network larger than its weights is refused before a byte of
that network is allocated, so a load allocates about three times the weights file's size (its bytes, its tensors, the
policy's parameters).
"""

import dataclasses
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from sb3_difffp.common.imports import class_path, import_object
from sb3_difffp.common.io import MAX_JSON_BYTES, one_line, parse_json, quote, write_atomically
from sb3_difffp.common.predict import Observation, global_rngs_preserved
from sb3_difffp.store.architecture import check_architecture, declared_shapes
from sb3_difffp.store.inert import (
    MAX_POLICY_BYTES,
    CheckpointIntegrityError,
    file_digest,
    read_verified,
    space_from_json,
    space_to_json,
)

WEIGHTS_SUFFIX = ".safetensors"
ARGUMENTS_SUFFIX = ".json"
POLICY_FORMAT = "sb3_difffp.Policy"
POLICY_FORMAT_VERSION = 1

_POLICY_CLASSES: set[str] = set()
_ALGORITHM_CLASSES: set[str] = set()


def register_learner(algorithm: type | str, policies: Iterable[type | str] = ()) -> None:
    """
    Let policy files name ``algorithm`` and its ``policies`` without ``trust_classes``: the learners' own table
    registers them (:mod:`sb3_difffp.algorithms`), beside the classes; the store itself names no learner.

    A record's algorithm is information (it is never imported to rebuild a policy); a policy class is imported and
    built, so register only classes whose modules are safe to import.

    :param algorithm: the learner class, or its ``"module:QualName"`` (a package that need not be installed)
    :param policies: its policy classes (or names) that a policy file may name
    """
    _ALGORITHM_CLASSES.add(algorithm if isinstance(algorithm, str) else class_path(algorithm))
    _POLICY_CLASSES.update(policy if isinstance(policy, str) else class_path(policy) for policy in policies)


def registered_classes() -> tuple[frozenset[str], frozenset[str]]:
    """The policy classes and the algorithm classes that policy files may name without ``trust_classes``."""
    return frozenset(_POLICY_CLASSES), frozenset(_ALGORITHM_CLASSES)


_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Mish", "Sigmoid", "Softplus", "SELU", "CELU", "Identity")
_OPTIMIZERS = ("Adam", "AdamW", "SGD", "RMSprop", "Adagrad", "Adamax", "NAdam", "RAdam")
_EXTRACTORS = ("FlattenExtractor", "NatureCNN", "CombinedExtractor")
ARGUMENT_CLASSES = frozenset(
    [f"torch.nn.modules.activation:{name}" for name in _ACTIVATIONS if name != "Identity"]
    + ["torch.nn.modules.linear:Identity"]
    + [f"torch.optim.{name.lower()}:{name}" for name in _OPTIMIZERS]
    + [f"stable_baselines3.common.torch_layers:{name}" for name in _EXTRACTORS]
)
"""The classes that ``policy_kwargs`` may name (activation functions, optimizers, features extractors)."""


class UntrustedClassError(CheckpointIntegrityError):
    """A file names a class outside the allowlist (and outside ``trust_classes``)."""


def _check_class(name: str, allowed: frozenset[str], trusted: frozenset[str] | bool, what: str) -> None:
    if name in allowed or trusted is True or (trusted is not False and name in trusted):
        return
    raise UntrustedClassError(
        f"{what} {name!r} is not one this package rebuilds ({', '.join(sorted(allowed))}); it was not imported. If the "
        "file is yours and you trust it, pass trust_classes=[...] with that name (or trusted=True)."
    )


def encode_value(value: Any, where: str) -> Any:
    """A ``policy_kwargs`` value as JSON: classes by name from the allowlist, tuples tagged; anything else refused."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, list):
        return [encode_value(item, f"{where}[{i}]") for i, item in enumerate(value)]
    if isinstance(value, tuple):
        return {"__tuple__": [encode_value(item, f"{where}[{i}]") for i, item in enumerate(value)]}
    if isinstance(value, dict):
        if not all(isinstance(key, str) and not key.startswith("__") for key in value):
            raise ValueError(f"{where} has keys {list(value)}: stored dicts need string keys not starting with '__'.")
        return {key: encode_value(item, f"{where}[{key!r}]") for key, item in value.items()}
    if isinstance(value, type):
        return {"__class__": class_path(value)}
    raise ValueError(
        f"{where} = {value!r} cannot be stored as JSON (numbers, strings, lists, tuples, dicts and classes can): "
        "the pool could not rebuild the policy."
    )


def decode_value(data: Any, trusted: frozenset[str] | bool) -> Any:
    if isinstance(data, list):
        return [decode_value(item, trusted) for item in data]
    if isinstance(data, dict):
        if set(data) == {"__tuple__"}:
            return tuple(decode_value(item, trusted) for item in data["__tuple__"])
        if set(data) == {"__class__"}:
            name = data["__class__"]
            _check_class(name, ARGUMENT_CLASSES, trusted, "A policy argument names the class")
            obj = import_object(name)
            if not isinstance(obj, type):
                raise ValueError(f"{name!r} is not a class")
            return obj
        if any(key.startswith("__") for key in data):
            raise ValueError(f"unknown tagged value {data!r}")
        return {key: decode_value(item, trusted) for key, item in data.items()}
    return data


# -------------------------------------------------------------------------------------------- the policy


@dataclasses.dataclass(frozen=True)
class PolicyArguments:
    """
    What rebuilds a policy: ``policy_class(observation_space, action_space, lr_schedule, **policy_kwargs)``.

    :param policy_class: ``"module:QualName"`` of the policy class
    :param observation_space: its observation space
    :param action_space: its action space
    :param policy_kwargs: its keyword arguments, as the algorithm gave them
    :param algorithm: ``"module:QualName"`` of the algorithm that trained it (information only)
    """

    policy_class: str
    observation_space: spaces.Space
    action_space: spaces.Space
    policy_kwargs: dict[str, Any]
    algorithm: str

    @classmethod
    def of(cls, model: BaseAlgorithm) -> "PolicyArguments":
        # The diffusion learners build their policy with more than policy_kwargs (the actor's noise schedule).
        kwargs = dict(getattr(model, "policy_constructor_kwargs", model.policy_kwargs))
        sampling_kwargs = getattr(model.policy, "sampling_kwargs", None)
        if callable(sampling_kwargs):
            # The sampling options as built, defaults included: a later release's defaults must not change a stored member.
            kwargs.update(sampling_kwargs())
        return cls(
            class_path(type(model.policy)),
            model.policy.observation_space,
            model.policy.action_space,
            kwargs,
            class_path(type(model)),
        )

    def to_json(self) -> dict[str, Any]:
        """The JSON document; refuses what JSON cannot hold (before anything is written)."""
        return {
            "format": POLICY_FORMAT,
            "version": POLICY_FORMAT_VERSION,
            "policy_class": self.policy_class,
            "algorithm": self.algorithm,
            "observation_space": space_to_json(self.observation_space),
            "action_space": space_to_json(self.action_space),
            "policy_kwargs": encode_value(self.policy_kwargs, "policy_kwargs"),
        }

    @classmethod
    def from_json(cls, data: Any, trusted: frozenset[str] | bool = frozenset()) -> "PolicyArguments":
        """The arguments a document holds, every class checked against the allowlists before it is imported."""
        if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
            raise ValueError(f"it is not a {POLICY_FORMAT} document")
        if data.get("version") != POLICY_FORMAT_VERSION:
            raise ValueError(f"version {data.get('version')!r} is not supported (this code reads {POLICY_FORMAT_VERSION})")
        policy_class = data["policy_class"]
        algorithm = data["algorithm"]
        if not isinstance(policy_class, str) or not isinstance(algorithm, str):
            raise ValueError("'policy_class' and 'algorithm' must be 'module:QualName' strings")
        policy_classes, algorithm_classes = registered_classes()
        _check_class(policy_class, policy_classes, trusted, "The policy class")
        _check_class(algorithm, algorithm_classes, trusted, "The algorithm class")
        kwargs = data["policy_kwargs"]
        if not isinstance(kwargs, dict):
            raise ValueError("'policy_kwargs' must be an object")
        return cls(
            policy_class,
            space_from_json(data["observation_space"]),
            space_from_json(data["action_space"]),
            decode_value(kwargs, trusted),
            algorithm,
        )


class StoredPolicy:
    """
    A policy rebuilt from its files (or about to be saved), with the arguments that rebuild it. It acts through the
    policy's ``predict``, as the algorithm that trained it did.

    :param policy: the SB3 policy, on CPU
    :param arguments: what rebuilds it
    """

    def __init__(self, policy: BasePolicy, arguments: PolicyArguments):
        self.policy = policy
        self.arguments = arguments

    @classmethod
    def of(cls, model: "BaseAlgorithm | StoredPolicy") -> "StoredPolicy":
        """The policy of a trained algorithm (shared, not copied), or ``model`` itself."""
        if isinstance(model, StoredPolicy):
            return model
        if not isinstance(model, BaseAlgorithm):
            raise TypeError(f"Needs an SB3 algorithm (a BaseAlgorithm) or a StoredPolicy, got {type(model).__name__}.")
        return cls(model.policy, PolicyArguments.of(model))

    @property
    def algorithm(self) -> str:
        return self.arguments.algorithm

    @property
    def observation_space(self) -> spaces.Space:
        return self.policy.observation_space

    @property
    def action_space(self) -> spaces.Space:
        return self.policy.action_space

    def predict(
        self,
        observation: Observation,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        return self.policy.predict(observation, state, episode_start, deterministic)

    def __repr__(self) -> str:
        return f"StoredPolicy({self.arguments.policy_class}, trained by {self.arguments.algorithm})"

    # -- files ----------------------------------------------------------------------------------------------------

    def encode(self) -> tuple[bytes, bytes]:
        """The bytes of the two files: (weights, arguments). Refuses a policy that could not be rebuilt."""
        arguments = (json.dumps(self.arguments.to_json(), indent=2) + "\n").encode("utf-8")
        state = self.policy.state_dict()
        tensors = {}
        for key, value in state.items():
            if not isinstance(value, th.Tensor):
                raise ValueError(f"The policy's state entry {key!r} is a {type(value).__name__}, not a tensor.")
            # A copy per key: tensors shared between modules (a shared features extractor) are stored once per name.
            tensors[key] = value.detach().to("cpu").contiguous().clone()
        from safetensors.torch import save

        return save(tensors), arguments

    def save(self, directory: Path, stem: str, encoded: tuple[bytes, bytes] | None = None) -> dict[str, str]:
        """
        Write ``directory/<stem>.safetensors`` and ``directory/<stem>.json`` (each atomically).

        :param encoded: what :meth:`encode` returned, if it was called already
        :return: ``{"weights", "weights_sha256", "arguments", "arguments_sha256"}``: the file names and their digests
        """
        weights, arguments = self.encode() if encoded is None else encoded
        names = {"weights": stem + WEIGHTS_SUFFIX, "arguments": stem + ARGUMENTS_SUFFIX}
        write_atomically(Path(directory) / names["weights"], weights)
        write_atomically(Path(directory) / names["arguments"], arguments)
        return {
            "weights": names["weights"],
            "weights_sha256": file_digest(weights),
            "arguments": names["arguments"],
            "arguments_sha256": file_digest(arguments),
        }

    @classmethod
    def load(
        cls, directory: Path, files: dict[str, str], record: str, trusted: frozenset[str] | bool = frozenset()
    ) -> "StoredPolicy":
        """
        Rebuild a policy from the files of :meth:`save`: each file's digest checked first, the arguments' classes
        checked against the allowlists, then the policy built and its tensors loaded. Python's, numpy's and torch's
        global RNG states are left as they were.

        :param files: what :meth:`save` returned
        :param record: the file that recorded ``files``, for messages
        :param trusted: further class names to accept, or True to accept any (only for files you trust)
        :raises FileNotFoundError: if a file is missing
        :raises CheckpointIntegrityError: naming the file, if it is not a regular file or too large, a digest does not
            match, a class is not allowed, the arguments describe another architecture than the weights hold
            (:class:`ArchitectureError`, before the policy is built), or the files do not rebuild a policy
        """
        directory = Path(directory)
        arguments_path = directory / files["arguments"]
        weights_path = directory / files["weights"]
        arguments_bytes = read_verified(arguments_path, files["arguments_sha256"], record, MAX_JSON_BYTES)
        weights_bytes = read_verified(weights_path, files["weights_sha256"], record, MAX_POLICY_BYTES)
        return cls.from_bytes(weights_bytes, arguments_bytes, weights_path, arguments_path, trusted)

    @classmethod
    def from_bytes(
        cls,
        weights_bytes: bytes,
        arguments_bytes: bytes,
        weights_path: Path | str,
        arguments_path: Path | str,
        trusted: frozenset[str] | bool = frozenset(),
    ) -> "StoredPolicy":
        """:meth:`load` of bytes already verified (the paths name them in messages)."""
        try:
            arguments = PolicyArguments.from_json(parse_json(arguments_bytes, arguments_path), trusted)
        except UntrustedClassError as error:
            raise UntrustedClassError(f"{arguments_path}: {error}") from error
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError, ImportError, MemoryError) as error:
            what = f"missing entry {error}" if isinstance(error, KeyError) else quote(one_line(error))
            raise CheckpointIntegrityError(f"{arguments_path} does not describe a policy: {what}.") from error
        from safetensors import SafetensorError
        from safetensors.torch import load

        declared = declared_shapes(weights_bytes, weights_path)
        try:
            state = load(weights_bytes)
        except (SafetensorError, ValueError) as error:
            raise CheckpointIntegrityError(f"{weights_path} is not a safetensors file: {one_line(error)}") from error
        policy_class = import_object(arguments.policy_class)
        if not (isinstance(policy_class, type) and issubclass(policy_class, BasePolicy)):
            raise CheckpointIntegrityError(f"{arguments_path} names {arguments.policy_class!r}, not an SB3 policy class.")
        registered = arguments.policy_class in registered_classes()[0]
        check_architecture(policy_class, arguments, declared, weights_path, arguments_path, registered)
        try:
            with global_rngs_preserved():
                policy = policy_class(
                    arguments.observation_space, arguments.action_space, BasePolicy._dummy_schedule, **arguments.policy_kwargs
                )
            policy.load_state_dict(state, strict=True)
        except Exception as error:
            raise CheckpointIntegrityError(
                f"{weights_path} and {arguments_path} do not rebuild a policy: {type(error).__name__}: "
                f"{quote(one_line(error), 600)}"
            ) from error
        policy.set_training_mode(False)
        return cls(policy.to("cpu"), arguments)


def trusted_names(trust_classes: Iterable[str] | None, trusted: bool) -> frozenset[str] | bool:
    """The ``trusted`` argument of :meth:`StoredPolicy.load` from a reader's ``trust_classes`` and ``trusted``."""
    if trusted:
        return True
    return frozenset(trust_classes or ())
