"""
Opening a fictitious-play run folder: its files checked against each other and against the run's settings, the pools
and the payoff table made or reopened, and what a killed run left tidied (docs/design.md, "What a resume checks").
"""

from typing import TYPE_CHECKING, Any

from sb3_difffp.fictitious_play.best_responses import finish_keeping_learner_states
from sb3_difffp.fictitious_play.description import describe_run
from sb3_difffp.fictitious_play.meta_solvers import MetaSolver
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.settings import run_settings
from sb3_difffp.store.checks import check_missing_pool, check_progress, check_settings

if TYPE_CHECKING:
    from sb3_difffp.fictitious_play.trainer import FictitiousPlay


def open_run(fp: "FictitiousPlay") -> tuple[dict[str, CheckpointPool], list[dict[str, Any]]]:
    """
    Open ``fp``'s run folder (the lock held): check ``run.json``, the pools and the history against each other and
    against this run's settings, create what a new run lacks, and tidy what a killed run left (temporary files,
    the learner states of the last completed iteration not yet kept, the staged files of completed iterations, a
    stale ``progress.csv``).

    :raises ValueError: for other settings, naming each one, or files that disagree, naming the file
    """
    fp.run_dir.create()
    settings = run_settings(fp.agents, fp.seed, fp.algos, fp.settings, fp.algo_kwargs)
    stored = fp.run_dir.read_run()
    history = fp.run_dir.read_history()
    if stored is not None:
        check_settings(fp.run_dir, stored, settings)
    fp.payoffs = PayoffTable.open(fp.run_dir.payoffs_file, fp.agents, fp.eval_episodes, fp.seed, fp.deterministic_members)
    existing = {agent: _load_pool(fp, agent) for agent in fp.agents if fp.run_dir.has_pool(agent)}
    if stored is None:
        done = [f"{len(history)} iterations in {fp.run_dir.history_file}"] if history else []
        done += [f"{pool.n_best_responses} best responses in {pool.manifest_path}" for pool in existing.values()]
        if any(pool.n_best_responses for pool in existing.values()) or history:
            raise ValueError(
                f"{fp.run_dir.run_file} is missing, but the run folder holds {', '.join(done)}: restore the file, "
                "or start the run in another save_dir."
            )
        # With the run as a config (not compared on a resume): what the analysis commands open it by.
        fp.run_dir.write_run({**settings, **describe_run(fp)})
    for agent in fp.agents:
        if agent not in existing:
            check_missing_pool(fp.run_dir, agent, history, existing)
    pools = {agent: existing[agent] if agent in existing else _new_pool(fp, agent) for agent in fp.agents}
    check_progress(fp.run_dir, fp.agents, _rule_label(fp.meta_solver), pools, history, fp.update)
    changed = False
    for agent, pool in pools.items():
        fp.payoffs.check_pool(agent, pool.member_ids())
        # Exactly the pools' members: one listed ahead of its pool is listed and played again when it joins, and
        # a run made before payoff tables lists its members now (their pairs played when they are needed).
        changed |= fp.payoffs.truncate(agent, len(pool))
        for position, identity in enumerate(pool.member_ids()):
            changed |= fp.payoffs.register(agent, position, identity)
    if changed:
        fp.payoffs.save()
    if fp.meta_solver.uses_payoffs:  # the pools' weights need their pairs: a lost table is played again
        fp.payoffs.play(fp.env_fn, lambda agent, position: pools[agent].policy(position))
    if fp.warm_start and history:  # a run killed after its last history record, before it kept the learner states
        finish_keeping_learner_states(fp, pools, len(history) - 1)
    for k in range(len(history)):  # a run killed while it removed a completed iteration's staged files
        fp.run_dir.remove_staged(k)
    fp.run_dir.write_progress(history, only_if_stale=True)
    return pools, history


def _rule_label(solver: MetaSolver) -> str | dict[str, str] | None:
    """The rule as the pools' manifests record it (None for a callable object without a name: not compared)."""
    return solver.label if solver.named else None


def _load_pool(fp: "FictitiousPlay", agent: str) -> CheckpointPool:
    # The run's rule, for a callable the manifest cannot name: the weights are checked against it.
    weighting = fp.weighting if isinstance(fp.meta_solver.label, dict) else None
    payoffs = fp.payoffs if fp.meta_solver.uses_payoffs else None
    return CheckpointPool.load(fp.run_dir.pool(agent), weighting=weighting, trust_classes=fp._trust_classes, payoffs=payoffs)


def _new_pool(fp: "FictitiousPlay", agent: str) -> CheckpointPool:
    # Both pools start from the same kind of member: a uniform-random policy seeded with the run's seed.
    return CheckpointPool(
        fp.run_dir.pool(agent),
        agent,
        fp.action_spaces[agent],
        weighting=fp.meta_solver,
        seed=fp.seed,
        observation_space=fp.observation_spaces[agent],
        trust_classes=fp._trust_classes,
        payoffs=fp.payoffs if fp.meta_solver.uses_payoffs else None,
    )
