"""
The steps of Algorithm 1 around the learners: each best response as a job (trained now or read back from
``staging/``), the learners' kept state between warm starts, and the meta-game's payoff table filled as members
join, with the weights it gives.
"""

from typing import TYPE_CHECKING, Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.fictitious_play.distillation import distilled_reference
from sb3_difffp.fictitious_play.executors import BestResponseJob, run_jobs, staged_learner_state
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.seeding import best_response_seed
from sb3_difffp.store.inert import CheckpointIntegrityError
from sb3_difffp.store.layout import RECORD_SUFFIX
from sb3_difffp.store.learner_state import keep_learner_state, kept_learner_state
from sb3_difffp.store.manifest import parameter_hash
from sb3_difffp.store.policy_files import StoredPolicy

if TYPE_CHECKING:
    from sb3_difffp.fictitious_play.trainer import FictitiousPlay


def train_or_load(fp: "FictitiousPlay", jobs: list[BestResponseJob]) -> dict[str, BaseAlgorithm | StoredPolicy]:
    """Each job's best response: read back if it was trained before the run was interrupted, else trained now."""
    models: dict[str, BaseAlgorithm | StoredPolicy] = {}
    to_train = []
    for job in jobs:
        if job.is_saved():  # its record lists its files
            models[job.agent] = job.load_trained()
        else:
            to_train.append(job)
    if to_train:
        iteration = "" if to_train[0].iteration is None else f"iteration {to_train[0].iteration + 1}: "
        fp.progress.at(f"{iteration}best response of {' and '.join(job.agent for job in to_train)}")
    for job, model in zip(to_train, run_jobs(to_train, fp.executor, fp.ray_address)):
        models[job.agent] = model
    return {job.agent: models[job.agent] for job in jobs}


def best_response_job(fp: "FictitiousPlay", agent: str, k: int, opponent_best_responses: int | None = None) -> BestResponseJob:
    """
    The job of ``agent``'s best response of iteration ``k``, with the player's own learner: against ``pi^-agent_k``,
    or the opponent's average after ``opponent_best_responses`` iterations (alternating updates); with
    ``opponent="distilled"``, against that average's distilled policy.
    """
    job = BestResponseJob(
        env_fn=fp.env_fn,
        agent=agent,
        algo=fp.algos[agent],
        policy=fp.policy,
        algo_kwargs=fp.algo_kwargs[agent],
        seed=best_response_seed(fp.seed, k, fp.agents.index(agent)),
        timesteps=fp._timesteps(k),
        opponent_pool=fp.pools[fp._other(agent)].directory,
        n_envs=fp.n_envs,
        path=fp.run_dir.staged(k, agent, ""),
        torch_threads=fp.torch_threads,
        iteration=k,
        opponent_best_responses=opponent_best_responses,
        trust_classes=fp._trust_classes,
        save_state=bool(fp.warm_start),
        keep_replay_buffer=bool(fp.keep_replay_buffer),
        deterministic_opponent=fp.deterministic_members,
        opponent_sampling=fp.opponent_sampling,
        random_prefill=fp.random_prefill,
    )
    n_opponent = k if opponent_best_responses is None else opponent_best_responses
    if fp.opponent == "distilled" and n_opponent > 0:  # after 0 iterations the distilled average is the uniform member
        job.opponent_distilled = distilled_reference(fp, fp._other(agent), n_opponent)
    # The player's best response of the iteration before, whatever the pool holds now: a run stopped after its pools
    # took iteration k's members resumes iteration k, and must start from the same member as the first time.
    previous = fp.pools[agent].members[k]
    if fp.warm_start and previous.kind == "checkpoint":
        job.warm_start_from = (fp.pools[agent].directory, previous.files, previous.param_hash)
        directory = fp.run_dir.learner_state(agent)
        job.warm_start_state = (directory, kept_learner_state(directory, previous.iteration, str(previous.param_hash)))
    return job


def keep_learner_states(fp: "FictitiousPlay", k: int) -> None:
    """
    With warm starts: each player's learner state of iteration ``k``, from staging to ``learners/<player>/``, once
    the history records the iteration. Until then ``learners/<player>/`` holds the state that the iteration's best
    responses started from, which a run killed before the record needs to redo the iteration.
    """
    for agent in fp.agents:
        path = fp.run_dir.staged(k, agent, "")
        files, param_hash = staged_learner_state(path)
        keep_learner_state(path.parent, files, fp.run_dir.learner_state(agent), k + 1, param_hash)


def finish_keeping_learner_states(fp: "FictitiousPlay", pools: dict[str, CheckpointPool], k: int) -> None:
    """
    With warm starts, on opening a run whose history records iteration ``k`` last: keep each player's learner state
    of that iteration that a run killed after the record (and before it had kept them all) left in staging, where it
    stays until it is kept. A player whose kept state is already that of its pool member ``k + 1`` is left as it is;
    one whose staged files are gone keeps what it has, for the next best response's check to refuse.
    """
    for agent in fp.agents:
        member = pools[agent].members[k + 1]
        directory = fp.run_dir.learner_state(agent)
        try:
            kept_learner_state(directory, k + 1, str(member.param_hash))
            continue
        except CheckpointIntegrityError:
            pass
        path = fp.run_dir.staged(k, agent, "")
        if not path.with_name(path.name + RECORD_SUFFIX).is_file():
            continue
        files, param_hash = staged_learner_state(path)
        if param_hash == member.param_hash:
            keep_learner_state(path.parent, files, directory, k + 1, param_hash)


def record_payoffs(fp: "FictitiousPlay", k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> None:
    """
    List the best responses of iteration ``k`` as their players' members ``k + 1`` in the payoff table and play
    every pair not played yet: each new member against the other pool's members (and the other new one). A run that
    needs no table (``evaluation="episodes"`` with a mixing rate) lists its members and plays nothing.
    """
    changed = False
    for agent, model in best_responses.items():
        changed |= fp.payoffs.register(agent, k + 1, parameter_hash(StoredPolicy.of(model)))

    def member(agent: str, position: int) -> Any:
        if position < len(fp.pools[agent]):
            return fp.pools[agent].policy(position)
        return best_responses[agent]

    if needs_payoffs(fp):
        fp.progress.at(f"iteration {k + 1}: payoff table (each new member against the other pool's)")
    played = fp.payoffs.play(fp.env_fn, member) if needs_payoffs(fp) else 0
    if not played and changed:
        fp.payoffs.save()


def needs_payoffs(fp: "FictitiousPlay") -> bool:
    """Whether the run plays its payoff table: for the Nash meta-solver's weights, or to score by it (Eq. 3)."""
    return fp.meta_solver.uses_payoffs or fp.evaluation == "payoffs"


def write_weights(fp: "FictitiousPlay") -> None:
    """A ``"nash"`` pool's weights change as the other pool grows: its manifest shows them as they are now."""
    if fp.meta_solver.uses_payoffs:
        for pool in fp.pools.values():
            pool.write_weights()
