"""
Eq. 3 of a saved average profile with a fresh best response of one learner
(:meth:`~sb3_difffp.fictitious_play.FictitiousPlay.score`): the same seeds and games as a ``reference_learner``, and the
profile's returns taken from the history where it played the same games.
"""

import sys
from typing import TYPE_CHECKING, Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.fictitious_play.distillation import AVERAGES, distilled_policy, distilled_reference
from sb3_difffp.fictitious_play.evaluation import expected_returns
from sb3_difffp.fictitious_play.exploitability import (
    Exploitability,
    ProfileScorer,
    Returns,
    negative_note,
    table_exploitability,
)
from sb3_difffp.fictitious_play.preflight import check_score_arguments

if TYPE_CHECKING:
    from sb3_difffp.fictitious_play.trainer import FictitiousPlay


def scorer(fp: "FictitiousPlay") -> ProfileScorer:
    """Eq. 3 for ``fp``'s profiles, with the run's settings as they are now."""
    return ProfileScorer(fp.env_fn, fp.pools, fp.seed, fp.policy, fp.n_envs, fp.torch_threads, fp.deterministic_members)


def score_profile(
    fp: "FictitiousPlay",
    learner: type[BaseAlgorithm],
    learner_kwargs: dict[str, Any] | None,
    timesteps: int | None,
    n_best_responses: int | None,
    eval_episodes: int | None,
    average: str | None = None,
) -> dict[str, Any]:
    """
    What :meth:`~sb3_difffp.fictitious_play.FictitiousPlay.score` returns (its arguments checked here); with the run's
    ``verbose``, a line every few seconds while it trains and plays, and the result in one line (with why a negative
    score can happen, under one).
    """
    done = min(pool.n_best_responses for pool in fp.pools.values())
    episodes = fp.eval_episodes if eval_episodes is None else eval_episodes
    n = check_score_arguments(learner, done if n_best_responses is None else n_best_responses, done, episodes, timesteps)
    average = fp.average if average is None else average
    if average not in AVERAGES or (average == "distilled" and fp.average != "distilled"):
        raise ValueError(
            f"average must be 'mixture' or, for a run made with average='distilled', 'distilled'; got {average!r} "
            f"(this run's average is {fp.average!r})."
        )
    steps = fp._timesteps(n) if timesteps is None else int(timesteps)
    kwargs = dict(learner_kwargs or {})
    profile = "distilled average" if average == "distilled" else "average"
    stage = f"scoring the {profile} after {n} iterations with {learner.__name__} best responses of {steps} steps"
    distilled = distilled_profile(fp, n) if average == "distilled" and n > 0 else None

    def returns() -> Returns:
        return distilled_returns(fp, n, episodes, distilled) if distilled else average_returns(fp, n, episodes)

    with Heartbeat("fictitious play", enabled=fp.verbose > 0, file=sys.stdout) as heartbeat:
        heartbeat.at(stage)
        result = scorer(fp).score(fp.run_dir.scores_root, n, learner, kwargs, steps, episodes, returns, distilled)
    if fp.verbose > 0:
        players = ", ".join(f"{agent} {result[f'{agent}/exploitability']:.4f}" for agent in fp.agents)
        print(f"{stage}: exploitability {result['exploitability']:.4f} ± {result['exploitability_se']:.4f} ({players})")
        note = negative_note([result["exploitability"], *(result[f"{agent}/exploitability"] for agent in fp.agents)])
        if note:
            print(note)
    return result


def average_returns(fp: "FictitiousPlay", k: int, episodes: int) -> Returns:
    """``f_i(pi^i_k, pi^-i_k)`` with standard errors, on the games iteration ``k + 1`` played."""
    if k < len(fp.history) and episodes == fp.eval_episodes:
        record = fp.history[k]
        if all(f"{agent}/average_return_se" in record for agent in fp.agents):
            return {agent: (record[f"{agent}/average_return"], record[f"{agent}/average_return_se"]) for agent in fp.agents}
    return scorer(fp).average_returns(k, episodes)


def distilled_profile(fp: "FictitiousPlay", k: int) -> dict[str, tuple[Any, tuple[Any, int, str]]]:
    """Each player's distilled average after ``k`` iterations (k >= 1), and the reference a best response's job trains
    against (``BestResponseJob.opponent_distilled``: its folder, iteration and recorded digest)."""
    return {agent: (distilled_policy(fp, agent, k, seed=fp.seed), distilled_reference(fp, agent, k)) for agent in fp.agents}


def distilled_returns(fp: "FictitiousPlay", k: int, episodes: int, profile: dict[str, Any]) -> Returns:
    """``f_i`` of the distilled profile after ``k`` iterations, on the games that score ``pi_k``."""
    policies = {agent: policy for agent, (policy, _) in profile.items()}
    return expected_returns(fp.env_fn, policies, episodes, scorer(fp).evaluation_seed(k), fp.deterministic_members)


def reference_record(fp: "FictitiousPlay", k: int, average: Returns) -> dict[str, Any]:
    """The ``reference/...`` keys of iteration ``k + 1``'s record: Eq. 3 of ``pi_k`` by ``fp``'s ``reference_learner``."""
    steps = fp._timesteps(k, reference=True)
    learner, kwargs, episodes = fp.reference_learner, fp.reference_kwargs, fp.eval_episodes
    assert learner is not None
    reference = scorer(fp).reference(k, learner, kwargs, steps, episodes, average, fp.run_dir.staging)
    return {f"reference/{key}": value for key, value in reference.record().items()}


def history_exploitability(fp: "FictitiousPlay", k: int, best_responses: dict[str, Any]) -> Exploitability:
    """
    Eq. 3 of ``pi_k`` as the history records it: from the payoff table, exact over the weights, or with
    ``evaluation="episodes"`` from games of the profile (:meth:`~sb3_difffp.fictitious_play.exploitability.
    ProfileScorer.sampled`).
    """
    if fp.evaluation == "episodes":
        return scorer(fp).sampled(k, best_responses, fp.eval_episodes)
    weights = {agent: fp.pools[agent].weights_after(k) for agent in fp.agents}
    return table_exploitability(fp.payoffs, k, weights)
