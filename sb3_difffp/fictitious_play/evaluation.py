"""Playing two policies against each other, and the expected returns of a profile.

``f_i(pi^i, pi^-i)``, player i's undiscounted expected return, is the quantity both terms of the exploitability
(Eq. 3, :mod:`sb3_difffp.fictitious_play.exploitability`) are made of. Against a mixture it is computed exactly by
the weights, ``sum_j w_j f(., m_j)``, every pairing of members on the same evaluation seeds, so that two profiles
scored with one seed see the same games.
"""

import functools
import itertools
import math
import operator
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.common.predict import SupportsPredict
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.seeding import episode_seed
from sb3_difffp.fictitious_play.sharing import as_rows, from_rows, rows_per_observation, shared_slots


def finite_rewards(rewards: dict[str, Any], step: int) -> dict[str, Any]:
    """
    ``rewards`` as the game gave them at ``step`` of an episode (1-based), refused where one is not a finite number:
    one NaN would make every return, payoff and exploitability after it NaN without a word.
    """
    for agent, reward in rewards.items():
        try:
            finite = math.isfinite(float(reward))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise ValueError(
                f"The game gave player {agent!r} a reward of {reward!r} at step {step} of an episode: rewards must be "
                "finite numbers."
            )
    return rewards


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
    deterministic: bool | Mapping[str, bool] = False,
    pairs: Mapping[str, list[tuple[np.ndarray, np.ndarray]]] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """
    Undiscounted returns and outcomes of ``n_episodes`` episodes, one policy per player, all episodes run in
    lockstep so that each policy makes one batched ``predict`` call per step.

    Episode ``e`` resets its game with seed ``seed + e``; the policies' sampling is seeded from ``seed`` and
    leaves torch's global RNG alone, so the same call gives the same returns.

    :param env_fn: builds one two-player ParallelEnv
    :param policies: agent name -> policy with SB3's ``predict``, each taken as an average strategy by
        :meth:`MixturePolicy.of <sb3_difffp.fictitious_play.mixture.MixturePolicy.of>` (a mixture draws a member per
        episode)
    :param n_episodes: number of episodes
    :param seed: evaluation seed
    :param deterministic: passed to every ``predict``, or per player (agent name -> bool), where the two players'
        policies come from runs whose members play differently (a tournament's)
    :param pairs: agent -> a list to which each step's (observations, actions) of that player are appended, as its
        policy saw and played them (one row per agent of a team that shares it): a behaviour strategy's own play
    :return: (returns, outcomes): agent name -> returns, shape (n_episodes,), and agent name -> the outcome in the
        agent's last info (``"win"``, ``"loss"``, ``"draw"``; ``""`` where the game reports none), shape (n_episodes,)
    """
    envs = [env_fn() for _ in range(n_episodes)]
    agents = list(envs[0].possible_agents)
    missing = set(agents) - set(policies)
    if missing:
        raise ValueError(f"No policy for player(s) {sorted(missing)}: give one policy per player of {agents}.")
    if isinstance(deterministic, Mapping) and set(agents) - set(deterministic):
        raise ValueError(f"deterministic names players {sorted(deterministic)}: give one bool per player of {agents}.")
    rng = np.random.default_rng(seed)
    observations = [env.reset(seed=episode_seed(seed, e))[0] for e, env in enumerate(envs)]
    returns = {agent: np.zeros(n_episodes) for agent in agents}
    steps = [0] * n_episodes
    outcomes = {agent: np.full(n_episodes, "", dtype=object) for agent in agents}
    strategies = {agent: MixturePolicy.of(policies[agent]) for agent in agents}
    modes = {agent: bool(deterministic[agent] if isinstance(deterministic, Mapping) else deterministic) for agent in agents}
    members = {agent: strategy.start_episodes(n_episodes, rng) for agent, strategy in strategies.items()}
    slots = {agent: shared_slots(envs[0], agent) for agent in agents}
    while True:
        live = [e for e, env in enumerate(envs) if env.agents]
        if not live:
            break
        actions: dict[int, dict[str, np.ndarray]] = {e: {} for e in live}
        for agent in agents:
            rows = [e for e in live if agent in envs[e].agents]
            if not rows:
                continue
            # A team sharing one policy acts from its agents' rows, every row with the member of its episode.
            batch = as_rows(np.stack([observations[e][agent] for e in rows]), slots[agent])
            row_members = np.repeat(members[agent][rows], rows_per_observation(slots[agent]))
            batch_actions = strategies[agent].act_episodes(row_members, batch, rng, deterministic=modes[agent])
            if pairs is not None and agent in pairs:
                pairs[agent].append((batch, np.asarray(batch_actions)))
            for e, action in zip(rows, from_rows(batch_actions, len(rows), slots[agent])):
                actions[e][agent] = action
        for e in live:
            observations[e], rewards, _, _, infos = envs[e].step(actions[e])
            steps[e] += 1
            for agent, reward in finite_rewards(rewards, steps[e]).items():
                returns[agent][e] += float(reward)
            for agent, info in infos.items():
                if agent in outcomes and isinstance(info, dict) and "outcome" in info:
                    outcomes[agent][e] = info["outcome"]
    for env in envs:
        env.close()
    return returns, outcomes


def sampled_returns(
    env_fn: Callable[[], ParallelEnv],
    policies: dict[str, Any],
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = False,
) -> dict[str, tuple[float, float]]:
    """
    Both players' mean undiscounted returns of a profile over ``n_episodes`` seeded episodes, each mixture drawing a
    member per episode with its weight: an unbiased estimate of :func:`expected_returns`, whose cost does not grow
    with the mixtures' sizes.

    :return: agent name -> (mean, standard error of the mean)
    """
    returns = play_episodes(env_fn, policies, n_episodes, seed, deterministic)
    return {
        agent: (float(r.mean()), float(r.std(ddof=1) / math.sqrt(n_episodes)) if n_episodes > 1 else 0.0)
        for agent, r in returns.items()
    }


def expected_returns(
    env_fn: Callable[[], ParallelEnv],
    policies: dict[str, Any],
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = False,
) -> dict[str, tuple[float, float]]:
    """
    Both players' expected undiscounted returns of a profile, exact over both mixtures' weights: every pair of
    members plays the same ``n_episodes`` seeded episodes, once, and each player's return is weighted by the pair's
    weight. The standard errors combine the pairs' by their weights, as if independent.

    :param policies: agent name -> a policy or a MixturePolicy, one per player
    :param deterministic: every member plays its deterministic action
    :return: agent name -> (mean, standard error)
    """
    agents = list(policies)
    if len(agents) < 2:
        raise ValueError(f"expected_returns needs one policy for each of two or more players, got {agents}.")
    strategies = {agent: MixturePolicy.of(policies[agent]) for agent in agents}
    means, variances = dict.fromkeys(agents, 0.0), dict.fromkeys(agents, 0.0)
    # Every profile of members of positive weight, the first player's slowest (n players: the product of mixtures).
    choices = [[(m, w) for m, w in zip(strategies[a].policies, strategies[a].weights) if w != 0] for a in agents]
    for profile in itertools.product(*choices):
        members = {agent: member for agent, (member, _) in zip(agents, profile)}
        returns = play_episodes(env_fn, members, n_episodes, seed, deterministic)
        w = functools.reduce(operator.mul, (weight for _, weight in profile))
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
    deterministic: bool = False,
) -> tuple[float, float]:
    """
    ``f_agent(policy, opponent)``: the agent's expected undiscounted return, exact over both mixtures' weights
    (see :func:`expected_returns`), with its standard error; in a game of n >= 3 players ``opponent`` is a dict from
    each other player to its policy or mixture.

    :return: (mean, standard error)
    """
    if isinstance(opponent, Mapping):
        return expected_returns(env_fn, {agent: policy, **opponent}, n_episodes, seed, deterministic)[agent]
    env = env_fn()
    other = next(a for a in env.possible_agents if a != agent)
    env.close()
    return expected_returns(env_fn, {agent: policy, other: opponent}, n_episodes, seed, deterministic)[agent]
