"""One player's pool on disk: its members' files and the manifest that lists them with their weights and digests.

:class:`StoredPool` is a directory of checkpoints: a uniform-random initial member, which needs no file, and one saved
policy per best response (its tensors in safetensors and the arguments that rebuild it in JSON,
:mod:`~sb3_difffp.store.policy_files`), listed with its weight and the sha256 of each file in a JSON manifest (its
format and checks are in :mod:`~sb3_difffp.store.manifest`). It stores the weights it is handed and knows no rule:
the weights of an average strategy are the meta-solvers' (:mod:`~sb3_difffp.fictitious_play.meta_solvers`), and
:class:`~sb3_difffp.fictitious_play.pool.CheckpointPool` is this pool with its rule. Nothing is unpickled: each file
is read only after its digest matched the manifest's, the policy is built from allowlisted classes, and its parameter
hash is checked once it is loaded.
"""

import dataclasses
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.io import DamagedFileError, make_folders, one_line, read_json, write_atomically
from sb3_difffp.common.predict import SupportsPredict
from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.common.validation import check_box, is_int, validate_weights
from sb3_difffp.store.inert import CheckpointIntegrityError
from sb3_difffp.store.manifest import (
    MANIFEST_NAME,
    Manifest,
    ManifestError,
    PoolMember,
    decode_manifest,
    encode_manifest,
    parameter_hash,
)
from sb3_difffp.store.policy_files import StoredPolicy, UntrustedClassError, trusted_names


def uniform_id(seed: int) -> str:
    """The name of a uniform initial member in a payoff table: its seed (it has no parameters to hash)."""
    return f"uniform:{int(seed)}"


class StoredPool:
    """
    The members of ONE player's pool, stored in a directory, with the weights the caller gives them.

    A new pool holds only the initial member: a seeded :class:`~sb3_difffp.common.uniform.UniformRandomPolicy` of
    weight 1, which needs no file. :meth:`add` saves a policy with the weights of every member after it joined;
    :meth:`write_weights` records new weights. Policies are rebuilt lazily (on CPU) by :meth:`policy`, each file
    checked against its digest before it is read and the parameters against their hash after, and cached.

    The manifest, ``directory/manifest.json``::

        {"format": "sb3_difffp.CheckpointPool", "version": 2, "agent": "player_0",
         "weighting": "linear",                       # or {"callable": "module:QualName"}: the rule, as a label
         "observation_space": null,                   # or a Box: {"low", "high", "shape", "dtype"}
         "members": [
           {"kind": "uniform", "iteration": 0, "weight": 0.0, "seed": 0, "action_space": {Box}},
           {"kind": "checkpoint", "iteration": 1, "weight": 1.0, "algorithm": "stable_baselines3.sac.sac:SAC",
            "param_hash": "<sha256 hex>",              # of the policy's tensors, checked after loading
            "weights": "iteration_0001.safetensors", "weights_sha256": "<sha256 hex of the file>",
            "arguments": "iteration_0001.json", "arguments_sha256": "<sha256 hex of the file>"}]}

    One process writes a pool; any number may read it (the manifest is replaced atomically).

    :param directory: where the checkpoints and the manifest go (created if needed; must not hold a manifest yet:
        reopen an existing pool with :meth:`load`)
    :param agent: the player whose strategy this is (recorded in the manifest)
    :param action_space: the player's Box action space, with finite bounds (the uniform member samples it)
    :param rule: the weighting rule's label, recorded in the manifest (a name or ``{"callable": ...}``)
    :param seed: seed of the uniform member
    :param observation_space: the player's observation space, if a Box: lets the uniform member tell a single
        observation from a batch by SB3's rule (without it, arrays of two or more dimensions are batches)
    :param trust_classes: ``"module:QualName"`` names of classes its members may name besides the allowlists
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        agent: str,
        action_space: spaces.Box,
        rule: str | dict[str, str],
        seed: int = 0,
        observation_space: spaces.Box | None = None,
        trust_classes: Iterable[str] | None = None,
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
        if not is_int(seed, 0):
            raise ValueError(f"seed must be a non-negative integer (the uniform member's seed), got {seed!r}.")
        if observation_space is not None and not isinstance(observation_space, spaces.Box):
            raise ValueError(
                "observation_space must be a gymnasium.spaces.Box or None (the manifest stores Box bounds), "
                f"got {observation_space!r}."
            )
        self.agent = agent
        self.action_space = check_box(action_space, "CheckpointPool (its uniform initial member)")
        self.observation_space = observation_space
        self.rule = rule
        self._members = [PoolMember(kind="uniform", iteration=0, weight=1.0, seed=int(seed))]
        self._policies: dict[int, SupportsPredict] = {}
        self._trusted: frozenset[str] | bool = trusted_names(trust_classes, False)

    def create(self) -> None:
        """Make the directory and write the new pool's manifest."""
        make_folders(self.directory)  # in a run folder, without following a link put in place of pools/
        self._write_manifest(self._members)

    @classmethod
    def read(cls, directory: str | os.PathLike, trust_classes: Iterable[str] | None = None, trusted: bool = False) -> Any:
        """
        Reopen a pool from ``directory/manifest.json``, as the manifest says (its weights as stored). Checkpoints are
        not read until :meth:`policy` needs them.

        :param directory: the pool's directory
        :param trust_classes: ``"module:QualName"`` names of policy, algorithm or argument classes to accept besides
            the allowlists of :mod:`~sb3_difffp.store.policy_files` (importing a class runs its module)
        :param trusted: accept any class the files name: only for a pool you trust
        :raises FileNotFoundError: if there is no manifest
        :raises ManifestError: if the manifest is not a regular file, not valid JSON (or too large, or too deep) or not
            a valid pool
        """
        directory = Path(directory)
        manifest_path = directory / MANIFEST_NAME
        try:
            data = read_json(manifest_path)
        except FileNotFoundError:
            raise FileNotFoundError(
                f"No pool manifest at {manifest_path}: is {str(directory)!r} a CheckpointPool directory?"
            ) from None
        except DamagedFileError as error:
            raise ManifestError(f"Pool manifest {error}") from error
        pool = cls.__new__(cls)
        pool.directory = directory
        pool.manifest_path = manifest_path
        pool._trusted = trusted_names(trust_classes, trusted)
        try:
            manifest = decode_manifest(data, manifest_path)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError, MemoryError) as error:
            what = f"missing entry {error}" if isinstance(error, KeyError) else one_line(error)
            raise ManifestError(f"Pool manifest {manifest_path} is invalid: {what}.") from error
        pool.agent = manifest.agent
        pool.rule = manifest.rule
        pool.observation_space = manifest.observation_space
        pool.action_space = manifest.action_space
        pool._members = manifest.members
        pool._policies = {}
        return pool

    # ----------------------------------------------------------------------------------------------- reading

    def member_ids(self) -> list[str]:
        """The members' names in a payoff table: ``"uniform:<seed>"`` for the initial member, else the parameter hash."""
        return [uniform_id(m.seed or 0) if m.kind == "uniform" else str(m.param_hash) for m in self._members]

    @property
    def stored_members(self) -> list[PoolMember]:
        """The members as the manifest lists them, the uniform initial member first (a copy: records are read-only)."""
        return list(self._members)

    @property
    def stored_weights(self) -> np.ndarray:
        """The members' weights as the manifest lists them, in member order (a new array)."""
        return np.array([member.weight for member in self._members], dtype=np.float64)

    @property
    def iterations(self) -> list[int]:
        """The members' iterations, in member order (0 for the initial member)."""
        return [member.iteration for member in self._members]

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

    def policy(self, index: int) -> SupportsPredict:
        """
        The ``index``-th member as a policy (negative indices count from the end): the uniform policy for the
        initial member, otherwise a :class:`~sb3_difffp.store.policy_files.StoredPolicy` rebuilt on first use (on
        CPU) from its files, each checked against the manifest's digest before it is read, then its parameter hash
        against the manifest's, and cached. It acts as the algorithm that trained it did. Loading leaves Python's,
        numpy's and torch's global RNG states as they were.

        :raises FileNotFoundError: if a checkpoint file is missing
        :raises CheckpointIntegrityError: naming the file, if its bytes are not the recorded ones, it names a class
            outside the allowlist (:class:`UntrustedClassError`), it does not rebuild a policy, or the policy has other
            parameters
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

    def _load_checkpoint(self, member: PoolMember) -> StoredPolicy:
        assert member.path is not None and member.algorithm is not None
        what = f"checkpoint of {self.agent!r} at iteration {member.iteration}"
        try:
            policy = StoredPolicy.load(self.directory, member.files, str(self.manifest_path), self._trusted)
        except FileNotFoundError as error:
            raise FileNotFoundError(f"The {what} is missing: {error}") from error
        except CheckpointIntegrityError as error:
            raise type(error)(f"The {what} is refused: {error}") from error
        digest = parameter_hash(policy)
        if digest != member.param_hash:
            raise CheckpointIntegrityError(
                f"The {what}, {self.directory / member.path}, does not hold the parameters recorded in {self.manifest_path}: "
                f"parameter hash {digest} != {member.param_hash}."
            )
        return policy

    # ----------------------------------------------------------------------------------------------- writing

    def replaces(self, iteration: int) -> bool:
        """
        Whether adding ``iteration`` replaces the latest member (a resumed run re-adds the iteration it was killed
        in), else appends; refuses an iteration below the latest member's.
        """
        if not is_int(iteration):
            raise ValueError(f"iteration must be an integer, got {iteration!r}.")
        latest = self.latest
        replace = latest.kind == "checkpoint" and iteration == latest.iteration
        if not replace and iteration <= latest.iteration:
            raise ValueError(
                f"Cannot add iteration {iteration} to the pool of {self.agent!r}: iterations must be larger than the latest "
                f"member's ({latest.iteration}), or equal to it to replace the latest best response."
            )
        return replace

    def encode(self, model: BaseAlgorithm | StoredPolicy) -> tuple[StoredPolicy, tuple[bytes, bytes], str]:
        """
        The policy of ``model`` as the pool would store it: the policy, its two files' bytes and its parameter hash,
        after checking that it rebuilds from those bytes with the same parameters. Writes nothing.

        :raises TypeError: for anything but an SB3 algorithm or a StoredPolicy
        :raises ValueError: if the pool could not load it back
        """
        if not isinstance(model, (BaseAlgorithm, StoredPolicy)):
            raise TypeError(
                f"CheckpointPool.add needs an SB3 algorithm (a BaseAlgorithm) or a StoredPolicy, got {type(model).__name__}."
            )
        policy = StoredPolicy.of(model)
        encoded = policy.encode()  # refuses what could not be stored as JSON
        try:
            rebuilt = StoredPolicy.from_bytes(*encoded, "the new member's weights", "its arguments", self._trusted)
        except UntrustedClassError as error:
            raise ValueError(f"The pool of {self.agent!r} could not load this best response back: {error}") from error
        digest = parameter_hash(policy)
        if parameter_hash(rebuilt) != digest:
            raise ValueError(f"The policy of {policy.arguments.policy_class} does not rebuild with the same parameters.")
        return policy, encoded, digest

    def add(self, model: BaseAlgorithm | StoredPolicy, iteration: int, weights: Any, encoded: Any = None) -> PoolMember:
        """
        Save a policy into the pool as member ``iteration``, with ``weights`` for every member after it joined.

        The policy goes to ``iteration_{iteration:04d}.safetensors`` and ``iteration_{iteration:04d}.json``, each
        written under a temporary name and renamed into place; the manifest, with their digests, follows the same way.
        ``iteration`` must be larger than the latest member's; the latest member's iteration again replaces that member
        (:meth:`replaces`). A run killed between the files and the manifest left files that the manifest does not list
        (never read); adding that iteration again overwrites them.

        :param model: the trained SB3 algorithm, or a policy rebuilt from a best response's files
        :param iteration: the iteration that computed it (>= 1; the uniform member is iteration 0)
        :param weights: the weights of every member once it has joined, in member order
        :param encoded: what :meth:`encode` returned for ``model``, if the caller has it already
        :return: the new member's record
        """
        replace = self.replaces(iteration)
        position = len(self._members) - 1 if replace else len(self._members)
        policy, data, digest = self.encode(model) if encoded is None else encoded
        weights = validate_weights(weights, f"weights of {self.agent!r} after adding iteration {iteration}")
        if len(weights) != position + 1:
            raise ValueError(f"{position + 1} weights are needed once iteration {iteration} joins, got {len(weights)}.")
        files = policy.save(self.directory, f"iteration_{int(iteration):04d}", data)
        new = PoolMember(
            kind="checkpoint",
            iteration=int(iteration),
            weight=float(weights[-1]),
            path=files["weights"],
            algorithm=policy.algorithm,
            param_hash=digest,
            arguments=files["arguments"],
            weights_sha256=files["weights_sha256"],
            arguments_sha256=files["arguments_sha256"],
        )
        members = [*(dataclasses.replace(m, weight=float(w)) for m, w in zip(self._members[:position], weights[:-1])), new]
        self._write_manifest(members)
        self._members = members
        self._policies.pop(len(members) - 1, None)
        return new

    def write_weights(self, weights: Any) -> None:
        """Record the members' weights as they are now (rewrites the manifest only if they changed)."""
        weights = validate_weights(weights, f"weights of {self.agent!r}")
        if len(weights) != len(self._members):
            raise ValueError(f"The pool of {self.agent!r} has {len(self._members)} members, got {len(weights)} weights.")
        if list(weights) != [m.weight for m in self._members]:
            members = [dataclasses.replace(m, weight=float(w)) for m, w in zip(self._members, weights)]
            self._write_manifest(members)
            self._members = members

    def _write_manifest(self, members: list[PoolMember]) -> None:
        assert all(math.isfinite(member.weight) for member in members)
        manifest = Manifest(self.agent, self.rule, self.observation_space, self.action_space, members)
        text = json.dumps(encode_manifest(manifest), indent=2) + "\n"
        write_atomically(self.manifest_path, text.encode("utf-8"))
