"""One player's average strategy on disk: the FP weighting rules and the checkpoint pool.

Fictitious play (DESIGN.md §4, Algorithm 1 of the paper) keeps, per player, every best response computed so far
and mixes them with the update

    pi_{k+1} = (1 - alpha_k) pi_k + alpha_k BR_{k+1},

where ``k`` counts the best responses already in the pool and ``alpha_0 = 1``, so the initial member ``pi_0``
(a uniform-random policy) has weight 0 once the first best response joins.

- :data:`WEIGHTING_RULES`: the named rules for ``alpha_k`` (a registry, like OpenSpiel's meta-strategies);
  :func:`mixing_rate` and :func:`fp_weights` apply a rule or any callable ``alpha(k)``.
- :class:`CheckpointPool`: the members of one player's average strategy in a directory, with a JSON manifest
  (``manifest.json``) that lists each member's checkpoint, algorithm class, FP iteration, weight and parameter
  hash. Files are written under temporary names and renamed into place, so a run killed at any point leaves
  either the old or the new manifest, never half of one.
- :func:`parameter_hash`: the identity of a checkpoint. SB3's zip files embed timestamps, so two saves of the
  same model differ as files; the hash covers the policy's tensors only.
"""

import contextlib
import dataclasses
import hashlib
import importlib
import io
import json
import math
import os
import random
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from torch import nn

from sb3_difffp.fictitious_play.mixture import MixturePolicy, UniformRandomPolicy, check_box, validate_weights
from sb3_difffp.fictitious_play.seeding import SupportsPredict, fork_devices
from sb3_difffp.fictitious_play.weighting import (
    MixingRate,
    fp_weights,
    mix_weights,
    mixing_rate,
    resolve_weighting,
    weighting_name,
)

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "sb3_difffp.CheckpointPool"
MANIFEST_VERSION = 1


def parameter_hash(model_or_policy: BaseAlgorithm | nn.Module) -> str:
    """
    The sha256 of a model's policy parameters, as 64 hex digits.

    Keys are taken in sorted order; each contributes its name, its tensor's dtype, shape and raw bytes (on CPU).
    An SB3 algorithm is hashed through its ``policy``, so the hash does not depend on the optimizers, the replay
    buffer or the zip file's timestamps: a model and its saved-then-loaded copy have the same hash.

    :param model_or_policy: an SB3 algorithm or any ``torch.nn.Module`` (such as its policy)
    """
    module = model_or_policy.policy if isinstance(model_or_policy, BaseAlgorithm) else model_or_policy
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


class CheckpointIntegrityError(ValueError):
    """A checkpoint that cannot be loaded, or whose parameters are not the ones the manifest recorded."""


@dataclasses.dataclass(frozen=True)
class PoolMember:
    """
    One member of a pool, as its manifest records it.

    :param kind: ``"uniform"`` (the initial member, no file) or ``"checkpoint"`` (a saved SB3 model)
    :param iteration: the FP iteration that produced it (0 for the initial member)
    :param weight: its weight in the average strategy
    :param path: the checkpoint file, relative to the pool directory (checkpoints only)
    :param algorithm: the class that loads it, as ``"module:QualName"`` (checkpoints only)
    :param param_hash: :func:`parameter_hash` of the saved model (checkpoints only)
    :param seed: the seed of the uniform policy (initial member only)
    """

    kind: str
    iteration: int
    weight: float
    path: str | None = None
    algorithm: str | None = None
    param_hash: str | None = None
    seed: int | None = None


def _class_path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _import_name(name: str) -> Any:
    """The object named by ``"module:QualName"``."""
    module_name, sep, qualname = name.partition(":")
    if not sep or not module_name or not qualname:
        raise ValueError(f"{name!r} is not of the form 'module:QualName'.")
    obj: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _import_class(class_path: str) -> type:
    """The SB3 algorithm class named by ``"module:QualName"``."""
    obj = _import_name(class_path)
    if not (isinstance(obj, type) and issubclass(obj, BaseAlgorithm)):
        raise ValueError(f"{class_path!r} is not a Stable-Baselines3 algorithm class.")
    return obj


def _box_to_json(space: spaces.Box) -> dict[str, Any]:
    return {"low": space.low.tolist(), "high": space.high.tolist(), "shape": list(space.shape), "dtype": space.dtype.name}


def _box_from_json(data: dict[str, Any]) -> spaces.Box:
    dtype = np.dtype(data["dtype"])
    low = np.asarray(data["low"], dtype=dtype)
    high = np.asarray(data["high"], dtype=dtype)
    shape = tuple(data["shape"])
    if low.shape != shape or high.shape != shape:
        raise ValueError(f"Box bounds of shapes {low.shape} and {high.shape} do not match its shape {shape}.")
    return spaces.Box(low=low, high=high, dtype=dtype)


@contextlib.contextmanager
def _global_rngs_preserved() -> Iterator[None]:
    """
    Restore Python's, numpy's and torch's global RNG states on exit.

    ``Algorithm.load`` builds the networks (drawing initial weights from torch's RNG) and, for a model saved
    with a seed, calls ``set_random_seed``, which re-seeds all three global generators. Loading an opponent in
    the middle of an episode must not change the learner's random streams.
    """
    python_state = random.getstate()
    numpy_state = np.random.get_state()
    try:
        with th.random.fork_rng(devices=fork_devices()):
            yield
    finally:
        random.setstate(python_state)
        np.random.set_state(numpy_state)


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, flush it to disk, then rename it onto ``path``."""
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def save_atomically(model: BaseAlgorithm, path: Path) -> None:
    """``model.save(path)`` through memory and :func:`write_atomically`: a killed save leaves no half-written zip."""
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomically(path, buffer.getvalue())


class CheckpointPool:
    """
    The members of ONE player's average strategy, stored in a directory (DESIGN.md §4).

    A new pool holds only the initial member: a seeded :class:`~sb3_difffp.fictitious_play.mixture.UniformRandomPolicy`
    of weight 1, which needs no file. Every :meth:`add` saves a best response and applies the FP update
    ``pi_{k+1} = (1 - alpha_k) pi_k + alpha_k BR_{k+1}`` with ``alpha_k`` from the weighting rule. Models are loaded
    lazily (on CPU) by :meth:`policy`, after checking their parameter hash, and cached.

    The manifest, ``directory/manifest.json``::

        {"format": "sb3_difffp.CheckpointPool", "version": 1, "agent": "player_0",
         "weighting": "linear",                       # or {"callable": "module:QualName"}
         "observation_space": null,                   # or a Box: {"low", "high", "shape", "dtype"}
         "members": [
           {"kind": "uniform", "iteration": 0, "weight": 0.0, "seed": 0, "action_space": {Box}},
           {"kind": "checkpoint", "iteration": 1, "weight": 1.0, "path": "iteration_0001.zip",
            "algorithm": "stable_baselines3.sac.sac:SAC", "param_hash": "<sha256 hex>"}]}

    One process writes a pool; any number may read it (the manifest is replaced atomically).

    :param directory: where the checkpoints and the manifest go (created if needed; must not hold a manifest yet:
        reopen an existing pool with :meth:`load`)
    :param agent: the player whose strategy this is (recorded in the manifest)
    :param action_space: the player's Box action space, with finite bounds (the uniform member samples it)
    :param weighting: ``"fictitious"``, ``"linear"``, ``"self_play"`` or a callable ``alpha(k)``
    :param seed: seed of the uniform member
    :param observation_space: the player's observation space, if a Box: lets the uniform member tell a single
        observation from a batch by SB3's rule (without it, arrays of two or more dimensions are batches)
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        agent: str,
        action_space: spaces.Box,
        weighting: str | MixingRate = "fictitious",
        seed: int = 0,
        observation_space: spaces.Box | None = None,
    ):
        self.directory = Path(directory)
        self.manifest_path = self.directory / MANIFEST_NAME
        if self.manifest_path.exists():
            raise FileExistsError(
                f"{self.manifest_path} already exists: reopen that pool with CheckpointPool.load({str(self.directory)!r}) "
                "or choose another directory."
            )
        if not isinstance(agent, str) or not agent:
            raise ValueError(f"agent must be a non-empty string (the player's name), got {agent!r}.")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer (the uniform member's seed), got {seed!r}.")
        if observation_space is not None and not isinstance(observation_space, spaces.Box):
            raise ValueError(
                "observation_space must be a gymnasium.spaces.Box or None (the manifest stores Box bounds), "
                f"got {observation_space!r}."
            )
        resolve_weighting(weighting)
        self.agent = agent
        self.action_space = check_box(action_space, "CheckpointPool (its uniform initial member)")
        self.observation_space = observation_space
        self.weighting: str | MixingRate | None = weighting
        self._weighting_callable: str | None = None
        self._members = [PoolMember(kind="uniform", iteration=0, weight=1.0, seed=int(seed))]
        self._policies: dict[int, SupportsPredict] = {}
        self.directory.mkdir(parents=True, exist_ok=True)
        self._write_manifest(self._members)

    # ----------------------------------------------------------------------------------------------- reading

    @classmethod
    def load(cls, directory: str | os.PathLike, weighting: str | MixingRate | None = None) -> "CheckpointPool":
        """
        Reopen a pool from ``directory/manifest.json``. Checkpoints are not read until :meth:`policy` needs them.

        :param directory: the pool's directory
        :param weighting: needed only to :meth:`add` to a pool whose rule was a callable that cannot be imported
            by name (a lambda, a closure); a named rule must match the manifest's
        :raises FileNotFoundError: if there is no manifest
        :raises ManifestError: if the manifest is not valid JSON or not a valid pool
        """
        if weighting is not None:
            resolve_weighting(weighting)
        directory = Path(directory)
        manifest_path = directory / MANIFEST_NAME
        if not manifest_path.is_file():
            raise FileNotFoundError(f"No pool manifest at {manifest_path}: is {str(directory)!r} a CheckpointPool directory?")
        try:
            data = json.loads(manifest_path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ManifestError(f"Pool manifest {manifest_path} is not valid JSON ({error}).") from error

        pool = cls.__new__(cls)
        pool.directory = directory
        pool.manifest_path = manifest_path
        try:
            pool._restore(data)
        except ManifestError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            what = f"missing entry {error}" if isinstance(error, KeyError) else str(error)
            raise ManifestError(f"Pool manifest {manifest_path} is invalid: {what}.") from error

        if weighting is not None:
            if isinstance(pool.weighting, str) and weighting != pool.weighting:
                raise ValueError(
                    f"The pool at {directory} uses weighting {pool.weighting!r}: reopen it with weighting=None "
                    f"or {pool.weighting!r}, not {weighting!r}."
                )
            pool.weighting = weighting
        return pool

    def _restore(self, data: Any) -> None:
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            raise ValueError(f"it is not a {MANIFEST_FORMAT} manifest (no 'format': {MANIFEST_FORMAT!r} entry)")
        if data["version"] != MANIFEST_VERSION:
            raise ValueError(f"version {data['version']!r} is not supported (this code reads version {MANIFEST_VERSION})")
        self.agent = str(data["agent"])

        stored = data["weighting"]
        self._weighting_callable = None
        if isinstance(stored, str):
            self.weighting = stored
            resolve_weighting(stored)
        elif isinstance(stored, dict) and isinstance(stored.get("callable"), str):
            # A module-level function can be imported again; a lambda or closure cannot, and add() will say so.
            self.weighting = None
            self._weighting_callable = stored["callable"]
            with contextlib.suppress(Exception):
                obj = _import_name(stored["callable"])
                if callable(obj):
                    self.weighting = obj
        else:
            raise ValueError(f"'weighting' must be a rule name or {{'callable': 'module:QualName'}}, got {stored!r}")

        observation_space = data.get("observation_space")
        self.observation_space = None if observation_space is None else _box_from_json(observation_space)

        records = data["members"]
        if not isinstance(records, list) or not records:
            raise ValueError("'members' must be a non-empty list")
        members = []
        for position, record in enumerate(records):
            kind = record["kind"]
            iteration = record["iteration"]
            if not isinstance(iteration, int) or isinstance(iteration, bool):
                raise ValueError(f"member {position} has iteration {iteration!r}, not an integer")
            weight = float(record["weight"])
            if position == 0:
                if kind != "uniform":
                    raise ValueError(f"member 0 must be the uniform initial member, got kind {kind!r}")
                seed = record["seed"]
                if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
                    raise ValueError(f"the uniform member's seed must be a non-negative integer, got {seed!r}")
                self.action_space = check_box(_box_from_json(record["action_space"]), "the uniform member")
                members.append(PoolMember(kind="uniform", iteration=iteration, weight=weight, seed=seed))
                continue
            if kind != "checkpoint":
                raise ValueError(f"member {position} has kind {kind!r}: members after the first are 'checkpoint'")
            if iteration <= members[-1].iteration:
                previous = members[-1].iteration
                raise ValueError(f"member iterations must increase, but member {position} has {iteration} after {previous}")
            path = record["path"]
            if not isinstance(path, str) or Path(path).is_absolute() or ".." in Path(path).parts:
                raise ValueError(f"member {position} has path {path!r}: checkpoint paths are relative to the pool directory")
            algorithm = record["algorithm"]
            if not isinstance(algorithm, str) or ":" not in algorithm:
                raise ValueError(f"member {position} has algorithm {algorithm!r}, not a 'module:QualName' string")
            digest = record["param_hash"]
            if not (isinstance(digest, str) and len(digest) == 64 and all(c in "0123456789abcdef" for c in digest)):
                raise ValueError(f"member {position} has param_hash {digest!r}, not a sha256 hex digest")
            member = PoolMember("checkpoint", iteration, weight, path=path, algorithm=algorithm, param_hash=digest)
            members.append(member)
        validate_weights([member.weight for member in members], f"member weights in {self.manifest_path}")
        self._members = members
        self._policies = {}

    @property
    def members(self) -> list[PoolMember]:
        """The members, the uniform initial member first (a copy: records are read-only)."""
        return list(self._members)

    @property
    def weights(self) -> np.ndarray:
        """The members' weights, in member order (a new array)."""
        return np.array([member.weight for member in self._members], dtype=np.float64)

    @property
    def latest(self) -> PoolMember:
        """The newest member (the uniform one while no best response has joined)."""
        return self._members[-1]

    @property
    def n_best_responses(self) -> int:
        """k: the number of best responses in the pool (every member but the initial one)."""
        return len(self._members) - 1

    def __len__(self) -> int:
        return len(self._members)

    def __getitem__(self, index: int) -> PoolMember:
        return self._members[index]

    def __repr__(self) -> str:
        rule = weighting_name(self.weighting) if self.weighting is not None else "<custom, not loaded>"
        return f"CheckpointPool({str(self.directory)!r}, agent={self.agent!r}, members={len(self)}, weighting={rule!r})"

    def policy(self, index: int) -> SupportsPredict:
        """
        The ``index``-th member as a policy (negative indices count from the end): the uniform policy for the
        initial member, otherwise the SB3 model, loaded with its class's ``load(path, device="cpu")`` on first use,
        after checking that its parameter hash is the manifest's, and cached. Loading leaves Python's, numpy's and
        torch's global RNG states as they were.

        :raises FileNotFoundError: if the checkpoint file is missing
        :raises CheckpointIntegrityError: if the file is not an SB3 zip, fails to load, or has other parameters
        """
        if not -len(self._members) <= index < len(self._members):
            raise IndexError(f"Pool of {self.agent!r} has {len(self._members)} members, no member {index}.")
        index %= len(self._members)
        if index not in self._policies:
            member = self._members[index]
            if member.kind == "uniform":
                self._policies[index] = UniformRandomPolicy(self.action_space, member.seed, self.observation_space)
            else:
                self._policies[index] = self._load_checkpoint(member)
        return self._policies[index]

    def _load_checkpoint(self, member: PoolMember) -> BaseAlgorithm:
        assert member.path is not None and member.algorithm is not None
        path = self.directory / member.path
        what = f"checkpoint of {self.agent!r} at iteration {member.iteration}"
        if not path.is_file():
            raise FileNotFoundError(f"The {what} is missing: {path} (listed in {self.manifest_path}).")
        if not zipfile.is_zipfile(path):
            raise CheckpointIntegrityError(f"The {what}, {path}, is not a zip archive: the file is corrupt.")
        try:
            algorithm_class = _import_class(member.algorithm)
        except (ImportError, AttributeError, ValueError) as error:
            raise CheckpointIntegrityError(
                f"The {what}, {path}, names the algorithm class {member.algorithm!r}, which cannot be imported ({error})."
            ) from error
        try:
            with _global_rngs_preserved():
                model = algorithm_class.load(path, device="cpu")
        except Exception as error:
            raise CheckpointIntegrityError(
                f"{algorithm_class.__name__}.load failed on the {what}, {path}: {type(error).__name__}: {error}"
            ) from error
        digest = parameter_hash(model)
        if digest != member.param_hash:
            raise CheckpointIntegrityError(
                f"The {what}, {path}, does not hold the parameters recorded in {self.manifest_path}: "
                f"parameter hash {digest} != {member.param_hash}. The file was replaced or modified after it was added."
            )
        return model

    def mixture(self, seed: int | None = None, n_best_responses: int | None = None, **kwargs: Any) -> MixturePolicy:
        """
        The average strategy: a :class:`~sb3_difffp.fictitious_play.mixture.MixturePolicy` over the members of
        non-zero weight, whose ``state`` holds pool member indices. Loads those members.

        :param seed: seed of the mixture's generator
        :param n_best_responses: the average strategy of an earlier iteration: the first ``n_best_responses``
            best responses and the uniform member, weighted by the pool's rule as they were then (default, or all the
            pool's best responses: now, with the stored weights, which a weighting callable needs no reopening for)
        :param kwargs: further arguments of ``MixturePolicy`` (``isolate_torch_rng``, ``observation_space``)
        """
        weights = self.weights
        if n_best_responses is not None and n_best_responses != self.n_best_responses:
            if not 0 <= n_best_responses <= self.n_best_responses:
                raise ValueError(
                    f"n_best_responses must be between 0 and {self.n_best_responses} (the pool's best responses), "
                    f"got {n_best_responses!r}."
                )
            if self.weighting is None:
                raise ValueError(
                    f"The pool at {self.directory} was built with the weighting callable {self._weighting_callable!r}: "
                    f"reopen it with CheckpointPool.load({str(self.directory)!r}, weighting=...) to rebuild past weights."
                )
            weights = fp_weights(self.weighting, int(n_best_responses))
        indices = np.flatnonzero(weights > 0)
        kwargs.setdefault("observation_space", self.observation_space)
        return MixturePolicy([self.policy(int(i)) for i in indices], weights[indices], seed=seed, member_ids=indices, **kwargs)

    # ----------------------------------------------------------------------------------------------- writing

    def add(self, model: BaseAlgorithm, iteration: int) -> PoolMember:
        """
        Save a best response into the pool and apply the FP update: the new member gets ``alpha_k`` (k best
        responses were in the pool before it) and every other weight is scaled by ``1 - alpha_k``.

        The checkpoint goes to ``iteration_{iteration:04d}.zip``, written under a temporary name and renamed into
        place; the manifest follows the same way. ``iteration`` must be larger than the latest member's. Adding the
        latest member's iteration again replaces that member (same weight, new file and hash): a resumed run may
        retrain and re-add the iteration it was killed in. A run killed between the checkpoint and the manifest
        left a file that the manifest does not list; adding that iteration again overwrites it.

        :param model: the trained SB3 algorithm (any ``BaseAlgorithm`` whose class can be imported by name)
        :param iteration: the FP iteration that computed it (>= 1; the uniform member is iteration 0)
        :return: the new member's record
        """
        if not isinstance(model, BaseAlgorithm):
            raise TypeError(f"CheckpointPool.add needs an SB3 algorithm (a BaseAlgorithm), got {type(model).__name__}.")
        if not isinstance(iteration, (int, np.integer)) or isinstance(iteration, bool):
            raise ValueError(f"iteration must be an integer, got {iteration!r}.")
        iteration = int(iteration)
        latest = self.latest
        replace = latest.kind == "checkpoint" and iteration == latest.iteration
        if not replace and iteration <= latest.iteration:
            raise ValueError(
                f"Cannot add iteration {iteration} to the pool of {self.agent!r}: iterations must be larger than the latest "
                f"member's ({latest.iteration}), or equal to it to replace the latest best response."
            )
        if self.weighting is None and not replace:
            raise ValueError(
                f"The pool at {self.directory} was built with the weighting callable {self._weighting_callable!r}, which "
                f"cannot be imported by name: reopen it with CheckpointPool.load({str(self.directory)!r}, weighting=...)."
            )
        algorithm = _class_path(type(model))
        try:
            importable = _import_class(algorithm) is type(model)
        except (ImportError, AttributeError, ValueError):
            importable = False
        if not importable:
            raise ValueError(
                f"The algorithm class {algorithm!r} cannot be imported by that name, so the pool could not load it back: "
                "define the class at the top level of an importable module."
            )

        # Everything that can refuse the model runs before anything is written.
        if replace:
            members = self._members[:-1]
            weight = latest.weight
        else:
            assert self.weighting is not None
            alpha = mixing_rate(self.weighting, self.n_best_responses)
            weights = mix_weights(self.weights, alpha)
            validate_weights(weights, f"weights of {self.agent!r} after adding iteration {iteration}")
            members = [dataclasses.replace(m, weight=float(w)) for m, w in zip(self._members, weights[:-1])]
            weight = float(weights[-1])
        digest = parameter_hash(model)
        filename = f"iteration_{iteration:04d}.zip"
        save_atomically(model, self.directory / filename)

        new = PoolMember(
            kind="checkpoint", iteration=iteration, weight=weight, path=filename, algorithm=algorithm, param_hash=digest
        )
        members = [*members, new]
        self._write_manifest(members)
        self._members = members
        self._policies.pop(len(members) - 1, None)
        return new

    def _manifest(self, members: list[PoolMember]) -> dict[str, Any]:
        if isinstance(self.weighting, str):
            weighting: Any = self.weighting
        elif self.weighting is None:
            weighting = {"callable": self._weighting_callable}
        else:
            rule = self.weighting
            weighting = {"callable": _class_path(rule) if hasattr(rule, "__qualname__") else repr(rule)}
        records = []
        for member in members:
            if member.kind == "uniform":
                record = {
                    "kind": "uniform",
                    "iteration": member.iteration,
                    "weight": member.weight,
                    "seed": member.seed,
                    "action_space": _box_to_json(self.action_space),
                }
            else:
                record = {
                    "kind": "checkpoint",
                    "iteration": member.iteration,
                    "weight": member.weight,
                    "path": member.path,
                    "algorithm": member.algorithm,
                    "param_hash": member.param_hash,
                }
            records.append(record)
        return {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "agent": self.agent,
            "weighting": weighting,
            "observation_space": None if self.observation_space is None else _box_to_json(self.observation_space),
            "members": records,
        }

    def _write_manifest(self, members: list[PoolMember]) -> None:
        assert all(math.isfinite(member.weight) for member in members)
        text = json.dumps(self._manifest(members), indent=2) + "\n"
        write_atomically(self.manifest_path, text.encode("utf-8"))
