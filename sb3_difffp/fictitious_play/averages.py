"""
A run's average strategies as policies, and their scores: the pools' mixtures and, with ``average="distilled"``, the
distilled policies (:mod:`~sb3_difffp.fictitious_play.distillation`), each with SB3's ``predict``, scored by Eq. 3
and, on a game with an exact analysis, by the exact NashConv.
"""

from collections.abc import Callable, Mapping
from typing import Any

from gymnasium import spaces

from sb3_difffp.fictitious_play.distillation import DistilledAverages
from sb3_difffp.fictitious_play.evaluation import sampled_returns
from sb3_difffp.fictitious_play.exact import ExactGame, exact_nash_conv
from sb3_difffp.fictitious_play.exploitability import ProfileScorer, exploitability_from_returns
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.seeding import evaluation_seed
from sb3_difffp.store.distilled import distilled_iterations

EXACT_DISTILLED_SAMPLES = 50_000
"""The fewest samples of a distilled policy that its exact NashConv is computed from. Where a mixture of pure members
is scored exactly (each member a point of its weight), a distilled policy is scored from its samples, and the
sampling error enters the NashConv: on hide-and-seek a hider's share ``p`` of one end costs ``|2 p - 1|``, whose mean
from ``n`` samples of the equilibrium is ``0.8 / sqrt(n)``: 0.024 at 1,100 samples (100 per member of an 11-member
pool), 0.004 at 50,000."""


def distilled_average(
    distilled: DistilledAverages,
    pools: Mapping[str, CheckpointPool],
    agent: str,
    seed: int | None,
    n_best_responses: int | None,
    done: int,
) -> Any:
    """
    ``agent``'s distilled average after ``n_best_responses`` iterations (default: as many as its pool holds), read
    from its verified files; after 0 iterations the uniform initial member, its samples seeded from ``seed``.

    :param done: the iterations the run has completed (said where the average is not on disk)
    """
    n = pools[agent].n_best_responses if n_best_responses is None else n_best_responses
    if n != 0 and n not in distilled_iterations(distilled.run_dir.distilled(agent)):
        raise ValueError(f"{agent!r} has no distilled average after {n!r} iterations (done: {done}).")
    policy = distilled.policy(pools, agent, int(n), seed)
    if n == 0:
        policy.reseed(seed)
    return policy


def profile_nash_conv(
    game: ExactGame | None,
    scorer: ProfileScorer,
    observation_spaces: Mapping[str, spaces.Space],
    samples_per_member: int,
    average_policy: Callable[[str], Any] | None = None,
) -> float:
    """
    The exact NashConv of a run's current average profile on a game with an exact analysis: of its pools' mixtures
    (:meth:`~sb3_difffp.fictitious_play.exploitability.ProfileScorer.exact_nash_conv`), or of the policies
    ``average_policy`` gives each player (its distilled averages), from as many samples of each as its pool has
    members, times ``samples_per_member``, and at least :data:`EXACT_DISTILLED_SAMPLES`.

    :param game: the game, None where it has no exact analysis (refused)
    :param scorer: Eq. 3 over the run's pools, in player order
    """
    if game is None:
        raise ValueError("This game has no exact analysis (no nash_conv method): use the learned exploitability.")
    if average_policy is None:
        return scorer.exact_nash_conv(game, observation_spaces, samples_per_member)
    profile = {agent: MixturePolicy.of(average_policy(agent)) for agent in scorer.pools}
    samples = max(samples_per_member * max(len(pool) for pool in scorer.pools.values()), EXACT_DISTILLED_SAMPLES)
    return exact_nash_conv(game, profile, observation_spaces, samples, scorer.seed)


def distil_and_score(
    distilled: DistilledAverages,
    pools: Mapping[str, CheckpointPool],
    k: int,
    best_responses: Mapping[str, Any],
    eval_episodes: int,
) -> dict[str, float]:
    """
    Score the profile of iteration ``k``'s distilled averages by Eq. 3 with the iteration's best responses, on
    ``eval_episodes`` games of :func:`~sb3_difffp.fictitious_play.seeding.evaluation_seed` (the ``distilled/...`` keys
    returned), then distil each player's average after iteration ``k + 1`` (or read it back).

    :param pools: the players' pools, in player order, holding the members of iteration ``k + 1``
    """
    agents = list(pools)
    averages = {agent: distilled.policy(pools, agent, k) for agent in agents}
    seed, n, deterministic = evaluation_seed(distilled.seed, k), eval_episodes, distilled.deterministic
    average_returns = sampled_returns(distilled.env_fn, averages, n, seed, deterministic)
    best_response_returns = {
        agent: sampled_returns(distilled.env_fn, {**averages, agent: model}, n, seed, deterministic)[agent]
        for agent, model in best_responses.items()
    }
    scores = exploitability_from_returns(best_response_returns, average_returns)
    record = {f"distilled/{key}": value for key, value in scores.record().items()}
    for agent in agents:
        distilled.distil(pools, agent, k)
    return record
