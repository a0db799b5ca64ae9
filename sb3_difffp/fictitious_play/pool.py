"""One player's average strategy: the checkpoint pool, with the meta-solver that weights it.

Fictitious play (Algorithm 1 of the paper) keeps, per player, every best response computed so far; its average
strategy ``pi_k`` mixes them with the weights of a meta-solver (:mod:`~sb3_difffp.fictitious_play.meta_solvers`).
:class:`CheckpointPool` is that pool: the members on disk (:class:`~sb3_difffp.store.pool.StoredPool`, which stores
the weights it is handed) and the rule that gives their weights, checked whenever a pool is opened. It gives the
average strategy as a :class:`~sb3_difffp.fictitious_play.mixture.MixturePolicy`, now or as it was after any earlier
iteration.
"""

import contextlib
import dataclasses
import os
from collections.abc import Iterable
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.imports import import_object, import_registered
from sb3_difffp.common.io import quote
from sb3_difffp.fictitious_play.meta_solvers import MetaSolver, MixingRate, check_weighting, meta_solver, weighting_name
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.store.layout import payoffs_file_of
from sb3_difffp.store.manifest import ManifestError, PoolMember
from sb3_difffp.store.payoff_file import PayoffTableError
from sb3_difffp.store.policy_files import StoredPolicy
from sb3_difffp.store.pool import StoredPool, uniform_id


class CheckpointPool(StoredPool):
    """
    The members of ONE player's average strategy (Algorithm 1 of the paper), stored in a directory, weighted by a rule.

    A new pool holds only the initial member: a seeded :class:`~sb3_difffp.common.uniform.UniformRandomPolicy` of
    weight 1, which needs no file. Every :meth:`add` saves a best response's policy and applies the FP update
    ``pi_{k+1} = (1 - alpha_k) pi_k + alpha_k BR_{k+1}`` with ``alpha_k`` from the weighting rule, or, with a
    meta-solver (``"nash"``, ``"prd"``, ``"cce"``), the player's meta-strategy in the meta-game. Members are rebuilt
    lazily and verified (:meth:`~sb3_difffp.store.pool.StoredPool.policy`); the manifest's format is
    :class:`~sb3_difffp.store.pool.StoredPool`'s.

    :param directory: where the checkpoints and the manifest go (created if needed; must not hold a manifest yet:
        reopen an existing pool with :meth:`load`)
    :param agent: the player whose strategy this is (recorded in the manifest)
    :param action_space: the player's Box action space, with finite bounds (the uniform member samples it)
    :param weighting: ``"fictitious"``, ``"linear"``, ``"self_play"`` or a callable ``alpha(k)``; or a meta-solver
        (``"nash"``, ``"prd"``, ``"cce"``, or a :class:`~sb3_difffp.fictitious_play.meta_solvers.PayoffSolver` with
        options), whose weights are solved from ``payoffs`` whenever they are needed (the manifest's copy is not read)
    :param seed: seed of the uniform member
    :param observation_space: the player's observation space, if a Box: lets the uniform member tell a single
        observation from a batch by SB3's rule (without it, arrays of two or more dimensions are batches)
    :param trust_classes: ``"module:QualName"`` names of classes its members may name besides the allowlists (the
        learner classes of the caller's own, as :meth:`load` takes them)
    :param payoffs: with a meta-solver, the run's payoff table (:class:`~sb3_difffp.fictitious_play.payoffs.
        PayoffTable`), which lists the pool's members as they join
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        agent: str,
        action_space: spaces.Box,
        weighting: str | MixingRate | MetaSolver = "fictitious",
        seed: int = 0,
        observation_space: spaces.Box | None = None,
        trust_classes: Iterable[str] | None = None,
        payoffs: PayoffTable | None = None,
    ):
        solver = meta_solver(weighting, payoffs)  # refuses an unknown rule before anything is made
        if solver.uses_payoffs and payoffs is None:
            raise ValueError(f"weighting={solver.label!r} needs the run's payoff table: pass payoffs=PayoffTable(...).")
        super().__init__(directory, agent, action_space, solver.label, seed, observation_space, trust_classes)
        self.weighting: str | MixingRate | None = solver.weighting
        self.solver: MetaSolver | None = solver
        if solver.uses_payoffs and self.payoffs.register(agent, 0, uniform_id(seed)):
            self.payoffs.save()
        self.create()

    @property
    def payoffs(self) -> PayoffTable | None:
        """The payoff table a meta-solver's pool's weights are solved from (None for a mixing rate)."""
        return getattr(self.solver, "payoffs", None)

    @payoffs.setter
    def payoffs(self, table: PayoffTable) -> None:
        # A reopened run reads its table again: a meta-solver's pool solves its weights from the table read now.
        assert self.solver is not None and self.solver.uses_payoffs
        self.solver = meta_solver(self.solver, table)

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
        Reopen a pool from ``directory/manifest.json``, its weights checked against its rule. Checkpoints are not read
        until :meth:`policy` needs them.

        A rule stored as ``{"callable": "module:QualName"}`` is imported (which runs its module) only if that name is
        trusted (``trust_classes`` or ``trusted``); otherwise the pool keeps the name and no rule, as for a lambda,
        and its owner passes the callable itself (``weighting=``).

        :param directory: the pool's directory
        :param weighting: needed only to :meth:`add` to a pool whose rule was a callable that cannot be imported
            by name (a lambda, a closure); a named rule must match the manifest's
        :param trust_classes: ``"module:QualName"`` names of policy, algorithm or argument classes to accept besides
            the allowlists of :mod:`~sb3_difffp.store.policy_files` (importing a class runs its module)
        :param trusted: accept any class the files name: only for a pool you trust
        :param payoffs: for a meta-solver's pool, the payoff table its weights are solved from (default: the run folder's
            ``payoffs.json``, read and checked against the pool's members)
        :raises FileNotFoundError: if there is no manifest
        :raises ManifestError: if the manifest is not valid JSON or not a valid pool
        """
        if weighting is not None:
            check_weighting(weighting)
        pool = cls.read(directory, trust_classes, trusted)
        stored = pool._rule_of_manifest()
        if weighting is not None:
            if isinstance(weighting, str) and not isinstance(pool.rule, str):  # a named rule where a callable is
                raise ManifestError(
                    f"The pool manifest {pool.manifest_path} has the weighting {quote(pool.rule)}, not the run's "
                    f"{weighting!r}: the manifest was changed after the run wrote it."
                )
            if isinstance(stored, str) and weighting != stored:
                raise ValueError(
                    f"The pool at {pool.directory} uses weighting {stored!r}: reopen it with weighting=None "
                    f"or {stored!r}, not {weighting!r}."
                )
            stored = weighting
        pool.weighting = stored
        pool.solver = None
        if stored is not None:
            solver = meta_solver(stored)
            if solver.uses_payoffs:  # solved from the run's table: the one given, or the run folder's
                solver = meta_solver(solver, payoffs if payoffs is not None else pool._run_payoffs())
            pool.solver = solver
        # A table the caller gives may still be filled (a run whose table was lost plays its pairs again): it must
        # list the pool's members, and the weights are solved when they are used.
        pool.check_weights(solve=payoffs is None)
        return pool

    def _rule_of_manifest(self) -> str | MixingRate | None:
        """The manifest's rule: a known name, a trusted callable imported by name, or None (a callable not imported)."""
        if isinstance(self.rule, str):
            try:
                check_weighting(self.rule)
            except ValueError as error:
                raise ManifestError(f"Pool manifest {self.manifest_path} is invalid: {error}") from error
            return self.rule
        name = self.rule["callable"]
        # Importing the name runs its module, so a name read from a file is imported only if the reader trusts the
        # whole folder or listed that exact name; the rule is called with iteration numbers, so a class (a trusted
        # learner or policy, say) is not taken for one.
        trusts_all = self._trusted is True
        if not (trusts_all or (self._trusted is not False and name in self._trusted)):
            return None
        with contextlib.suppress(Exception):
            obj = import_object(name) if trusts_all else import_registered(name, self._trusted)  # type: ignore[arg-type]
            return obj if callable(obj) and not isinstance(obj, type) else None
        return None

    def _run_payoffs(self) -> PayoffTable:
        path = payoffs_file_of(self.directory)
        try:
            return PayoffTable.load(path)
        except FileNotFoundError as error:
            raise ManifestError(
                f"The pool at {self.directory} is weighted by {self.weighting!r}, whose weights are solved from the run's "
                f"payoff table, but there is no {path}."
            ) from error

    def check_weights(self, solve: bool = True) -> None:
        """
        Refuse weights that are not the weighting rule's for this many best responses: the weights are recomputed
        from the rule, not trusted from the manifest. A pool whose rule is a callable that cannot be imported by name,
        reopened without ``weighting=``, is not checked (its rule is unknown).

        A meta-solver's pool's weights are solved from the payoff table instead (never read from the manifest): the table
        must list the pool's members in order, and (with ``solve``) have played their pairs.

        :raises ManifestError: naming the manifest, with the weights it holds and the rule's
        """
        if self.solver is None:
            return
        if self.payoffs is not None:
            try:
                self.payoffs.check_pool(self.agent, self.member_ids())
                if solve:
                    self.solver.weights(self.agent, self.n_best_responses)
            except PayoffTableError as error:
                raise ManifestError(
                    f"The weights of the pool manifest {self.manifest_path} cannot be solved: {error}"
                ) from error
            return
        expected = self.solver.weights(self.agent, self.n_best_responses)
        if not np.allclose(self.stored_weights, expected, rtol=1e-9, atol=1e-12):
            found = np.array2string(self.stored_weights, separator=", ", precision=6)
            rule = np.array2string(expected, separator=", ", precision=6)
            raise ManifestError(
                f"Pool manifest {self.manifest_path} has the member weights {found}, not those of the weighting rule "
                f"{weighting_name(self.weighting)} after {self.n_best_responses} best responses, {rule}: the manifest "
                "was changed after the run wrote it."
            )

    @property
    def members(self) -> list[PoolMember]:
        """The members, the uniform initial member first, with the rule's weights (a copy: records are read-only)."""
        if self.payoffs is None:
            return self.stored_members
        return [dataclasses.replace(m, weight=float(w)) for m, w in zip(self.stored_members, self.weights)]

    @property
    def weights(self) -> np.ndarray:
        """The members' weights, in member order (a new array): for a meta-solver, solved from the payoff table now."""
        if self.payoffs is not None:
            return self.solver.weights(self.agent, self.n_best_responses)  # type: ignore[union-attr]
        return self.stored_weights

    def __repr__(self) -> str:
        rule = weighting_name(self.weighting) if self.weighting is not None else "<custom, not loaded>"
        return f"CheckpointPool({str(self.directory)!r}, agent={self.agent!r}, members={len(self)}, weighting={rule!r})"

    def _callable_not_loaded(self) -> str:
        return (
            f"The pool at {self.directory} was built with the weighting callable {self.rule['callable']!r}, which "  # type: ignore[index]
            f"cannot be imported by name: reopen it with CheckpointPool.load({str(self.directory)!r}, weighting=...)"
        )

    def weights_after(self, n_best_responses: int) -> np.ndarray:
        """
        The weights of the initial member and the first ``n_best_responses`` best responses, by the pool's rule: the
        average strategy after that many iterations (all members' weights, zeros included).
        """
        if self.solver is None:
            raise ValueError(self._callable_not_loaded() + " to rebuild past weights.")
        return self.solver.weights(self.agent, n_best_responses)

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
                    f"n_best_responses must be between 0 and {self.n_best_responses} (the best responses of the pool "
                    f"in {self.directory}), got {n_best_responses!r}."
                )
            weights = self.weights_after(int(n_best_responses))
        indices = np.flatnonzero(weights > 0)
        kwargs.setdefault("observation_space", self.observation_space)
        return MixturePolicy([self.policy(int(i)) for i in indices], weights[indices], seed=seed, member_ids=indices, **kwargs)

    def add(self, model: BaseAlgorithm | StoredPolicy, iteration: int) -> PoolMember:  # type: ignore[override]
        """
        Save a best response into the pool and apply the FP update: the new member gets ``alpha_k`` (k best
        responses were in the pool before it) and every other weight is scaled by ``1 - alpha_k``; with a meta-solver
        every weight is the meta-game's meta-strategy, the new member's pairs played first.

        Adding the latest member's iteration again replaces that member (same weight, new files and hash): a resumed
        run may retrain and re-add the iteration it was killed in. See :meth:`~sb3_difffp.store.pool.StoredPool.add`
        for the files.

        :param model: the trained SB3 algorithm, or a policy rebuilt from a best response's files (its policy class must
            be one the pool rebuilds: see :mod:`~sb3_difffp.store.policy_files`)
        :param iteration: the FP iteration that computed it (>= 1; the uniform member is iteration 0)
        :return: the new member's record
        """
        replace = self.replaces(iteration)
        if self.solver is None and not replace:
            raise ValueError(self._callable_not_loaded() + ".")
        encoded = self.encode(model)
        # Everything that can refuse the model runs before anything is written.
        position = len(self) - 1 if replace else len(self)
        if self.payoffs is not None:
            listed = self.payoffs.members[self.agent]
            if position >= len(listed) or listed[position] != encoded[2]:
                raise ValueError(
                    f"The payoff table {self.payoffs.path} does not list this best response as {self.agent!r}'s member "
                    f"{position}: register it and play its pairs first (PayoffTable.register, PayoffTable.play), as "
                    "FictitiousPlay does."
                )
            weights = self.solver.weights(self.agent, position)  # type: ignore[union-attr]  # refuses pairs not played
        elif replace:
            weights = self.stored_weights
        else:
            assert self.solver is not None
            weights = self.solver.weights(self.agent, position)
        return super().add(model, iteration, weights, encoded)

    def write_weights(self) -> None:  # type: ignore[override]
        """Rewrite the manifest with the weights as they are now: a meta-solver's pool's change as the other pool grows
        (the manifest's copy is for readers; the weights are solved from the payoff table whenever they are used)."""
        super().write_weights(self.weights)
