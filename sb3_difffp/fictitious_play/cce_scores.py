"""
The CCE gap of a joint profile, learned and exact: how a run whose rule answers with a joint distribution over the
members' profiles (``weighting="cce"``, :class:`~sb3_difffp.fictitious_play.payoff_solvers.CCESolver`) is scored.

The rule's answer is a joint distribution ``mu`` over pairs of members, each pool weighted by its player's marginal of
it. No player may gain by committing to one strategy before a pair is drawn from ``mu``: the CCE gap (JPSRO, Marris et
al. 2021; :func:`~sb3_difffp.fictitious_play.meta_games.cce_gap`) is the sum over players of
``f_i(BR_i, mu_-i) - E_{(m_i, m_-i) ~ mu} f_i(m_i, m_-i)``, a best response against the others' marginal of ``mu``
less the player's value under ``mu`` itself. Eq. 3 is its special case for a product ``mu``.

- Learned (:func:`table_cce_gap`, the ``cce/...`` keys of a record, :func:`cce_record`): the iteration's own best
  responses, from the payoff table, where every pair of members was played once on its ``n_episodes`` games
  (:func:`~sb3_difffp.fictitious_play.seeding.pair_seed`): ``f_i(BR_i, mu_-i) = sum_j mu_-i[j] f_i(BR_i, m_j)`` and
  ``E_mu f_i = sum_ij mu_ij f_i(m_i, m_j)``, the standard errors of the pairs' means combined by the weights as if
  independent. A learned best response gains at most what an exact one would: a lower bound of each player's term.
- Exact (:func:`exact_cce_gap`, the record's ``cce_gap``), on a game that computes it (a one-shot general-sum game's
  ``cce_gap``, deviations searched on its grid): each member's actions sampled as many times as the table plays each
  pair, on the game's constant observation, seeded by the run's seed, the player and the member's place in its pool
  (:func:`~sb3_difffp.fictitious_play.seeding.exact_sample_seed`, as the exact NashConv's are), and each pair
  ``(m_i, m_j)`` of weight ``mu_ij`` given as its ``S`` joint samples, the ``s``-th sample of each member together:
  independent draws of the pair's product distribution, each of weight ``mu_ij / S``.
"""

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_difffp.fictitious_play.exact import member_samples
from sb3_difffp.fictitious_play.exploitability import Exploitability, ProfileScorer, exploitability_from_returns
from sb3_difffp.fictitious_play.meta_solvers import MetaSolver
from sb3_difffp.fictitious_play.payoffs import PayoffTable


def table_cce_gap(table: PayoffTable, k: int, joint: np.ndarray) -> Exploitability:
    """
    The learned CCE gap of the joint ``mu_k`` over each player's first ``k + 1`` members, with the best responses of
    iteration ``k + 1`` (members ``k + 1``, played against the other player's first ``k + 1``), from the table: each
    player's :class:`~sb3_difffp.fictitious_play.exploitability.PlayerImprovement` holds ``f_i(BR_i, mu_-i)`` and, as
    its ``average_return``, ``E_mu f_i``.

    :param joint: ``mu_k``, shape ``(k + 1, k + 1)``, the first player's members as rows (n players: ``(k + 1,) * n``,
        in player order, the others' marginal of it the sum over the player's own axis)
    """
    mu = np.asarray(joint, dtype=float)
    if table.n_players > 2:
        return _n_player_cce_gap(table, k, mu)
    if mu.shape != (k + 1, k + 1):
        raise ValueError(f"The joint profile after {k} best responses has shape ({k + 1}, {k + 1}), got {mu.shape}.")
    n = table.n_episodes
    best_response_returns, joint_returns = {}, {}
    for index, agent in enumerate(table.agents):
        own = mu if index == 0 else mu.T  # the player's own members as rows
        other = own.sum(axis=0)  # the others' marginal: what the deviation commits against
        means, variances = table.block(agent, k + 2, k + 1)
        best_response_returns[agent] = (float(means[k + 1] @ other), float(np.sqrt(variances[k + 1] @ other**2 / n)))
        joint_returns[agent] = (float((own * means[: k + 1]).sum()), float(np.sqrt((own**2 * variances[: k + 1]).sum() / n)))
    return exploitability_from_returns(best_response_returns, joint_returns)


def _n_player_cce_gap(table: PayoffTable, k: int, mu: np.ndarray) -> Exploitability:
    n, players = table.n_episodes, table.n_players
    if mu.shape != (k + 1,) * players:
        raise ValueError(f"The joint profile after {k} best responses has shape {(k + 1,) * players}, got {mu.shape}.")
    best_response_returns, joint_returns = {}, {}
    for index, agent in enumerate(table.agents):
        other = mu.sum(axis=index)  # the others' marginal: what the deviation commits against
        means, variances = table.tensor(agent, [k + 2 if i == index else k + 1 for i in range(players)])
        br_means, br_variances = np.take(means, k + 1, axis=index), np.take(variances, k + 1, axis=index)
        best_response_returns[agent] = (float((br_means * other).sum()), float(np.sqrt((br_variances * other**2).sum() / n)))
        own_means, own_variances = np.take(means, range(k + 1), axis=index), np.take(variances, range(k + 1), axis=index)
        joint_returns[agent] = (float((own_means * mu).sum()), float(np.sqrt((own_variances * mu**2).sum() / n)))
    return exploitability_from_returns(best_response_returns, joint_returns)


def cce_record(gap: Exploitability) -> dict[str, float]:
    """
    The ``cce/...`` keys of a history record: per player ``cce/{agent}/best_response_return`` (against the others'
    marginal of ``mu``), ``cce/{agent}/joint_return`` (``E_mu f_i``) and ``cce/{agent}/gap``, each with ``_se``, then
    the total ``cce/gap`` and ``cce/gap_se``.
    """
    record: dict[str, float] = {}
    for player in gap.players:
        prefix = f"cce/{player.agent}/"
        record[prefix + "best_response_return"] = player.best_response_return
        record[prefix + "best_response_return_se"] = player.best_response_return_se
        record[prefix + "joint_return"] = player.average_return
        record[prefix + "joint_return_se"] = player.average_return_se
        record[prefix + "gap"] = player.improvement
        record[prefix + "gap_se"] = player.improvement_se
    record["cce/gap"] = gap.total
    record["cce/gap_se"] = gap.total_se
    return record


def joint_scores(solver: MetaSolver | None, payoffs: PayoffTable, k: int) -> dict[str, float]:
    """The ``cce/...`` keys of iteration ``k + 1``'s record (:func:`cce_record`) where the rule answers with a joint
    distribution, from the table that has played the iteration's best responses; nothing for another rule."""
    if solver is None or not getattr(solver, "joint", False):
        return {}
    return cce_record(table_cce_gap(payoffs, k, payoffs.joint_solution(solver, k)))  # type: ignore[arg-type]


def exact_cce_gap(
    game: Any,
    joint: np.ndarray,
    members: Mapping[str, list[Any]],
    observation_spaces: Mapping[str, spaces.Box],
    samples_per_member: int,
    seed: int,
    deterministic: bool = False,
) -> float:
    """
    The exact CCE gap of the joint ``joint`` over the members' profiles (module docstring), by ``game.cce_gap``.

    :param joint: shape ``(A_0, A_1, ...)``: the weight of each profile of the players' first members
    :param members: agent -> its members (policies, at least as many as ``joint`` weighs), in player and pool order
    :param seed: the run's seed, which the samples' seeds derive from
    """
    n = samples_per_member
    samples = []
    for index, (agent, policies) in enumerate(members.items()):
        player = member_samples(policies[: joint.shape[index]], observation_spaces[agent], index, n, seed, deterministic)
        samples.append([np.asarray(actions, dtype=np.float64) for actions in player])
    pairs = list(zip(*np.nonzero(joint > 0)))
    profiles = np.concatenate([np.stack([samples[p][i] for p, i in enumerate(pair)], axis=1) for pair in pairs])
    weights = np.concatenate([np.full(n, joint[pair] / n) for pair in pairs])
    return float(game.cce_gap(profiles, weights / weights.sum()))


def exact_cce(
    game: Any, scorer: ProfileScorer, payoffs: PayoffTable, solver: MetaSolver, observation_spaces: Mapping[str, Any]
) -> dict[str, float]:
    """
    The record's ``cce_gap``: the exact CCE gap of the joint of the pools as they are now (after ``k`` best responses,
    ``mu_k``), where the rule answers with a joint distribution and the game computes the gap (``cce_gap``); each
    member sampled as many times as the table plays each pair. Nothing otherwise.
    """
    if not getattr(solver, "joint", False) or not callable(getattr(game, "cce_gap", None)):
        return {}
    k = min(pool.n_best_responses for pool in scorer.pools.values())
    joint = payoffs.joint_solution(solver, k)  # type: ignore[arg-type]
    members = {agent: [pool.policy(i) for i in range(len(pool))] for agent, pool in scorer.pools.items()}
    gap = exact_cce_gap(game, joint, members, observation_spaces, payoffs.n_episodes, scorer.seed, scorer.deterministic)
    return {"cce_gap": gap}
