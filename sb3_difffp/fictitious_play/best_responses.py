"""
The steps of Algorithm 1 around the learners: each best response as a job (trained now or read back from
``staging/``) by the run's :class:`BestResponseOracle`, the learners' kept state between warm starts, and the
meta-game's payoff table filled as members join, with the weights it gives.
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.fictitious_play.distillation import distilled_reference
from sb3_difffp.fictitious_play.executors import BestResponseJob, run_jobs, staged_learner_state
from sb3_difffp.fictitious_play.meta_solvers import MetaSolver
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.seeding import best_response_seed
from sb3_difffp.fictitious_play.settings import FPSettings
from sb3_difffp.store.inert import CheckpointIntegrityError
from sb3_difffp.store.layout import RECORD_SUFFIX
from sb3_difffp.store.learner_state import keep_learner_state, kept_learner_state
from sb3_difffp.store.manifest import parameter_hash
from sb3_difffp.store.policy_files import StoredPolicy
from sb3_difffp.store.run_directory import RunDirectory

Models = dict[str, BaseAlgorithm | StoredPolicy]
"""Best responses by player: trained learners, or policies read back from their files."""


@dataclass(frozen=True)
class BestResponseOracle:
    """
    Line 4 of Algorithm 1 for one run: a player's best response of an iteration as a job of its own learner, against
    the other players' averages as the pools given to :meth:`job` hold them, trained now or read back from ``staging/``.

    :param env_fn: builds the game
    :param agents: the players, in order (a best response's seed derives from its player's position)
    :param algos: agent -> its learner's class
    :param algo_kwargs: agent -> its learner's keyword arguments
    :param settings: the run's settings
    :param seed: the run's seed
    :param run_dir: the run folder: its staging, distilled averages and kept learner states
    :param trust_classes: the classes the run's own files may name besides the allowlists
    :param torch_threads: torch's CPU threads while a learner trains (None: leave as is)
    :param executor: ``"local"`` or ``"ray"`` (:func:`~sb3_difffp.fictitious_play.executors.run_jobs`)
    :param ray_address: the Ray cluster of ``executor="ray"``
    """

    env_fn: Callable[[], ParallelEnv]
    agents: list[str]
    algos: Mapping[str, type[BaseAlgorithm]]
    algo_kwargs: Mapping[str, dict[str, Any]]
    settings: FPSettings
    seed: int
    run_dir: RunDirectory
    trust_classes: tuple[str, ...]
    torch_threads: int | None = 1
    executor: str = "local"
    ray_address: str | None = None

    def job(
        self, pools: Mapping[str, CheckpointPool], agent: str, k: int, opponent_best_responses: int | None = None
    ) -> BestResponseJob:
        """
        The job of ``agent``'s best response of iteration ``k``, with the player's own learner: against
        ``pi^-agent_k``, or the opponent's average after ``opponent_best_responses`` iterations (alternating updates);
        with ``opponent="distilled"``, against that average's distilled policy.

        :param pools: the players' pools as they are now
        """
        settings = self.settings
        others = [player for player in self.agents if player != agent]
        # Two players: the opponent's pool; more: every other player's, by player (each seat filled from its own).
        opponent_pool = pools[others[0]].directory if len(others) == 1 else {o: pools[o].directory for o in others}
        other = others[0]
        job = BestResponseJob(
            env_fn=self.env_fn,
            agent=agent,
            algo=self.algos[agent],
            policy=settings.policy,
            algo_kwargs=self.algo_kwargs[agent],
            seed=best_response_seed(self.seed, k, self.agents.index(agent)),
            timesteps=settings.best_response_timesteps(k),
            opponent_pool=opponent_pool,
            n_envs=settings.n_envs,
            path=self.run_dir.staged(k, agent, ""),
            torch_threads=self.torch_threads,
            iteration=k,
            opponent_best_responses=opponent_best_responses,
            trust_classes=self.trust_classes,
            save_state=bool(settings.warm_start),
            keep_replay_buffer=bool(settings.keep_replay_buffer),
            deterministic_opponent=settings.deterministic_members,
            opponent_sampling=settings.opponent_sampling,
            random_prefill=settings.random_prefill,
        )
        n_opponent = k if opponent_best_responses is None else opponent_best_responses
        if settings.opponent == "distilled" and n_opponent > 0:  # after 0 iterations it is the uniform member
            job.opponent_distilled = distilled_reference(self.run_dir.distilled(other), n_opponent)
        # The player's best response of the iteration before, whatever the pool holds now: a run stopped after its
        # pools took iteration k's members resumes iteration k, and must start from the same member as the first time.
        previous = pools[agent].members[k]
        if settings.warm_start and previous.kind == "checkpoint":
            job.warm_start_from = (pools[agent].directory, previous.files, previous.param_hash)
            directory = self.run_dir.learner_state(agent)
            job.warm_start_state = (directory, kept_learner_state(directory, previous.iteration, str(previous.param_hash)))
        return job

    def train_or_load(self, jobs: list[BestResponseJob], progress: Heartbeat) -> Models:
        """
        Each job's best response: read back if it was trained before the run was interrupted, else trained now (said
        on ``progress``), by the run's executor.
        """
        models: Models = {}
        to_train = []
        for job in jobs:
            if job.is_saved():  # its record lists its files
                models[job.agent] = job.load_trained()
            else:
                to_train.append(job)
        if to_train:
            iteration = "" if to_train[0].iteration is None else f"iteration {to_train[0].iteration + 1}: "
            names = [job.agent for job in to_train]
            listed = " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)
            progress.at(f"{iteration}best response of {listed}")
        for job, model in zip(to_train, run_jobs(to_train, self.executor, self.ray_address)):
            models[job.agent] = model
        return {job.agent: models[job.agent] for job in jobs}


def keep_learner_states(run_dir: RunDirectory, agents: list[str], k: int) -> None:
    """
    With warm starts: each player's learner state of iteration ``k``, from staging to ``learners/<player>/``, once
    the history records the iteration. Until then ``learners/<player>/`` holds the state that the iteration's best
    responses started from, which a run killed before the record needs to redo the iteration.
    """
    for agent in agents:
        path = run_dir.staged(k, agent, "")
        files, param_hash = staged_learner_state(path)
        keep_learner_state(path.parent, files, run_dir.learner_state(agent), k + 1, param_hash)


def finish_keeping_learner_states(run_dir: RunDirectory, pools: Mapping[str, CheckpointPool], k: int) -> None:
    """
    With warm starts, on opening a run whose history records iteration ``k`` last: keep each player's learner state
    of that iteration that a run killed after the record (and before it had kept them all) left in staging, where it
    stays until it is kept. A player whose kept state is already that of its pool member ``k + 1`` is left as it is;
    one whose staged files are gone keeps what it has, for the next best response's check to refuse.

    :param pools: the players' pools, in player order
    """
    for agent, pool in pools.items():
        member = pool.members[k + 1]
        directory = run_dir.learner_state(agent)
        try:
            kept_learner_state(directory, k + 1, str(member.param_hash))
            continue
        except CheckpointIntegrityError:
            pass
        path = run_dir.staged(k, agent, "")
        if not path.with_name(path.name + RECORD_SUFFIX).is_file():
            continue
        files, param_hash = staged_learner_state(path)
        if param_hash == member.param_hash:
            keep_learner_state(path.parent, files, directory, k + 1, param_hash)


def record_payoffs(
    payoffs: PayoffTable,
    pools: Mapping[str, CheckpointPool],
    k: int,
    best_responses: Models,
    env_fn: Callable[[], ParallelEnv],
    progress: Heartbeat,
    play: bool = True,
) -> None:
    """
    List the best responses of iteration ``k`` as their players' members ``k + 1`` in the payoff table and play
    every pair not played yet: each new member against the other pool's members (and the other new one).

    :param pools: the players' pools, without the new members yet (or with the first player's, alternating updates)
    :param env_fn: builds the game the pairs are played in
    :param progress: where the table's games are said
    :param play: False for a run that needs no table (:func:`needs_payoffs`): it lists its members and plays nothing
    """
    changed = False
    for agent, model in best_responses.items():
        changed |= payoffs.register(agent, k + 1, parameter_hash(StoredPolicy.of(model)))

    def member(agent: str, position: int) -> Any:
        if position < len(pools[agent]):
            return pools[agent].policy(position)
        return best_responses[agent]

    if play:
        against = "the other pool's" if len(pools) == 2 else "every profile of the other pools' members"
        progress.at(f"iteration {k + 1}: payoff table (each new member against {against})")
    played = payoffs.play(env_fn, member) if play else 0
    if not played and changed:
        payoffs.save()


def needs_payoffs(solver: MetaSolver, evaluation: str) -> bool:
    """Whether a run plays its payoff table: for the Nash meta-solver's weights, or to score by it (Eq. 3)."""
    return solver.uses_payoffs or evaluation == "payoffs"


def write_weights(solver: MetaSolver, pools: Mapping[str, CheckpointPool]) -> None:
    """A ``"nash"`` pool's weights change as the other pool grows: its manifest shows them as they are now."""
    if solver.uses_payoffs:
        for pool in pools.values():
            pool.write_weights()
