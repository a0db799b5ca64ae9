"""
Opening a fictitious-play run folder: its files checked against each other and against the run's settings, the pools
and the payoff table made or reopened, and what a killed run left tidied (docs/design.md, "What a resume checks").
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_difffp.fictitious_play.best_responses import finish_keeping_learner_states
from sb3_difffp.fictitious_play.description import describe_run, game_identity
from sb3_difffp.fictitious_play.meta_solvers import MetaSolver
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.settings import FPSettings, run_settings
from sb3_difffp.store.checks import check_missing_pool, check_progress, check_settings
from sb3_difffp.store.run_directory import RunDirectory


class OpenedRun(NamedTuple):
    """What a run folder holds, as :meth:`RunOpener.open` reads it."""

    pools: dict[str, CheckpointPool]
    """Each player's pool, in player order."""
    history: list[dict[str, Any]]
    """One record per completed iteration."""
    payoffs: PayoffTable
    """The meta-game's payoff table, listing exactly the pools' members."""


@dataclass(frozen=True)
class RunOpener:
    """
    What a run folder is opened with: the run's identity, which its files are checked against, and what a new run's
    pools and ``run.json`` are made from.

    :param run_dir: the run folder
    :param env_fn: builds the game (the table's pairs are played in it)
    :param agents: the players, in order
    :param player_spaces: agent -> its policy's observation and action spaces
    :param algos: agent -> its learner's class
    :param algo_kwargs: agent -> its learner's keyword arguments
    :param settings: the run's settings
    :param solver: the run's meta-solver (its weighting rule, resolved)
    :param seed: the run's seed
    :param trust_classes: the classes the run's own files may name besides the allowlists
    """

    run_dir: RunDirectory
    env_fn: Callable[[], ParallelEnv]
    agents: list[str]
    player_spaces: Mapping[str, tuple[spaces.Space, spaces.Space]]
    algos: dict[str, type]
    algo_kwargs: dict[str, dict[str, Any]]
    settings: FPSettings
    solver: MetaSolver
    seed: int
    trust_classes: tuple[str, ...]

    def open(self) -> OpenedRun:
        """
        Open the run folder (the lock held): check ``run.json``, the pools and the history against each other and
        against this run's settings, create what a new run lacks, and tidy what a killed run left (temporary files,
        the learner states of the last completed iteration not yet kept, the staged files of completed iterations, a
        stale ``progress.csv``).

        :raises ValueError: for other settings, naming each one, or files that disagree, naming the file
        """
        run_dir, agents, settings, solver = self.run_dir, self.agents, self.settings, self.solver
        run_dir.create()
        recorded = run_settings(agents, self.seed, self.algos, settings, self.algo_kwargs, game_identity(self.env_fn))
        stored = run_dir.read_run()
        history = run_dir.read_history()
        if stored is not None:
            check_settings(run_dir, stored, recorded)
        payoffs = PayoffTable.open(
            run_dir.payoffs_file, agents, settings.eval_episodes, self.seed, settings.deterministic_members
        )
        existing = {agent: self._load_pool(agent, payoffs) for agent in agents if run_dir.has_pool(agent)}
        if stored is None:
            done = [f"{len(history)} iterations in {run_dir.history_file}"] if history else []
            done += [f"{pool.n_best_responses} best responses in {pool.manifest_path}" for pool in existing.values()]
            if any(pool.n_best_responses for pool in existing.values()) or history:
                raise ValueError(
                    f"{run_dir.run_file} is missing, but the run folder holds {', '.join(done)}: restore the file, "
                    "or start the run in another save_dir."
                )
            # With the run as a config (not compared on a resume): what the analysis commands open it by.
            description = describe_run(self.env_fn, settings, agents, self.algos, self.algo_kwargs, self.seed)
            run_dir.write_run({**recorded, **description})
        for agent in agents:
            if agent not in existing:
                check_missing_pool(run_dir, agent, history, existing)
        pools = {agent: existing[agent] if agent in existing else self._new_pool(agent, payoffs) for agent in agents}
        check_progress(run_dir, agents, _rule_label(solver), pools, history, settings.update)
        changed = False
        for agent, pool in pools.items():
            payoffs.check_pool(agent, pool.member_ids())
            # Exactly the pools' members: one listed ahead of its pool is listed and played again when it joins, and
            # a run made before payoff tables lists its members now (their pairs played when they are needed).
            changed |= payoffs.truncate(agent, len(pool))
            for position, identity in enumerate(pool.member_ids()):
                changed |= payoffs.register(agent, position, identity)
        if changed:
            payoffs.save()
        if solver.uses_payoffs:  # the pools' weights need their pairs: a lost table is played again
            payoffs.play(self.env_fn, lambda agent, position: pools[agent].policy(position))
        if settings.warm_start and history:  # a run killed after its last history record, before it kept the learner states
            finish_keeping_learner_states(run_dir, pools, len(history) - 1)
        for k in range(len(history)):  # a run killed while it removed a completed iteration's staged files
            run_dir.remove_staged(k)
        run_dir.write_progress(history, only_if_stale=True)
        return OpenedRun(pools, history, payoffs)

    def reopen(self, pools: dict[str, CheckpointPool], history: list[dict[str, Any]]) -> OpenedRun:
        """
        :meth:`open` again (another process may have written the folder since): where it holds the same history and
        members as ``pools`` and ``history``, what was read before is kept, the pools with their loaded members, which
        then solve ``"nash"`` weights from the table read now.
        """
        opened = self.open()
        changed = any(opened.pools[agent].members != pools.get(agent, opened.pools[agent]).members for agent in self.agents)
        if not pools or opened.history != history or changed:
            return opened
        for pool in pools.values():
            if pool.payoffs is not None:
                pool.payoffs = opened.payoffs
        return OpenedRun(pools, history, opened.payoffs)

    def _load_pool(self, agent: str, payoffs: PayoffTable) -> CheckpointPool:
        # The run's rule, for a callable the manifest cannot name: the weights are checked against it.
        weighting = self.settings.weighting if isinstance(self.solver.label, dict) else None
        return CheckpointPool.load(
            self.run_dir.pool(agent),
            weighting=weighting,
            trust_classes=self.trust_classes,
            payoffs=payoffs if self.solver.uses_payoffs else None,
        )

    def _new_pool(self, agent: str, payoffs: PayoffTable) -> CheckpointPool:
        # Both pools start from the same kind of member: a uniform-random policy seeded with the run's seed.
        observation_space, action_space = self.player_spaces[agent]
        return CheckpointPool(
            self.run_dir.pool(agent),
            agent,
            action_space,
            weighting=self.solver,
            seed=self.seed,
            observation_space=observation_space,
            trust_classes=self.trust_classes,
            payoffs=payoffs if self.solver.uses_payoffs else None,
        )


def _rule_label(solver: MetaSolver) -> str | dict[str, str] | None:
    """The rule as the pools' manifests record it (None for a callable object without a name: not compared)."""
    return solver.label if solver.named else None
