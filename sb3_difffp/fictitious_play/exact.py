"""
The exact NashConv of games that compute it themselves (the one-shot games, of two or more players): a profile of
mixtures, each member's actions sampled on the game's constant observation and weighted by its member's weight.
"""

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces

from sb3_difffp.common.predict import seeded_predict
from sb3_difffp.fictitious_play import seeding
from sb3_difffp.fictitious_play.mixture import MixturePolicy


@runtime_checkable
class ExactGame(Protocol):
    """
    A game that computes the exact NashConv of a profile of sampled actions, as the one-shot games do (best responses
    searched over a grid): ``nash_conv(actions_0, ..., actions_{n-1}, weights_0, ..., weights_{n-1})``, the players'
    weighted samples in player order, then their weights. For two players that is
    :meth:`~sb3_difffp.envs.one_shot.OneShotZeroSumGame.nash_conv`'s ``(actions_0, actions_1, weights_0, weights_1)``;
    :class:`~sb3_difffp.envs.general_sum.OneShotGeneralSumGame` takes it for any number of players.
    """

    def nash_conv(self, *samples: Any) -> float:
        """The NashConv of the profile of the players' weighted empirical distributions of actions."""
        ...


def member_samples(
    members: Sequence[Any], space: spaces.Box, index: int, n: int, seed: int, deterministic: bool = False
) -> list[np.ndarray]:
    """
    Each member's ``n`` actions on the game's constant (zero) observation, shape ``(n, action size)``: the samples the
    exact measures (NashConv, the CCE gap) weigh, member ``position`` of player ``index`` seeded by
    :func:`~sb3_difffp.fictitious_play.seeding.exact_sample_seed`.
    """
    observation = np.zeros((n, *space.shape), dtype=space.dtype)
    found = []
    for position, member in enumerate(members):
        actions, _ = seeded_predict(member, observation, seeding.exact_sample_seed(seed, index, position), deterministic)
        found.append(np.asarray(actions).reshape(n, -1))
    return found


def exact_nash_conv(
    game: ExactGame,
    average_policies: Mapping[str, MixturePolicy],
    observation_spaces: Mapping[str, spaces.Box],
    samples_per_member: int,
    seed: int,
    deterministic: bool = False,
) -> float:
    """
    The exact NashConv of a profile of mixtures: each member's actions are sampled ``samples_per_member`` times on
    the game's constant (zero) observation, each sample weighted by its member's weight over the number of samples
    (with ``deterministic``, each member's deterministic action, a point mass).

    :param game: the game, for any number of players (the profile's, :class:`ExactGame`)
    :param average_policies: agent -> its average strategy, in player order
    :param observation_spaces: agent -> its observation space (the shape and dtype of the zero observation)
    :param seed: the run's seed, which the samples' seeds derive from
    """
    n = samples_per_member
    samples = []
    for index, (agent, mixture) in enumerate(average_policies.items()):
        actions = member_samples(mixture.policies, observation_spaces[agent], index, n, seed, deterministic)
        action_weights = [np.full(n, weight / n) for weight in mixture.weights]
        samples.append((np.concatenate(actions), np.concatenate(action_weights)))
    # Every player's samples, then every player's weights: (actions_0, actions_1, weights_0, weights_1) for two.
    return float(game.nash_conv(*(actions for actions, _ in samples), *(weights for _, weights in samples)))
