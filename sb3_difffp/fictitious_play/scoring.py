"""
Eq. 3 of a run's average profiles: as its history records each iteration (from the payoff table or from games, and by
a ``reference_learner``), and of a saved profile with a fresh best response of one learner
(:meth:`~sb3_difffp.fictitious_play.FictitiousPlay.score`): the same seeds and games as a ``reference_learner``, and
the profile's returns taken from the history where it played the same games.
"""

import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.fictitious_play.cce_scores import joint_scores
from sb3_difffp.fictitious_play.distillation import AVERAGES, DistilledAverages, distilled_reference
from sb3_difffp.fictitious_play.evaluation import expected_returns
from sb3_difffp.fictitious_play.exploitability import (
    Exploitability,
    ProfileScorer,
    Returns,
    negative_note,
    table_exploitability,
)
from sb3_difffp.fictitious_play.meta_solvers import payoff_solver
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.preflight import check_score_arguments
from sb3_difffp.fictitious_play.progress import BestResponseSteps
from sb3_difffp.fictitious_play.settings import FPSettings
from sb3_difffp.store.run_directory import RunDirectory


def profile_scorer(
    env_fn: Callable[[], ParallelEnv],
    pools: Mapping[str, CheckpointPool],
    seed: int,
    settings: FPSettings,
    torch_threads: int | None,
) -> ProfileScorer:
    """Eq. 3 for a run's profiles: of its pools (in player order, as they are now), with its seed and settings."""
    return ProfileScorer(env_fn, pools, seed, settings.policy, settings.n_envs, torch_threads, settings.deterministic_members)


def history_exploitability(
    scorer: ProfileScorer, settings: FPSettings, payoffs: PayoffTable, k: int, best_responses: Mapping[str, Any]
) -> Exploitability:
    """
    Eq. 3 of ``pi_k`` as the history records it: from the payoff table, exact over the weights, or with
    ``evaluation="episodes"`` from games of the profile (:meth:`~sb3_difffp.fictitious_play.exploitability.
    ProfileScorer.sampled`).

    :param payoffs: the run's payoff table, which has played the best responses of iteration ``k``
    """
    if settings.evaluation == "episodes":
        return scorer.sampled(k, best_responses, settings.eval_episodes)
    weights = {agent: pool.weights_after(k) for agent, pool in scorer.pools.items()}
    return table_exploitability(payoffs, k, weights)


def reference_record(scorer: ProfileScorer, settings: FPSettings, staging: Path, k: int, average: Returns) -> dict[str, Any]:
    """
    The ``reference/...`` keys of iteration ``k + 1``'s record: Eq. 3 of ``pi_k`` by the run's ``reference_learner``,
    its best responses staged in ``staging``.

    :param average: ``f_i(pi^i_k, pi^-i_k)``, played on the games of the scoring
    """
    steps = settings.best_response_timesteps(k, reference=True)
    learner, kwargs, episodes = settings.reference_learner, settings.reference_kwargs, settings.eval_episodes
    assert learner is not None
    reference = scorer.reference(k, learner, kwargs, steps, episodes, average, staging)
    return {f"reference/{key}": value for key, value in reference.record().items()}


def iteration_scores(
    scorer: ProfileScorer, settings: FPSettings, payoffs: PayoffTable, staging: Path, k: int, best_responses: Mapping[str, Any]
) -> dict[str, Any]:
    """
    The keys of iteration ``k + 1``'s record that score ``pi_k``: Eq. 3 as the history records it
    (:func:`history_exploitability`), under a rule whose answer is a joint distribution (``"cce"``) the CCE gap of
    that joint from the payoff table (``cce/...``, :func:`~sb3_difffp.fictitious_play.cce_scores.joint_scores`), and
    with a ``reference_learner`` its ``reference/...`` keys (:func:`reference_record`).
    """
    result = history_exploitability(scorer, settings, payoffs, k, best_responses)
    record = result.record()
    record.update(joint_scores(payoff_solver(settings.weighting), payoffs, k))
    if settings.reference_learner is not None:
        record.update(reference_record(scorer, settings, staging, k, result.average_returns))
    return record


@dataclass(frozen=True)
class RunProfiles:
    """
    A run's saved average profiles as it stands, with what scoring them needs.

    :param scorer: Eq. 3 over the run's pools (:func:`profile_scorer`)
    :param settings: the run's settings
    :param history: the run's history
    :param distilled: the run's distilled averages (read where ``average="distilled"``)
    :param run_dir: the run folder (its ``scores/`` and ``distilled/``)
    """

    scorer: ProfileScorer
    settings: FPSettings
    history: list[dict[str, Any]]
    distilled: DistilledAverages
    run_dir: RunDirectory

    def score(
        self,
        learner: type[BaseAlgorithm],
        learner_kwargs: dict[str, Any] | None,
        timesteps: int | None,
        n_best_responses: int | None,
        eval_episodes: int | None,
        average: str | None = None,
        verbose: int = 0,
        callback: BaseCallback | None = None,
    ) -> dict[str, Any]:
        """
        What :meth:`~sb3_difffp.fictitious_play.FictitiousPlay.score` returns (its arguments checked here); with
        ``verbose``, a line every few seconds while it trains and plays, and the result in one line (with why a
        negative score can happen, under one); ``callback`` is given to each scoring best response's training.
        """
        settings, agents = self.settings, list(self.scorer.pools)
        done = min(pool.n_best_responses for pool in self.scorer.pools.values())
        episodes = settings.eval_episodes if eval_episodes is None else eval_episodes
        n = check_score_arguments(learner, done if n_best_responses is None else n_best_responses, done, episodes, timesteps)
        average = settings.average if average is None else average
        if average not in AVERAGES or (average == "distilled" and settings.average != "distilled"):
            raise ValueError(
                f"average must be 'mixture' or, for a run made with average='distilled', 'distilled'; got {average!r} "
                f"(this run's average is {settings.average!r})."
            )
        steps = settings.best_response_timesteps(n) if timesteps is None else int(timesteps)
        kwargs = dict(learner_kwargs or {})
        profile = "distilled average" if average == "distilled" else "average"
        stage = f"scoring the {profile} after {n} iterations with {learner.__name__} best responses of {steps} steps"
        distilled = self.distilled_profile(n) if average == "distilled" and n > 0 else None

        def returns() -> Returns:
            return self.distilled_returns(n, episodes, distilled) if distilled else self.average_returns(n, episodes)

        with Heartbeat("fictitious play", enabled=verbose > 0, file=sys.stdout) as heartbeat:
            heartbeat.at(stage)
            # One best response per player: the heartbeat counts their steps, for the fraction done and the time left.
            if verbose > 0:
                counted = BestResponseSteps(heartbeat, len(agents) * steps)
                given = [] if callback is None else list(callback) if isinstance(callback, list) else [callback]
                callback = CallbackList([*given, counted]) if given else counted
            scorer = replace(self.scorer, callback=callback)
            result = scorer.score(self.run_dir.scores_root, n, learner, kwargs, steps, episodes, returns, distilled)
        if verbose > 0:
            players = ", ".join(f"{agent} {result[f'{agent}/exploitability']:.4f}" for agent in agents)
            print(f"{stage}: exploitability {result['exploitability']:.4f} ± {result['exploitability_se']:.4f} ({players})")
            note = negative_note([result["exploitability"], *(result[f"{agent}/exploitability"] for agent in agents)])
            if note:
                print(note)
        return result

    def average_returns(self, k: int, episodes: int) -> Returns:
        """``f_i(pi^i_k, pi^-i_k)`` with standard errors, on the games iteration ``k + 1`` played."""
        agents = list(self.scorer.pools)
        if k < len(self.history) and episodes == self.settings.eval_episodes:
            record = self.history[k]
            if all(f"{agent}/average_return_se" in record for agent in agents):
                return {agent: (record[f"{agent}/average_return"], record[f"{agent}/average_return_se"]) for agent in agents}
        return self.scorer.average_returns(k, episodes)

    def distilled_profile(self, k: int) -> dict[str, tuple[Any, tuple[Path, int, str]]]:
        """Each player's distilled average after ``k`` iterations (k >= 1), and the reference a best response's job
        trains against (``BestResponseJob.opponent_distilled``: its folder, iteration and recorded digest)."""
        pools, seed = self.scorer.pools, self.scorer.seed
        return {
            agent: (self.distilled.policy(pools, agent, k, seed=seed), distilled_reference(self.run_dir.distilled(agent), k))
            for agent in pools
        }

    def distilled_returns(self, k: int, episodes: int, profile: dict[str, Any]) -> Returns:
        """``f_i`` of the distilled profile after ``k`` iterations, on the games that score ``pi_k``."""
        policies = {agent: policy for agent, (policy, _) in profile.items()}
        scorer = self.scorer
        return expected_returns(scorer.env_fn, policies, episodes, scorer.evaluation_seed(k), scorer.deterministic)
