"""A run's payoff table: every pair of pool members played once, and the Nash meta-solver's weights from it.

Fictitious play scores its profiles (Eq. 3) from the expected returns of members against members, each pair of the
two pools' members played once on games seeded for that pair (the table and its file: :mod:`sb3_difffp.store.
payoff_file`). The same table is the empirical meta-game of PSRO (Lanctot et al. 2017): with ``weighting="nash"``
each pool's weights are the equilibrium of the zero-sum game between the members (:meth:`PayoffTable.nash_weights`),
solved by linear programming and recomputed from the table whenever they are needed, never read from a manifest.
"""

from collections.abc import Callable
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.common.predict import SupportsPredict
from sb3_difffp.fictitious_play.evaluation import play_episodes
from sb3_difffp.fictitious_play.matrix_games import nash_equilibrium
from sb3_difffp.fictitious_play.meta_solvers import fp_weights
from sb3_difffp.fictitious_play.seeding import pair_seed
from sb3_difffp.store.payoff_file import PayoffTableError, StoredPayoffs

# A game is taken as zero-sum (or constant-sum) when f_0 + f_1 is the same for every pair to within this much,
# relative to the largest return: the meta-solver refuses any other.
CONSTANT_SUM_TOLERANCE = 1e-6


class PayoffTable(StoredPayoffs):
    """
    The run's payoff table (:class:`~sb3_difffp.store.payoff_file.StoredPayoffs`, same arguments), whose missing
    pairs it plays and whose zero-sum meta-game it solves.
    """

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._solutions: dict[tuple[str, int], np.ndarray] = {}

    def _changed(self) -> None:
        self._solutions.clear()

    def play(
        self,
        env_fn: Callable[[], ParallelEnv],
        policy: Callable[[str, int], SupportsPredict],
        save_every: int = 16,
    ) -> int:
        """
        Play every missing pair on its ``n_episodes`` games (:func:`~sb3_difffp.fictitious_play.seeding.pair_seed`),
        saving the table as it goes.

        :param env_fn: builds the two-player game
        :param policy: ``policy(agent, iteration)``, the member of that player and iteration
        :param save_every: pairs between two saves (a killed run plays at most these again)
        :return: the number of pairs played
        """
        missing = self.missing()
        first, second = self.agents
        for count, (i, j) in enumerate(missing, start=1):
            seed = pair_seed(self.seed, i, j)
            policies = {first: policy(first, i), second: policy(second, j)}
            returns = play_episodes(env_fn, policies, self.n_episodes, seed, self.deterministic)
            means = [float(returns[agent].mean()) for agent in self.agents]
            variances = [float(returns[agent].var(ddof=1)) if self.n_episodes > 1 else 0.0 for agent in self.agents]
            self._pairs[(i, j)] = (*means, *variances)  # type: ignore[assignment]
            if count % save_every == 0:
                self.save()
        if missing:
            self._changed()
            self.save()
        return len(missing)

    def nash_weights(self, agent: str, n_best_responses: int) -> np.ndarray:
        """
        The Nash meta-solver's weights of ``agent``'s first ``n_best_responses`` best responses and its initial
        member: its equilibrium strategy in the zero-sum meta-game between those members and as many of the other
        player's (with alternating updates, the first player's newest best response meets one member fewer), the
        payoff ``(f_i - f_-i) / 2``. Of several equilibria, the one nearest to the fictitious-play weights
        (:func:`~sb3_difffp.fictitious_play.matrix_games.nash_equilibrium`).

        :raises PayoffTableError: if those pairs were not played
        :raises ValueError: if the game is not zero-sum (``f_0 + f_1`` differs between pairs)
        """
        key = (agent, int(n_best_responses))
        if key not in self._solutions:
            rows = n_best_responses + 1
            if rows > len(self.members[agent]):
                raise PayoffTableError(
                    f"The payoff table {self.path} lists {len(self.members[agent])} members of {agent!r}, not the "
                    f"{rows} that the weights after {n_best_responses} best responses need."
                )
            columns = min(rows, self._played_against(agent, rows))
            if rows == 1:  # the initial member alone: nothing to solve
                self._solutions[key] = np.ones(1)
                return self._solutions[key].copy()
            if columns == 0:
                raise PayoffTableError(f"The payoff table {self.path} has not played {agent}'s members: play its pairs first.")
            other = self.agents[1 - self.agents.index(agent)]
            own, _ = self.block(agent, rows, columns)
            theirs = self.block(other, columns, rows)[0].T
            total = own + theirs
            if np.ptp(total) > CONSTANT_SUM_TOLERANCE * max(1.0, float(np.abs(own).max()), float(np.abs(theirs).max())):
                raise ValueError(
                    f"weighting='nash' needs a zero-sum game, but the players' returns in {self.path} sum to values from "
                    f"{total.min():.6g} to {total.max():.6g}: use a zero-sum game (e.g. racing's zero_sum=True), or another "
                    "weighting."
                )
            _, weights, _ = nash_equilibrium(
                (own - theirs) / 2.0, fp_weights("fictitious", rows - 1), fp_weights("fictitious", columns - 1)
            )
            self._solutions[key] = weights
        return self._solutions[key].copy()
