"""
A run's average strategies as policies, and their scores: the pools' mixtures and, with ``average="distilled"``, the
distilled policies (:mod:`~sb3_difffp.fictitious_play.distillation`), each with SB3's ``predict``, scored by Eq. 3
and, on a game with an exact analysis, by the exact NashConv.
"""

from typing import TYPE_CHECKING, Any

from sb3_difffp.fictitious_play.distillation import distil_average, distilled_policy
from sb3_difffp.fictitious_play.evaluation import sampled_returns
from sb3_difffp.fictitious_play.exact import exact_nash_conv
from sb3_difffp.fictitious_play.exploitability import exploitability_from_returns
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.scoring import scorer
from sb3_difffp.fictitious_play.seeding import evaluation_seed

if TYPE_CHECKING:
    from sb3_difffp.fictitious_play.trainer import FictitiousPlay

EXACT_DISTILLED_SAMPLES = 50_000
"""The fewest samples of a distilled policy that its exact NashConv is computed from. Where a mixture of pure members
is scored exactly (each member a point of its weight), a distilled policy is scored from its samples, and the
sampling error enters the NashConv: on hide-and-seek a hider's share ``p`` of one end costs ``|2 p - 1|``, whose mean
from ``n`` samples of the equilibrium is ``0.8 / sqrt(n)``: 0.024 at 1,100 samples (100 per member of an 11-member
pool), 0.004 at 50,000."""


class AverageStrategies:
    """The average strategies of :class:`~sb3_difffp.fictitious_play.FictitiousPlay` (a part of it)."""

    def mixture_policy(
        self: "FictitiousPlay", agent: str, seed: int | None = None, n_best_responses: int | None = None
    ) -> MixturePolicy:
        """
        Player ``agent``'s average strategy as its pool's mixture (one member drawn per episode), now or as it was
        after ``n_best_responses`` iterations, whatever the run's ``average``.
        """
        if agent not in self.pools:
            raise ValueError(f"Unknown player {agent!r}: the players are {self.agents}.")
        return self.pools[agent].mixture(seed=seed, n_best_responses=n_best_responses)

    def average_policy(
        self: "FictitiousPlay", agent: str, seed: int | None = None, n_best_responses: int | None = None
    ) -> Any:
        """
        Player ``agent``'s average strategy, now or as it was after ``n_best_responses`` iterations: with
        ``average="mixture"`` its pool's mixture (:meth:`mixture_policy`); with ``average="distilled"`` the policy it
        was distilled into (a :class:`~sb3_difffp.fictitious_play.distillation.DistilledAverage`, read from its verified
        files; after 0 iterations the uniform initial member), its samples seeded from ``seed``.
        """
        if self.average == "mixture" or agent not in self.pools:
            return self.mixture_policy(agent, seed, n_best_responses)
        n = self.pools[agent].n_best_responses if n_best_responses is None else n_best_responses
        if n != 0 and n not in self.distilled_iterations(agent):
            raise ValueError(f"{agent!r} has no distilled average after {n!r} iterations (done: {self.iteration}).")
        policy = distilled_policy(self, agent, int(n), seed)
        if n == 0:
            policy.reseed(seed)
        return policy

    def distilled_iterations(self: "FictitiousPlay", agent: str) -> list[int]:
        """The iterations after which ``agent``'s distilled average is on disk."""
        from sb3_difffp.store.distilled import distilled_iterations

        return distilled_iterations(self.run_dir.distilled(agent))

    def exact_nash_conv(self: "FictitiousPlay", samples_per_member: int | None = None, average: str = "mixture") -> float:
        """
        The exact NashConv of the current average profile on a game with an exact analysis (an
        :class:`~sb3_difffp.fictitious_play.exact.ExactGame`, such as the one-shot games): each member's
        actions are sampled on the game's constant observation, weighted by the member's weight. With
        ``average="distilled"``, of the distilled profile: as many samples of each distilled policy as its pool has
        members, times ``samples_per_member``, and at least :data:`EXACT_DISTILLED_SAMPLES`.
        """
        if self._exact is None:
            raise ValueError("This game has no exact analysis (no nash_conv method): use the learned exploitability.")
        n = samples_per_member or self.eval_episodes
        if average == "mixture":
            return scorer(self).exact_nash_conv(self._exact, self.observation_spaces, n)
        profile = {agent: MixturePolicy.of(self.average_policy(agent)) for agent in self.agents}
        samples = max(n * max(len(pool) for pool in self.pools.values()), EXACT_DISTILLED_SAMPLES)
        return exact_nash_conv(self._exact, profile, self.observation_spaces, samples, self.seed)

    def update_distilled_averages(self: "FictitiousPlay", k: int, best_responses: dict[str, Any]) -> dict[str, float]:
        """
        Distil each player's average after iteration ``k + 1`` (or read it back), and score the distilled profile: Eq. 3
        of the profile of iteration ``k``'s distilled averages with the iteration's best responses, on
        ``eval_episodes`` games of :func:`~sb3_difffp.fictitious_play.seeding.evaluation_seed` (keys
        ``distilled/...``), and, on an exact game, the exact NashConv of the new distilled profile
        (``distilled/nash_conv``).
        """
        averages = {agent: distilled_policy(self, agent, k) for agent in self.agents}
        seed, n, deterministic = evaluation_seed(self.seed, k), self.eval_episodes, self.deterministic_members
        average_returns = sampled_returns(self.env_fn, averages, n, seed, deterministic)
        best_response_returns = {
            agent: sampled_returns(self.env_fn, {**averages, agent: model}, n, seed, deterministic)[agent]
            for agent, model in best_responses.items()
        }
        scores = exploitability_from_returns(best_response_returns, average_returns)
        record = {f"distilled/{key}": value for key, value in scores.record().items()}
        for agent in self.agents:
            distil_average(self, agent, k)
        if self._exact is not None:
            record["distilled/nash_conv"] = self.exact_nash_conv(average="distilled")
        return record
