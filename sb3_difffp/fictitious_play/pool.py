"""One player's average strategy on disk: the checkpoint pool.

Fictitious play (Algorithm 1 of the paper) keeps, per player, every best response computed so far; its average
strategy ``pi_k`` mixes them with the weights of the FP update (the rules are in
:mod:`~sb3_difffp.fictitious_play.weighting`). :class:`CheckpointPool` is that set of members in a directory:
a uniform-random initial member, which needs no file, and one saved policy per best response (its tensors in
safetensors and the arguments that rebuild it in JSON, :mod:`~sb3_difffp.fictitious_play.policy_files`), listed with
its weight and the sha256 of each file in a JSON manifest (its format and checks are in
:mod:`~sb3_difffp.fictitious_play.manifest`). It gives the average strategy as a
:class:`~sb3_difffp.fictitious_play.mixture.MixturePolicy`, now or as it was after any earlier iteration. Nothing is
unpickled: each file is read only after its digest matched the manifest's, the policy is built from allowlisted
classes, and its parameter hash is checked once it is loaded.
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

from sb3_difffp.common.io import write_atomically
from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.manifest import (
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    MANIFEST_VERSION,
    CheckpointIntegrityError,
    Manifest,
    ManifestError,
    PoolMember,
    decode_manifest,
    encode_manifest,
    parameter_hash,
    run_folder_of,
)
from sb3_difffp.fictitious_play.mixture import MixturePolicy, UniformRandomPolicy, check_box, validate_weights
from sb3_difffp.fictitious_play.payoffs import PAYOFFS_FILE, PayoffTable, PayoffTableError, uniform_id
from sb3_difffp.fictitious_play.policy_files import StoredPolicy, UntrustedClassError, trusted_names
from sb3_difffp.fictitious_play.seeding import SupportsPredict
from sb3_difffp.fictitious_play.weighting import (
    MixingRate,
    check_weighting,
    fp_weights,
    is_meta_solver,
    mix_weights,
    mixing_rate,
    weighting_name,
)

# The pool's public names, the manifest's among them: callers import them from here.
__all__ = [
    "MANIFEST_FORMAT",
    "MANIFEST_NAME",
    "MANIFEST_VERSION",
    "CheckpointIntegrityError",
    "CheckpointPool",
    "ManifestError",
    "PoolMember",
    "StoredPolicy",
    "UntrustedClassError",
    "parameter_hash",
    "write_atomically",
]


class CheckpointPool:
    """
    The members of ONE player's average strategy (Algorithm 1 of the paper), stored in a directory.

    A new pool holds only the initial member: a seeded :class:`~sb3_difffp.fictitious_play.mixture.UniformRandomPolicy`
    of weight 1, which needs no file. Every :meth:`add` saves a best response's policy and applies the FP update
    ``pi_{k+1} = (1 - alpha_k) pi_k + alpha_k BR_{k+1}`` with ``alpha_k`` from the weighting rule. Policies are rebuilt
    lazily (on CPU) by :meth:`policy`, each file checked against its digest before it is read and the parameters
    against their hash after, and cached.

    The manifest, ``directory/manifest.json``::

        {"format": "sb3_difffp.CheckpointPool", "version": 2, "agent": "player_0",
         "weighting": "linear",                       # or {"callable": "module:QualName"}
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
    :param weighting: ``"fictitious"``, ``"linear"``, ``"self_play"`` or a callable ``alpha(k)``; or ``"nash"``, whose
        weights are solved from ``payoffs`` whenever they are needed (the manifest's copy is not read)
    :param seed: seed of the uniform member
    :param observation_space: the player's observation space, if a Box: lets the uniform member tell a single
        observation from a batch by SB3's rule (without it, arrays of two or more dimensions are batches)
    :param trust_classes: ``"module:QualName"`` names of classes its members may name besides the allowlists (the
        learner classes of the caller's own, as :meth:`load` takes them)
    :param payoffs: with ``weighting="nash"``, the run's payoff table (:class:`~sb3_difffp.fictitious_play.payoffs.
        PayoffTable`), which lists the pool's members as they join
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        agent: str,
        action_space: spaces.Box,
        weighting: str | MixingRate = "fictitious",
        seed: int = 0,
        observation_space: spaces.Box | None = None,
        trust_classes: Iterable[str] | None = None,
        payoffs: PayoffTable | None = None,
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
        check_weighting(weighting)
        if is_meta_solver(weighting) and payoffs is None:
            raise ValueError(f"weighting={weighting!r} needs the run's payoff table: pass payoffs=PayoffTable(...).")
        self.agent = agent
        self.action_space = check_box(action_space, "CheckpointPool (its uniform initial member)")
        self.observation_space = observation_space
        self.weighting: str | MixingRate | None = weighting
        self._weighting_callable: str | None = None
        self._members = [PoolMember(kind="uniform", iteration=0, weight=1.0, seed=int(seed))]
        self._policies: dict[int, SupportsPredict] = {}
        self._trusted: frozenset[str] | bool = trusted_names(trust_classes, False)
        self.payoffs = payoffs if is_meta_solver(weighting) else None
        if self.payoffs is not None and self.payoffs.register(agent, 0, uniform_id(seed)):
            self.payoffs.save()
        self.directory.mkdir(parents=True, exist_ok=True)
        self._write_manifest(self._members)

    # ----------------------------------------------------------------------------------------------- reading

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike,
        weighting: str | MixingRate | None = None,
        trust_classes: Iterable[str] | None = None,
        trusted: bool = False,
        payoffs: PayoffTable | None = None,
    ) -> "CheckpointPool":
        """
        Reopen a pool from ``directory/manifest.json``. Checkpoints are not read until :meth:`policy` needs them.

        :param directory: the pool's directory
        :param weighting: needed only to :meth:`add` to a pool whose rule was a callable that cannot be imported
            by name (a lambda, a closure); a named rule must match the manifest's
        :param trust_classes: ``"module:QualName"`` names of policy, algorithm or argument classes to accept besides
            the allowlists of :mod:`~sb3_difffp.fictitious_play.policy_files` (importing a class runs its module)
        :param trusted: accept any class the files name: only for a pool you trust
        :param payoffs: for a ``"nash"`` pool, the payoff table its weights are solved from (default: the run folder's
            ``payoffs.json``, read and checked against the pool's members)
        :raises FileNotFoundError: if there is no manifest
        :raises ManifestError: if the manifest is not valid JSON or not a valid pool
        """
        if weighting is not None:
            check_weighting(weighting)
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
        pool._trusted = trusted_names(trust_classes, trusted)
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
        pool.payoffs = None
        if is_meta_solver(pool.weighting):
            pool.payoffs = payoffs if payoffs is not None else pool._run_payoffs()
        # A table the caller gives may still be filled (a run whose table was lost plays its pairs again): it must
        # list the pool's members, and the weights are solved when they are used.
        pool.check_weights(solve=payoffs is None)
        return pool

    def _run_payoffs(self) -> PayoffTable:
        path = run_folder_of(self.directory) / PAYOFFS_FILE
        try:
            return PayoffTable.load(path)
        except FileNotFoundError as error:
            raise ManifestError(
                f"The pool at {self.directory} is weighted by {self.weighting!r}, whose weights are solved from the run's "
                f"payoff table, but there is no {path}."
            ) from error

    def member_ids(self) -> list[str]:
        """The members' names in a payoff table: ``"uniform:<seed>"`` for the initial member, else the parameter hash."""
        return [uniform_id(m.seed or 0) if m.kind == "uniform" else str(m.param_hash) for m in self._members]

    def check_weights(self, solve: bool = True) -> None:
        """
        Refuse weights that are not the weighting rule's for this many best responses: the weights are recomputed
        from the rule (``fp_weights``), not trusted from the manifest. A pool whose rule is a callable that cannot be
        imported by name, reopened without ``weighting=``, is not checked (its rule is unknown).

        A ``"nash"`` pool's weights are solved from the payoff table instead (never read from the manifest): the table
        must list the pool's members in order, and (with ``solve``) have played their pairs.

        :raises ManifestError: naming the manifest, with the weights it holds and the rule's
        """
        if self.weighting is None:
            return
        if self.payoffs is not None:
            try:
                self.payoffs.check_pool(self.agent, self.member_ids())
                if solve:
                    self.payoffs.nash_weights(self.agent, self.n_best_responses)
            except PayoffTableError as error:
                raise ManifestError(
                    f"The weights of the pool manifest {self.manifest_path} cannot be solved: {error}"
                ) from error
            return
        expected = fp_weights(self.weighting, self.n_best_responses)
        if not np.allclose(self.weights, expected, rtol=1e-9, atol=1e-12):
            found = np.array2string(self.weights, separator=", ", precision=6)
            rule = np.array2string(expected, separator=", ", precision=6)
            raise ManifestError(
                f"Pool manifest {self.manifest_path} has the member weights {found}, not those of the weighting rule "
                f"{weighting_name(self.weighting)} after {self.n_best_responses} best responses, {rule}: the manifest "
                "was changed after the run wrote it."
            )

    def _restore(self, data: Any) -> None:
        manifest = decode_manifest(data, self.manifest_path, self._trusted)
        self.agent = manifest.agent
        self.weighting = manifest.weighting
        self._weighting_callable = manifest.weighting_callable
        self.observation_space = manifest.observation_space
        self.action_space = manifest.action_space
        self._members = manifest.members
        self._policies = {}

    @property
    def members(self) -> list[PoolMember]:
        """The members, the uniform initial member first (a copy: records are read-only)."""
        if self.payoffs is None:
            return list(self._members)
        return [dataclasses.replace(m, weight=float(w)) for m, w in zip(self._members, self.weights)]

    @property
    def iterations(self) -> list[int]:
        """The members' iterations, in member order (0 for the initial member)."""
        return [member.iteration for member in self._members]

    @property
    def weights(self) -> np.ndarray:
        """The members' weights, in member order (a new array): for ``"nash"``, solved from the payoff table now."""
        if self.payoffs is not None:
            return self.payoffs.nash_weights(self.agent, self.n_best_responses)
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
        initial member, otherwise a :class:`~sb3_difffp.fictitious_play.policy_files.StoredPolicy` rebuilt on first
        use (on CPU) from its files, each checked against the manifest's digest before it is read, then its parameter
        hash against the manifest's, and cached. It acts as the algorithm that trained it did. Loading leaves
        Python's, numpy's and torch's global RNG states as they were.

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

    def weights_after(self, n_best_responses: int) -> np.ndarray:
        """
        The weights of the initial member and the first ``n_best_responses`` best responses, by the pool's rule: the
        average strategy after that many iterations (all members' weights, zeros included).
        """
        if self.payoffs is not None:
            return self.payoffs.nash_weights(self.agent, n_best_responses)
        assert self.weighting is not None
        return fp_weights(self.weighting, n_best_responses)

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
            weights = self.weights_after(int(n_best_responses))
        indices = np.flatnonzero(weights > 0)
        kwargs.setdefault("observation_space", self.observation_space)
        return MixturePolicy([self.policy(int(i)) for i in indices], weights[indices], seed=seed, member_ids=indices, **kwargs)

    # ----------------------------------------------------------------------------------------------- writing

    def add(self, model: BaseAlgorithm | StoredPolicy, iteration: int) -> PoolMember:
        """
        Save a best response into the pool and apply the FP update: the new member gets ``alpha_k`` (k best
        responses were in the pool before it) and every other weight is scaled by ``1 - alpha_k``.

        The policy goes to ``iteration_{iteration:04d}.safetensors`` and ``iteration_{iteration:04d}.json``, each
        written under a temporary name and renamed into place; the manifest, with their digests, follows the same way.
        ``iteration`` must be larger than the latest member's. Adding the latest member's iteration again replaces that
        member (same weight, new files and hash): a resumed run may retrain and re-add the iteration it was killed in. A
        run killed between the files and the manifest left files that the manifest does not list (never read); adding
        that iteration again overwrites them.

        :param model: the trained SB3 algorithm, or a policy rebuilt from a best response's files (its policy class must
            be one the pool rebuilds: see :mod:`~sb3_difffp.fictitious_play.policy_files`)
        :param iteration: the FP iteration that computed it (>= 1; the uniform member is iteration 0)
        :return: the new member's record
        """
        if not isinstance(model, (BaseAlgorithm, StoredPolicy)):
            raise TypeError(
                f"CheckpointPool.add needs an SB3 algorithm (a BaseAlgorithm) or a StoredPolicy, got {type(model).__name__}."
            )
        if not is_int(iteration):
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
        policy = StoredPolicy.of(model)
        encoded = policy.encode()  # refuses what could not be stored as JSON
        try:
            rebuilt = StoredPolicy.from_bytes(*encoded, "the new member's weights", "its arguments", self._trusted)
        except UntrustedClassError as error:
            raise ValueError(f"The pool of {self.agent!r} could not load this best response back: {error}") from error
        digest = parameter_hash(policy)
        if parameter_hash(rebuilt) != digest:
            raise ValueError(f"The policy of {policy.arguments.policy_class} does not rebuild with the same parameters.")

        # Everything that can refuse the model runs before anything is written.
        if self.payoffs is not None:
            position = len(self._members) - 1 if replace else len(self._members)
            listed = self.payoffs.members[self.agent]
            if position >= len(listed) or listed[position] != digest:
                raise ValueError(
                    f"The payoff table {self.payoffs.path} does not list this best response as {self.agent!r}'s member "
                    f"{position}: register it and play its pairs first (PayoffTable.register, PayoffTable.play), as "
                    "FictitiousPlay does."
                )
            weights = self.payoffs.nash_weights(self.agent, position)  # refuses pairs not played
            members = [dataclasses.replace(m, weight=float(w)) for m, w in zip(self._members[:position], weights[:-1])]
            weight = float(weights[-1])
        elif replace:
            members = self._members[:-1]
            weight = latest.weight
        else:
            assert self.weighting is not None
            alpha = mixing_rate(self.weighting, self.n_best_responses)
            weights = mix_weights(self.weights, alpha)
            validate_weights(weights, f"weights of {self.agent!r} after adding iteration {iteration}")
            members = [dataclasses.replace(m, weight=float(w)) for m, w in zip(self._members, weights[:-1])]
            weight = float(weights[-1])
        files = policy.save(self.directory, f"iteration_{iteration:04d}", encoded)
        new = PoolMember(
            kind="checkpoint",
            iteration=iteration,
            weight=weight,
            path=files["weights"],
            algorithm=policy.algorithm,
            param_hash=digest,
            arguments=files["arguments"],
            weights_sha256=files["weights_sha256"],
            arguments_sha256=files["arguments_sha256"],
        )
        members = [*members, new]
        self._write_manifest(members)
        self._members = members
        self._policies.pop(len(members) - 1, None)
        return new

    def _manifest(self, members: list[PoolMember]) -> dict[str, Any]:
        manifest = Manifest(
            self.agent, self.weighting, self._weighting_callable, self.observation_space, self.action_space, members
        )
        return encode_manifest(manifest)

    def write_weights(self) -> None:
        """Rewrite the manifest with the weights as they are now: a ``"nash"`` pool's change as the other pool grows
        (the manifest's copy is for readers; the weights are solved from the payoff table whenever they are used)."""
        members = self.members
        if [m.weight for m in members] != [m.weight for m in self._members]:
            self._members = members
            self._write_manifest(members)

    def _write_manifest(self, members: list[PoolMember]) -> None:
        assert all(math.isfinite(member.weight) for member in members)
        text = json.dumps(self._manifest(members), indent=2) + "\n"
        write_atomically(self.manifest_path, text.encode("utf-8"))
