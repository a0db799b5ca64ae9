"""A run's payoff table: every pair of pool members played once, and the meta-solvers' weights from it.

Fictitious play scores its profiles (Eq. 3) from the expected returns of members against members, each pair of the
two pools' members played once on games seeded for that pair (the table and its file: :mod:`sb3_difffp.store.
payoff_file`). The same table is the empirical meta-game of PSRO (Lanctot et al. 2017): with a meta-solver
(``weighting="nash"``, ``"prd"``, ``"cce"``: :mod:`~sb3_difffp.fictitious_play.payoff_solvers`) each pool's weights
are its player's meta-strategy in the zero-sum game between the members (:meth:`PayoffTable.meta_game`), solved and
recomputed from the table whenever they are needed (:meth:`PayoffTable.solution`), never read from a manifest.
"""

from collections.abc import Callable
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.common.predict import SupportsPredict
from sb3_difffp.fictitious_play.evaluation import play_episodes
from sb3_difffp.fictitious_play.meta_games import is_constant_sum
from sb3_difffp.fictitious_play.meta_solvers import fp_weights
from sb3_difffp.fictitious_play.payoff_solvers import NashSolver, PayoffSolver
from sb3_difffp.fictitious_play.seeding import pair_seed
from sb3_difffp.store.payoff_file import PayoffTableError, StoredPayoffs


class PayoffTable(StoredPayoffs):
    """
    The run's payoff table (:class:`~sb3_difffp.store.payoff_file.StoredPayoffs`, same arguments), whose missing
    pairs it plays and whose zero-sum meta-game it gives its meta-solvers.
    """

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._solutions: dict[tuple[str, str, int], np.ndarray] = {}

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

    def meta_game(self, agent: str, n_best_responses: int) -> np.ndarray:
        """
        The empirical meta-game of ``agent``'s first ``n_best_responses`` best responses and its initial member
        against as many of the other player's (with alternating updates, the first player's newest best response
        meets one member fewer), ``agent`` first: the payoff tensor ``np.stack([M, -M])``
        (:mod:`~sb3_difffp.fictitious_play.meta_games`) of the zero-sum payoff ``M = (f_i - f_-i) / 2``.

        :raises PayoffTableError: if those pairs were not played
        :raises ValueError: if the game is not zero-sum (``f_0 + f_1`` differs between pairs)
        """
        rows = n_best_responses + 1
        if rows > len(self.members[agent]):
            raise PayoffTableError(
                f"The payoff table {self.path} lists {len(self.members[agent])} members of {agent!r}, not the "
                f"{rows} that the weights after {n_best_responses} best responses need."
            )
        columns = min(rows, self._played_against(agent, rows))
        if columns == 0:
            raise PayoffTableError(f"The payoff table {self.path} has not played {agent}'s members: play its pairs first.")
        other = self.agents[1 - self.agents.index(agent)]
        own, _ = self.block(agent, rows, columns)
        theirs = self.block(other, columns, rows)[0].T
        if not is_constant_sum(np.stack([own, theirs])):
            total = own + theirs
            raise ValueError(
                f"The meta-solvers need a zero-sum game, but the players' returns in {self.path} sum to values from "
                f"{total.min():.6g} to {total.max():.6g}: use a zero-sum game (e.g. racing's zero_sum=True), or a "
                "mixing-rate weighting such as 'fictitious'."
            )
        payoff = (own - theirs) / 2.0
        return np.stack([payoff, -payoff])

    def solution(self, solver: PayoffSolver, agent: str, n_best_responses: int) -> np.ndarray:
        """
        ``solver``'s weights of ``agent``'s first ``n_best_responses`` best responses and its initial member: its
        meta-strategy in :meth:`meta_game`, ties broken toward the fictitious-play weights. Kept until the table
        changes.

        :raises PayoffTableError: if those pairs were not played
        :raises ValueError: if the game is not zero-sum
        """
        key = (solver.label, agent, int(n_best_responses))
        if key not in self._solutions:
            if n_best_responses == 0:  # the initial member alone: nothing to solve
                if not self.members[agent]:
                    self.meta_game(agent, 0)  # refuses a table without the member
                self._solutions[key] = np.ones(1)
            else:
                game = self.meta_game(agent, n_best_responses)
                priors = [fp_weights("fictitious", size - 1) for size in game.shape[1:]]
                self._solutions[key] = np.asarray(solver.meta_strategies(game, priors)[0], dtype=float)
        return self._solutions[key].copy()

    def nash_weights(self, agent: str, n_best_responses: int) -> np.ndarray:
        """The Nash meta-solver's weights (:class:`~sb3_difffp.fictitious_play.payoff_solvers.NashSolver`, by
        :meth:`solution`): of several equilibria, the one nearest to the fictitious-play weights."""
        return self.solution(NashSolver(self), agent, n_best_responses)
