"""Playing two policies against each other, and the exploitability of a profile (Eq. 3 of the paper).

``eps_i = f_i(BR_i, pi^-i) - f_i(pi^i, pi^-i)`` and the total ``eps = sum_i eps_i`` (OpenSpiel calls the
total NashConv and divides it by the number of players for its "exploitability"). ``f_i`` is player i's
undiscounted expected return. Against a mixture, ``f`` is computed exactly by its weights,
``sum_j w_j f(., m_j)``, over the same evaluation seeds for every pairing, so both terms of ``eps_i`` see the
same games (DESIGN.md §4).
"""

from collections.abc import Callable
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.fictitious_play.mixture import _SEED_BOUND, MixturePolicy, SupportsPredict, seeded_predict


def play_episodes(
    env_fn: Callable[[], ParallelEnv],
    policies: dict[str, SupportsPredict],
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = False,
) -> dict[str, np.ndarray]:
    """
    Undiscounted returns of ``n_episodes`` episodes, one policy per player: :func:`play_games` without the
    outcomes.

    :return: agent name -> returns, shape (n_episodes,)
    """
    return play_games(env_fn, policies, n_episodes, seed, deterministic)[0]


def play_games(
    env_fn: Callable[[], ParallelEnv],
    policies: dict[str, SupportsPredict],
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = False,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """
    Undiscounted returns and outcomes of ``n_episodes`` episodes, one policy per player, all episodes run in
    lockstep so that each policy makes one batched ``predict`` call per step.

    Episode ``e`` resets its game with seed ``seed + e``; the policies' sampling is seeded from ``seed`` and
    leaves torch's global RNG alone, so the same call gives the same returns.

    :param env_fn: builds one two-player ParallelEnv
    :param policies: agent name -> policy with SB3's ``predict`` (a MixturePolicy plays a fresh member draw per
        episode)
    :param n_episodes: number of episodes
    :param seed: evaluation seed
    :param deterministic: passed to every ``predict``
    :return: (returns, outcomes): agent name -> returns, shape (n_episodes,), and agent name -> the outcome in the
        agent's last info (``"win"``, ``"loss"``, ``"draw"``; ``""`` where the game reports none), shape (n_episodes,)
    """
    envs = [env_fn() for _ in range(n_episodes)]
    agents = list(envs[0].possible_agents)
    missing = set(agents) - set(policies)
    if missing:
        raise ValueError(f"No policy for player(s) {sorted(missing)}: give one policy per player of {agents}.")
    rng = np.random.default_rng(seed)
    observations = [env.reset(seed=seed + e)[0] for e, env in enumerate(envs)]
    returns = {agent: np.zeros(n_episodes) for agent in agents}
    outcomes = {agent: np.full(n_episodes, "", dtype=object) for agent in agents}
    states: dict[str, Any] = {}
    for agent in agents:
        policy = policies[agent]
        if isinstance(policy, MixturePolicy):
            # A mixture plays one member per episode, drawn from its generator, which the evaluation seed fixes.
            policy.reseed(int(rng.integers(_SEED_BOUND)))
            states[agent] = policy.draw(n_episodes)
    while True:
        live = [e for e, env in enumerate(envs) if env.agents]
        if not live:
            break
        actions: dict[int, dict[str, np.ndarray]] = {e: {} for e in live}
        for agent in agents:
            rows = [e for e in live if agent in envs[e].agents]
            if not rows:
                continue
            batch = np.stack([observations[e][agent] for e in rows])
            policy = policies[agent]
            if isinstance(policy, MixturePolicy):
                keep = np.zeros(len(rows), dtype=bool)
                state = states[agent][rows]
                batch_actions, _ = policy.predict(batch, state=state, episode_start=keep, deterministic=deterministic)
            else:
                batch_actions, _ = seeded_predict(policy, batch, int(rng.integers(_SEED_BOUND)), deterministic=deterministic)
            for e, action in zip(rows, np.asarray(batch_actions)):
                actions[e][agent] = action
        for e in live:
            observations[e], rewards, _, _, infos = envs[e].step(actions[e])
            for agent, reward in rewards.items():
                returns[agent][e] += float(reward)
            for agent, info in infos.items():
                if agent in outcomes and isinstance(info, dict) and "outcome" in info:
                    outcomes[agent][e] = info["outcome"]
    for env in envs:
        env.close()
    return returns, outcomes


def mixture_members(policy: Any) -> tuple[list[SupportsPredict], np.ndarray]:
    """The members and weights of an average strategy (one member of weight 1 for a plain policy)."""
    if isinstance(policy, MixturePolicy):
        return list(policy.policies), np.asarray(policy.weights, dtype=np.float64)
    return [policy], np.ones(1)


def expected_returns(
    env_fn: Callable[[], ParallelEnv],
    policies: dict[str, Any],
    n_episodes: int,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """
    Both players' expected undiscounted returns of a profile, exact over both mixtures' weights: every pair of
    members plays the same ``n_episodes`` seeded episodes, once, and each player's return is weighted by the pair's
    weight. The standard errors combine the pairs' by their weights, as if independent.

    :param policies: agent name -> a policy or a MixturePolicy, one per player
    :return: agent name -> (mean, standard error)
    """
    agents = list(policies)
    if len(agents) != 2:
        raise ValueError(f"expected_returns needs one policy for each of two players, got {agents}.")
    (first, second), members = agents, {agent: mixture_members(policies[agent]) for agent in agents}
    means, variances = dict.fromkeys(agents, 0.0), dict.fromkeys(agents, 0.0)
    for member, weight in zip(*members[first]):
        if weight == 0:
            continue
        for other_member, other_weight in zip(*members[second]):
            if other_weight == 0:
                continue
            returns = play_episodes(env_fn, {first: member, second: other_member}, n_episodes, seed)
            w = weight * other_weight
            for agent in agents:
                means[agent] += w * returns[agent].mean()
                variances[agent] += w**2 * returns[agent].var(ddof=1) / n_episodes if n_episodes > 1 else 0.0
    return {agent: (float(means[agent]), float(np.sqrt(variances[agent]))) for agent in agents}


def expected_return(
    env_fn: Callable[[], ParallelEnv],
    agent: str,
    policy: Any,
    opponent: Any,
    n_episodes: int,
    seed: int = 0,
) -> tuple[float, float]:
    """
    ``f_agent(policy, opponent)``: the agent's expected undiscounted return, exact over both mixtures' weights
    (see :func:`expected_returns`), with its standard error.

    :return: (mean, standard error)
    """
    env = env_fn()
    other = next(a for a in env.possible_agents if a != agent)
    env.close()
    return expected_returns(env_fn, {agent: policy, other: opponent}, n_episodes, seed)[agent]
