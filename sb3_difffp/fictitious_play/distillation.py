"""The average strategy as one policy: fictitious play's supervised step, done by a diffusion model.

With ``average="distilled"``, after each iteration's update (Algorithm 1, line 5) each player's average strategy
``pi^i_{k+1}``, the mixture of its pool, is also fitted into ONE policy, as FSP and NFSP do (Heinrich et al. 2015,
arXiv 1506.00051 and 2016, arXiv 1603.01121): a :class:`~sb3_difffp.diffusion.policies.DiffusionPolicy` trained by the
DDPM loss (Ho et al. 2020, Eq. 14) on (observation, action) pairs of the mixture's own play, or, as a control, a squashed
Gaussian of SAC's actor shape (:class:`~sb3_difffp.common.gaussian.SquashedGaussianPolicy`) by maximum likelihood.

The pairs come from episodes in which the mixture plays as it does everywhere else, one member per episode, kept until
the episode ends, against the other player's average strategy (its mixture); the episodes are shared out between the
members in proportion to their weights (:func:`member_quotas`), not drawn: a draw of 300 episodes gives a member of
weight 1/2 a share with a standard deviation of 0.029, which becomes the fitted policy's mass. Their distribution at a
state is then the realisation-weighted average of the members' strategies, each member weighted by its mixture
weight times the probability that it reaches the state (XFP, Heinrich et al. 2015, Theorem 7): the average
behaviour strategy that is equivalent to the mixture. Relabelling states by every member in turn would weight the
members by their mixture weights at every state instead, a different strategy in a sequential game.

The members are played again at every iteration (no reservoir): the pairs are a sample of ``pi^i_{k+1}`` itself
whatever the weighting rule, where a reservoir of past play holds the fictitious ``1 / k`` average only, and cannot
follow the ``"nash"`` weights, which move mass between old members. Nothing but the policies is then kept between
iterations, and a resumed run fits the same pairs again. Each fit starts from the previous iteration's policy (its
weights; a fresh optimizer), its budget is ``distill_kwargs``, and its seed its own stream
(:func:`~sb3_difffp.fictitious_play.seeding.distillation_seed`).
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.policies import BasePolicy

from sb3_difffp.common.gaussian import SquashedGaussianPolicy
from sb3_difffp.common.imports import class_path
from sb3_difffp.common.predict import Observation, check_seed, global_rngs_preserved, seeded_predict
from sb3_difffp.diffusion.ddpm import DEFAULT_BETA_SCHEDULE, DEFAULT_DIFFUSION_STEPS, x0_variances
from sb3_difffp.diffusion.policies import DiffusionPolicy
from sb3_difffp.fictitious_play.evaluation import play_games
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.seeding import distillation_seed, draw_seed
from sb3_difffp.store.distilled import load_distilled, read_distilled_record, save_distilled
from sb3_difffp.store.policy_files import PolicyArguments, StoredPolicy
from sb3_difffp.store.run_directory import RunDirectory

AVERAGES = ("mixture", "distilled")
"""What :meth:`~sb3_difffp.fictitious_play.FictitiousPlay.average_policy` returns: the pool's mixture or one policy."""
OPPONENTS = ("mixture", "distilled")
"""What a best response trains against: the other player's mixture, or its distilled average (NFSP's use)."""
DISTILLED_POLICIES = {"diffusion": DiffusionPolicy, "gaussian": SquashedGaussianPolicy}
"""The policies an average is distilled into: the package's diffusion policy, or the Gaussian control."""
DISTILLER = "sb3_difffp.fictitious_play.distillation:fit_average"
"""The name a distilled policy's file gives as the algorithm that trained it (information, never imported)."""

DISTILL_DEFAULTS: dict[str, Any] = {
    "policy": "diffusion",
    "episodes": 1000,
    "gradient_steps": 1000,
    "batch_size": 1024,
    "learning_rate": 1e-3,
    "tau": 0.01,
    "policy_kwargs": {},
}
"""``distill_kwargs``: the policy, the episodes of the mixture's play per player and iteration, the fit's gradient
steps, batch size and Adam learning rate, the Polyak coefficient of the weights it keeps (SB3's ``tau``: the fit
returns the running average ``w <- (1 - tau) w + tau theta`` of its steps' weights; 1 keeps the last step's), and the
policy's keyword arguments (over :data:`POLICY_DEFAULTS`). The masses of a fitted mixture's modes move with the
gradient noise of the last steps; the batch of 1,024 and the average over about the last 100 steps hold them to about
0.005 of the data's (where 256 and the last step's weights left 0.03)."""

POLICY_DEFAULTS: dict[str, dict[str, Any]] = {
    # The geometric schedule's finest noise level is narrower than a sharp mode (diffusion/ddpm.py), so a mixture of
    # pure strategies stays one point per member, where vp's last step spreads each over its neighbourhood.
    # A DiffusionPolicy always carries critics: unused here, they are one small network. Its deterministic action is one
    # observation-keyed DDIM sample, which needs no critic (never used to score: see DistilledAverage).
    # v-prediction: at the coarsest step an epsilon network's error reaches the clean action multiplied by
    # sqrt(1 / abar_T - 1) = 12.5, and that step decides how much mass each mode gets (50/50 data fitted to 0.44-0.55).
    "diffusion": {
        "net_arch": {"pi": [256, 256], "qf": [16]},
        "n_diffusion_steps": DEFAULT_DIFFUSION_STEPS,
        "beta_schedule": DEFAULT_BETA_SCHEDULE,
        "prediction": "v",
        "n_critics": 1,
        "deterministic_candidates": 1,
    },
    "gaussian": {"net_arch": [256, 256]},
}
_EPISODES_PER_CALL = 100  # games played side by side in one call: memory stays bounded whatever the budget


def policy_kwargs(settings: dict[str, Any]) -> dict[str, Any]:
    """The distilled policy's keyword arguments: the defaults of its kind, replaced key by key by the settings'."""
    return {**POLICY_DEFAULTS[settings["policy"]], **settings["policy_kwargs"]}


def new_policy(settings: dict[str, Any], observation_space: spaces.Space, action_space: spaces.Space, seed: int) -> BasePolicy:
    """A new distilled policy, its initial weights from ``seed`` (the global random states left as they were)."""
    rate = settings["learning_rate"]
    with global_rngs_preserved():
        th.manual_seed(seed)
        policy = DISTILLED_POLICIES[settings["policy"]](
            observation_space, action_space, lambda _: rate, **policy_kwargs(settings)
        )
    return policy.to("cpu")


def fit_average(
    policy: BasePolicy, observations: np.ndarray, actions: np.ndarray, settings: dict[str, Any], seed: int
) -> float:
    """
    Fit ``policy`` to the (observation, action) pairs: ``gradient_steps`` Adam steps on batches drawn with replacement,
    of the DDPM loss (a diffusion policy) or the negative log-likelihood (the Gaussian control), seeded by ``seed``
    (the global random states left as they were). The policy keeps the Polyak average of the steps' weights (``tau``),
    and a diffusion policy the error of its clean-action estimate per step over the pairs (its ``x0_variances``).

    :return: the mean loss of the last tenth of the steps
    """
    diffusion = isinstance(policy, DiffusionPolicy)
    network = policy.actor if diffusion else policy
    optimizer = network.optimizer
    scaled = np.clip(policy.scale_action(np.asarray(actions, dtype=np.float64)), -1.0, 1.0)
    obs = th.as_tensor(np.asarray(observations), dtype=th.float32)
    targets = th.as_tensor(scaled, dtype=th.float32).reshape(len(obs), -1)
    losses = []
    with global_rngs_preserved():
        th.manual_seed(seed)
        rng = np.random.default_rng(seed)
        policy.set_training_mode(True)
        steps = settings["gradient_steps"]
        parameters = list(network.parameters())
        averaged = [parameter.detach().clone() for parameter in parameters]
        for step in range(steps):
            for group in optimizer.param_groups:  # decayed linearly to 0: the last steps settle the modes' masses
                group["lr"] = settings["learning_rate"] * (1 - step / steps)
            rows = th.as_tensor(rng.integers(len(obs), size=settings["batch_size"]))
            loss = network.loss(obs[rows], targets[rows])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            with th.no_grad():
                for mean, parameter in zip(averaged, parameters):
                    mean.lerp_(parameter, settings["tau"])
            losses.append(float(loss.detach()))
        with th.no_grad():
            for parameter, mean in zip(parameters, averaged):
                parameter.copy_(mean)
        policy.set_training_mode(False)
        if diffusion:
            # The ancestral steps widened by the fitted error of the clean-action estimate: with the posterior's variance
            # alone the first steps are too narrow and a mode of weight 1/3 gets 0.30 of the mass.
            features = network.extract_features(obs, network.features_extractor)
            generator = th.Generator().manual_seed(seed)
            policy.set_x0_variances(x0_variances(network.denoiser, network.schedule, targets, features, generator).tolist())
    return float(np.mean(losses[-max(1, len(losses) // 10) :]))


class DistilledAverage:
    """
    A distilled average strategy with SB3's ``predict``: its policy's samples, each call seeded from the average's own
    generator (torch's global generator is left as it was). ``deterministic`` is ignored, as a mixture's member draw
    ignores it: the policy's randomness is the average strategy it stands for, also where the members play their
    deterministic actions (``deterministic_members``).

    :param stored: the fitted policy (with the arguments that rebuild it)
    :param iteration: the iterations of the average strategy it was fitted to
    :param seed: seed of the generator (None: fresh entropy)
    """

    def __init__(self, stored: StoredPolicy, iteration: int, seed: int | None = None):
        self.stored = stored
        self.iteration = int(iteration)
        self.observation_space = stored.observation_space
        self.action_space = stored.action_space
        self.reseed(seed)

    def reseed(self, seed: int | None) -> None:
        """
        Restart from ``seed`` (None: fresh entropy): the next call samples with ``seed`` itself, later ones with seeds
        drawn from a generator of ``seed``, made when first needed (an opponent is reseeded at every call, and making a
        generator costs as much as a fifth of the call).
        """
        self._seed, self._rng, self._first = check_seed(seed), None, True

    def predict(
        self, observation: Observation, state: Any = None, episode_start: np.ndarray | None = None, deterministic: bool = False
    ) -> tuple[np.ndarray, Any]:
        """Sampled actions of the average strategy (``deterministic`` ignored; ``state`` passed through)."""
        if self._first and self._seed is not None:
            seed = self._seed
        else:
            if self._rng is None:
                self._rng = np.random.default_rng(self._seed)
            seed = draw_seed(self._rng)
        self._first = False
        actions, _ = seeded_predict(self.stored, observation, seed)
        return actions, state

    def __repr__(self) -> str:
        return f"DistilledAverage({self.stored.arguments.policy_class}, after iteration {self.iteration})"


def member_quotas(weights: np.ndarray, episodes: int) -> np.ndarray:
    """
    The episodes each member plays: ``episodes`` shared out in proportion to ``weights`` by the largest remainders
    (Hamilton's apportionment), so that each member's share of the pairs is its weight to within ``1 / episodes``.
    Ties go to the first member.
    """
    exact = np.asarray(weights, dtype=np.float64) / np.sum(weights) * episodes
    quotas = np.floor(exact).astype(int)
    remainders = exact - quotas
    quotas[np.argsort(-remainders, kind="stable")[: episodes - int(quotas.sum())]] += 1
    return quotas


def distil_mixture(
    env_fn: Callable[[], ParallelEnv],
    agent: str,
    profile: dict[str, Any],
    player_spaces: tuple[spaces.Space, spaces.Space],
    settings: dict[str, Any],
    seed: int,
    deterministic: bool = False,
    previous: BasePolicy | None = None,
) -> BasePolicy:
    """
    One policy fitted to ``agent``'s average strategy in ``profile`` (agent -> policy or mixture, both players): the
    (observation, action) pairs of ``settings["episodes"]`` games of the profile, each member of ``agent``'s mixture
    playing its quota of them (:func:`member_quotas`) against the other player's, which draws one member per episode,
    then :func:`fit_average`, from ``previous``'s weights where given.

    :param player_spaces: the observation and action spaces of ``agent``'s policy
    :param settings: ``distill_kwargs`` with their defaults (:func:`check_distillation`)
    :param seed: the games', the initial weights' and the fit's seed
    :param deterministic: the members play their deterministic actions (``deterministic_members``)
    """
    pairs: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {agent: []}
    mixture = MixturePolicy.of(profile[agent])
    start = 0
    for member, quota in zip(mixture.policies, member_quotas(mixture.weights, settings["episodes"]).tolist()):
        for offset in range(0, quota, _EPISODES_PER_CALL):
            n = min(_EPISODES_PER_CALL, quota - offset)
            play_games(env_fn, {**profile, agent: member}, n, seed + start, deterministic, pairs=pairs)
            start += n
    observations = np.concatenate([obs for obs, _ in pairs[agent]])
    actions = np.concatenate([act for _, act in pairs[agent]])
    policy = new_policy(settings, *player_spaces, seed)
    if previous is not None:
        policy.load_state_dict(previous.state_dict())
    fit_average(policy, observations, actions, settings, seed)
    return policy


@dataclass(frozen=True)
class DistilledAverages:
    """
    One run's distilled averages (``average="distilled"``): each player's average after an iteration fitted into one
    policy (:func:`distil_mixture`) and saved in ``distilled/<player>/``, each read back from its verified files once
    and kept. The pools it distils are passed to each call: a run that is opened again reads them again.

    :param env_fn: builds the game the mixtures' pairs are played in
    :param player_spaces: agent -> its policy's observation and action spaces, in player order
    :param fit: the fit, every default filled in (the run's ``distill_kwargs``; None where the run distils nothing)
    :param fitted_with: the fit as the run's fingerprint records it: what each distilled average's record names
    :param update: the run's update order (``"alternating"``: the first player's average is distilled before the
        second player's best response, which may train against it)
    :param seed: the run's seed, which each fit's derives from
    :param deterministic: the members play their deterministic actions (the run's ``deterministic_members``)
    :param run_dir: the run folder
    :param trust_classes: the classes the files may name besides the allowlists (the run's own)
    """

    env_fn: Callable[[], ParallelEnv]
    player_spaces: Mapping[str, tuple[spaces.Space, spaces.Space]]
    fit: dict[str, Any] | None
    fitted_with: Any
    update: str
    seed: int
    deterministic: bool
    run_dir: RunDirectory
    trust_classes: tuple[str, ...]
    read: dict[tuple[str, int], StoredPolicy] = field(default_factory=dict, repr=False, compare=False)
    """The distilled averages read so far, by (player, iteration)."""

    @property
    def agents(self) -> list[str]:
        """The players, in order."""
        return list(self.player_spaces)

    def opponents(self, agent: str, k: int) -> int:
        """
        How many best responses the other player's mixture held when ``agent``'s average after iteration ``k + 1`` was
        distilled: ``k`` for the first player under alternating updates (distilled before the second's best response,
        which trains against it), else ``k + 1``.
        """
        return k if self.update == "alternating" and agent == self.agents[0] else k + 1

    def distil(self, pools: Mapping[str, CheckpointPool], agent: str, k: int) -> DistilledAverage:
        """
        ``agent``'s average strategy after iteration ``k + 1``, distilled (or read back, verified, if a run stopped after
        it was saved): pairs of ``pi^agent_{k+1}``'s own play, a fit started from the average after iteration ``k``.

        :param pools: the players' pools, holding the members of iteration ``k + 1``
        """
        index = self.agents.index(agent)
        other = self.agents[1 - index]
        n_other = self.opponents(agent, k)
        own_pool, other_pool = pools[agent], pools[other]
        fitted_to = {
            "members": own_pool.member_ids()[: k + 2],
            "weights": own_pool.weights_after(k + 1).tolist(),
            "opponent_members": other_pool.member_ids()[: n_other + 1],
            "opponent_weights": other_pool.weights_after(n_other).tolist(),
            "distill_kwargs": self.fitted_with,
        }
        directory = self.run_dir.distilled(agent)
        if (record := read_distilled_record(directory, k + 1)) is not None and record.get("fitted_to") == fitted_to:
            return self.policy(pools, agent, k + 1)
        settings = self.fit
        assert settings is not None
        profile = {agent: own_pool.mixture(n_best_responses=k + 1), other: other_pool.mixture(n_best_responses=n_other)}
        # Warm start: the weights of the average after iteration k (the first fit starts afresh).
        previous = self.policy(pools, agent, k).stored.policy if k > 0 else None
        seed = distillation_seed(self.seed, k, index)
        policy = distil_mixture(
            self.env_fn, agent, profile, self.player_spaces[agent], settings, seed, self.deterministic, previous
        )
        kwargs = policy_kwargs(settings)
        if callable(getattr(policy, "sampling_kwargs", None)):  # as a pool member records them: defaults included
            kwargs.update(policy.sampling_kwargs())
        if isinstance(policy, DiffusionPolicy):
            kwargs["x0_variances"] = policy.actor.x0_variances  # fitted with the weights: the file rebuilds the same sampler
        arguments = PolicyArguments(class_path(type(policy)), policy.observation_space, policy.action_space, kwargs, DISTILLER)
        save_distilled(directory, k + 1, StoredPolicy(policy, arguments), fitted_to)
        self.read.pop((agent, k + 1), None)
        return self.policy(pools, agent, k + 1)

    def policy(self, pools: Mapping[str, CheckpointPool], agent: str, n: int, seed: int | None = None) -> Any:
        """
        ``agent``'s distilled average after ``n`` iterations, read from its verified files once and kept; after 0, its
        pool's uniform initial member (a single member is its own average).
        """
        if n == 0:
            return pools[agent].policy(0)
        if (agent, n) not in self.read:
            self.read[(agent, n)] = load_distilled(self.run_dir.distilled(agent), n, frozenset(self.trust_classes))
        return DistilledAverage(self.read[(agent, n)], n, seed)


def distilled_reference(directory: Path, n: int) -> tuple[Path, int, str]:
    """
    What a best response's job trains against to face a distilled average after ``n >= 1`` iterations
    (``BestResponseJob.opponent_distilled``): its player's folder ``directory``, the iteration and the digest its
    record holds.
    """
    record = read_distilled_record(directory, n)
    if record is None:
        raise FileNotFoundError(f"The distilled average after iteration {n} is missing from {directory}.")
    return directory, n, record["param_hash"]
