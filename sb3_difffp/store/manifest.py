"""A pool's manifest and checkpoints on disk: the records, their JSON form, and a checkpoint's identity.

- :class:`PoolMember`: one member as the manifest records it; :func:`encode_manifest` and :func:`decode_manifest`
  turn a :class:`Manifest` into the JSON document ``manifest.json`` and back, checking every entry.
- :func:`parameter_hash`: the identity of a checkpoint. SB3's zip files embed timestamps, so two saves of the
  same model differ as files; the hash covers the policy's tensors only.

Version 2 lists each checkpoint as two inert files (:mod:`~sb3_difffp.store.policy_files`) with the sha256
of their bytes; no other version is read.
"""

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from torch import nn

from sb3_difffp.common.io import quote
from sb3_difffp.common.validation import check_box, is_int, validate_weights
from sb3_difffp.store.inert import box_from_json, box_to_json, is_digest
from sb3_difffp.store.policy_files import StoredPolicy

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "sb3_difffp.CheckpointPool"
MANIFEST_VERSION = 2


def parameter_hash(model_or_policy: BaseAlgorithm | StoredPolicy | nn.Module) -> str:
    """
    The sha256 of a model's policy parameters, as 64 hex digits.

    Keys are taken in sorted order; each contributes its name, its tensor's dtype, shape and raw bytes (on CPU).
    An SB3 algorithm is hashed through its ``policy``, so the hash does not depend on the optimizers, the replay
    buffer or the zip file's timestamps: a model and its saved-then-loaded copy have the same hash.

    :param model_or_policy: an SB3 algorithm, a :class:`~sb3_difffp.store.policy_files.StoredPolicy` or any
        ``torch.nn.Module`` (such as a policy)
    """
    stored = isinstance(model_or_policy, (BaseAlgorithm, StoredPolicy))
    module = model_or_policy.policy if stored else model_or_policy
    if not isinstance(module, nn.Module):
        raise TypeError(f"parameter_hash needs an SB3 algorithm or a torch.nn.Module, got {type(model_or_policy).__name__}.")
    digest = hashlib.sha256()
    state = module.state_dict()
    for key in sorted(state):
        value = state[key]
        # Length-prefixed fields: no two different (key, dtype, shape, data) sequences give the same byte stream.
        if isinstance(value, th.Tensor):
            tensor = value.detach().to("cpu").contiguous()
            data = tensor.reshape(-1).view(th.uint8).numpy().tobytes()
            digest.update(f"{len(key)}:{key}|{tensor.dtype}|{tuple(tensor.shape)}|{len(data)}\n".encode())
            digest.update(data)
        else:
            text = repr(value)
            digest.update(f"{len(key)}:{key}|{type(value).__name__}|{len(text)}\n{text}".encode())
    return digest.hexdigest()


class ManifestError(ValueError):
    """A pool manifest that cannot be read or does not describe a valid pool."""


@dataclasses.dataclass(frozen=True)
class PoolMember:
    """
    One member of a pool, as its manifest records it.

    :param kind: ``"uniform"`` (the initial member, no file) or ``"checkpoint"`` (a saved SB3 model)
    :param iteration: the FP iteration that produced it (0 for the initial member)
    :param weight: its weight in the average strategy
    :param path: the weights file (safetensors), relative to the pool directory (checkpoints only)
    :param algorithm: the class that trained it, as ``"module:QualName"`` (checkpoints only; information)
    :param param_hash: :func:`parameter_hash` of the saved policy (checkpoints only)
    :param seed: the seed of the uniform policy (initial member only)
    :param arguments: the JSON file of the policy's arguments, relative to the pool directory (checkpoints only)
    :param weights_sha256: the sha256 of the weights file's bytes (checkpoints only)
    :param arguments_sha256: the sha256 of the arguments file's bytes (checkpoints only)
    """

    kind: str
    iteration: int
    weight: float
    path: str | None = None
    algorithm: str | None = None
    param_hash: str | None = None
    seed: int | None = None
    arguments: str | None = None
    weights_sha256: str | None = None
    arguments_sha256: str | None = None

    @property
    def files(self) -> dict[str, str]:
        """The member's files and digests, as :meth:`StoredPolicy.save` returns and :meth:`StoredPolicy.load` takes."""
        assert self.kind == "checkpoint"
        return {
            "weights": str(self.path),
            "weights_sha256": str(self.weights_sha256),
            "arguments": str(self.arguments),
            "arguments_sha256": str(self.arguments_sha256),
        }


@dataclasses.dataclass
class Manifest:
    """
    What a pool's manifest says.

    :param agent: the player whose strategy the pool is
    :param rule: what the manifest records of the weighting rule, as it stands in the file: a name, or
        ``{"callable": "module:QualName"}``; the store reads no rule (the meta-solvers do)
    :param observation_space: the player's observation space, if a Box
    :param action_space: the Box the uniform initial member samples
    :param members: the members, the uniform initial member first
    """

    agent: str
    rule: str | dict[str, str]
    observation_space: spaces.Box | None
    action_space: spaces.Box
    members: list[PoolMember]


def encode_manifest(manifest: Manifest) -> dict[str, Any]:
    """The JSON document of a manifest (see :class:`~sb3_difffp.store.pool.StoredPool`)."""
    records = []
    for member in manifest.members:
        if member.kind == "uniform":
            record = {
                "kind": "uniform",
                "iteration": member.iteration,
                "weight": member.weight,
                "seed": member.seed,
                "action_space": box_to_json(manifest.action_space),
            }
        else:
            record = {
                "kind": "checkpoint",
                "iteration": member.iteration,
                "weight": member.weight,
                "algorithm": member.algorithm,
                "param_hash": member.param_hash,
                "weights": member.path,
                "weights_sha256": member.weights_sha256,
                "arguments": member.arguments,
                "arguments_sha256": member.arguments_sha256,
            }
        records.append(record)
    observation_space = manifest.observation_space
    return {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "agent": manifest.agent,
        "weighting": manifest.rule,
        "observation_space": None if observation_space is None else box_to_json(observation_space),
        "members": records,
    }


def decode_manifest(data: Any, manifest_path: Path) -> Manifest:
    """
    The manifest a JSON document describes, every entry checked.

    The weighting rule is kept as it stands (a string, or ``{"callable": "module:QualName"}``), neither checked against
    the known names nor imported: that is the meta-solvers' (:mod:`~sb3_difffp.fictitious_play.meta_solvers`).

    :param manifest_path: where the document was read, for messages
    :raises KeyError, TypeError, ValueError, AttributeError, OverflowError: for a missing or invalid entry
    """
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"it is not a {MANIFEST_FORMAT} manifest (no 'format': {MANIFEST_FORMAT!r} entry)")
    if data["version"] != MANIFEST_VERSION:
        raise ValueError(f"version {quote(data['version'])} is not supported (this code reads version {MANIFEST_VERSION})")
    agent = data["agent"]
    if not isinstance(agent, str) or not agent:
        raise ValueError(f"'agent' must be the player's name, a non-empty string, got {quote(agent)}")

    rule = data["weighting"]
    named_callable = isinstance(rule, dict) and set(rule) == {"callable"} and isinstance(rule["callable"], str)
    if not (isinstance(rule, str) or named_callable):
        raise ValueError(f"'weighting' must be a rule name or {{'callable': 'module:QualName'}}, got {quote(rule)}")

    observation_space = data.get("observation_space")
    observation_box = None if observation_space is None else box_from_json(observation_space)

    records = data["members"]
    if not isinstance(records, list) or not records:
        raise ValueError("'members' must be a non-empty list")
    members: list[PoolMember] = []
    action_space = None
    for position, record in enumerate(records):
        kind = record["kind"]
        iteration = record["iteration"]
        if not is_int(iteration):
            raise ValueError(f"member {position} has iteration {quote(iteration)}, not an integer")
        weight = float(record["weight"])
        if position == 0:
            if kind != "uniform":
                raise ValueError(f"member 0 must be the uniform initial member, got kind {quote(kind)}")
            seed = record["seed"]
            if not is_int(seed, 0):
                raise ValueError(f"the uniform member's seed must be a non-negative integer, got {quote(seed)}")
            action_space = check_box(box_from_json(record["action_space"]), "the uniform member")
            members.append(PoolMember(kind="uniform", iteration=iteration, weight=weight, seed=seed))
            continue
        if kind != "checkpoint":
            raise ValueError(f"member {position} has kind {quote(kind)}: members after the first are 'checkpoint'")
        if iteration <= members[-1].iteration:
            previous = members[-1].iteration
            raise ValueError(f"member iterations must increase, but member {position} has {iteration} after {previous}")
        files = {}
        for key in ("weights", "arguments"):
            path = record[key]
            if not isinstance(path, str) or "/" in path or "\\" in path or path in ("", ".", ".."):
                raise ValueError(f"member {position} has {key} {quote(path)}: checkpoint files are names in the pool folder")
            files[key] = path
        algorithm = record["algorithm"]
        if not isinstance(algorithm, str) or ":" not in algorithm:
            raise ValueError(f"member {position} has algorithm {quote(algorithm)}, not a 'module:QualName' string")
        for key in ("param_hash", "weights_sha256", "arguments_sha256"):
            if not is_digest(record[key]):
                raise ValueError(f"member {position} has {key} {quote(record[key])}, not a sha256 hex digest")
        members.append(
            PoolMember(
                "checkpoint",
                iteration,
                weight,
                path=files["weights"],
                algorithm=algorithm,
                param_hash=record["param_hash"],
                arguments=files["arguments"],
                weights_sha256=record["weights_sha256"],
                arguments_sha256=record["arguments_sha256"],
            )
        )
    validate_weights([member.weight for member in members], f"member weights in {manifest_path}")
    assert action_space is not None
    return Manifest(agent, rule, observation_box, action_space, members)
