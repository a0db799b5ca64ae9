"""
What a fictitious-play run checks before it writes anything, beyond its settings' own checks
(:class:`~sb3_difffp.fictitious_play.settings.FPSettings`): the game (two or more players, Box spaces, observations of the
declared shapes, a meta-solver that solves a game of its players) and each player's learner, built once with its
arguments.

A game of either sum is played: its ``zero_sum`` attribute (True where the players' rewards always sum to a constant)
says what kind it is, and the payoff table keeps every player's own returns either way, so each meta-solver sees the
meta-game as it is (:meth:`~sb3_difffp.fictitious_play.payoffs.PayoffTable.meta_game`).
"""

import copy
import functools
import warnings
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.argument_checks import check_learner_kwargs, check_trains
from sb3_difffp.common.predict import global_rngs_preserved
from sb3_difffp.common.validation import BUILD_ERRORS, is_int
from sb3_difffp.diffusion.off_policy import DiffusionOffPolicyAlgorithm
from sb3_difffp.fictitious_play.exact import ExactGame
from sb3_difffp.fictitious_play.executors import is_off_policy_class
from sb3_difffp.fictitious_play.meta_solvers import MetaSolver, check_fits
from sb3_difffp.fictitious_play.settings import FPSettings
from sb3_difffp.fictitious_play.sharing import policy_spaces
from sb3_difffp.fictitious_play.wrapper import check_game_env
from sb3_difffp.store.payoff_file import MAX_PROFILES


def inspect_game(
    env_fn: Callable[[], ParallelEnv], solver: MetaSolver
) -> tuple[list[str], dict[str, spaces.Space], dict[str, spaces.Space], ExactGame | None]:
    """
    The players of the game ``env_fn`` builds, their policies' observation and action spaces (one agent's, for a team
    that shares its policy: :mod:`~sb3_difffp.fictitious_play.sharing`), and the game itself if it has
    an exact analysis (kept open for it); refuses a game that is not a Box game of two or more players, and a
    meta-solver that does not solve a game of its players (:func:`~sb3_difffp.fictitious_play.meta_solvers.
    check_fits`), naming the rules that do.
    """
    env = env_fn()
    agents = list(getattr(env, "possible_agents", []))
    check_game_env(env, agents[0] if agents else "")
    exact = env if isinstance(env, ExactGame) else None
    try:
        check_observations(env, {agent: env.observation_space(agent) for agent in agents})
        check_fits(solver, len(agents))
    except Exception:
        env.close()
        raise
    # What each player's policy sees and does: one agent's rows where a team shares it (parameter sharing).
    observation_spaces = {agent: policy_spaces(env, agent)[0] for agent in agents}
    action_spaces = {agent: policy_spaces(env, agent)[1] for agent in agents}
    if exact is None:
        env.close()
    return agents, observation_spaces, action_spaces, exact


N_PLAYER_SETTINGS = {"update": "simultaneous", "average": "mixture", "opponent": "mixture"}
"""What a run of n >= 3 players plays with: these settings at these values (the others are for two players)."""


def check_n_players(n_players: int, settings: FPSettings) -> None:
    """
    Refuse, for a game of n >= 3 players, a setting that is defined for two players only (:data:`N_PLAYER_SETTINGS`)
    and a run whose payoff table would hold more than :data:`~sb3_difffp.store.payoff_file.MAX_PROFILES` profiles.
    """
    if n_players <= 2:
        return
    for name, allowed in N_PLAYER_SETTINGS.items():
        if getattr(settings, name) != allowed:
            raise ValueError(
                f"{name}={getattr(settings, name)!r} is for two-player games; a game of {n_players} players runs with "
                f"{name}={allowed!r}."
            )
    profiles = (settings.n_iterations + 1) ** n_players
    if profiles > MAX_PROFILES:
        raise ValueError(
            f"n_iterations={settings.n_iterations} with {n_players} players fills a payoff table of {profiles} profiles "
            f"((n_iterations + 1)^{n_players}); at most {MAX_PROFILES} are played: run fewer iterations."
        )


def check_observations(env: ParallelEnv, observation_spaces: dict[str, spaces.Space]) -> None:
    """
    Reset the game once and refuse observations that are not of their player's declared shape: a learner's buffer is
    made for the declared one, and the first best response would fail deep inside it.
    """
    observations, _ = env.reset(seed=0)
    for agent, space in observation_spaces.items():
        shape = np.shape(observations.get(agent)) if isinstance(observations, dict) else None
        if shape != space.shape:
            raise ValueError(
                f"Player {agent!r} observes arrays of shape {shape} where its observation_space declares {space.shape}: "
                "make the game's observation_space(agent) describe what reset and step return."
            )


class LearnerArgumentError(ValueError):
    """A player's learner refuses its keyword arguments: :attr:`agent`, :attr:`learner` (its class) and :attr:`reason`."""

    def __init__(self, agent: str, learner: type, reason: str, argument: str = "algo_kwargs"):
        super().__init__(f"{argument} of {agent!r} are refused by {learner.__name__}: {reason}")
        self.agent, self.learner, self.reason = agent, learner, reason


class SpacesEnv(gym.Env):
    """
    A one-step environment with the given spaces and random observations: what :func:`check_learners` builds learners
    on (never stepped there), and a way to see how an algorithm treats a pair of spaces.
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space):
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        return self.observation_space.sample(), 0.0, True, False, {}


def check_learners(
    algos: dict[str, type[BaseAlgorithm]],
    algo_kwargs: dict[str, dict[str, Any]],
    policy_spaces: tuple[dict[str, spaces.Space], dict[str, spaces.Space]],
    settings: FPSettings,
) -> None:
    """
    Build each player's learner once, with its keyword arguments, on that player's spaces: a value of the right name
    but of a wrong type or range fails here, before anything is written, not at the first best response. The keyword
    arguments are checked first (:func:`~sb3_difffp.common.argument_checks.check_learner_kwargs`, and a best response
    must train within its first budget of ``br_timesteps``), and so is the reference scorer's (the settings'
    ``reference_learner``, its keyword arguments and budget, where there is one). The global random states are left
    as they were, and the learners are thrown away.

    :param settings: the run's settings (``policy``, ``n_envs``, the budgets and the reference scorer)
    :raises LearnerArgumentError: naming the player, the learner and what it refused
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    observation_spaces, action_spaces = policy_spaces
    policy, n_envs, reference_learner = settings.policy, settings.n_envs, settings.reference_learner
    timesteps = settings.best_response_timesteps(0)
    learners = [(agent, algo_class, algo_kwargs[agent], timesteps, "algo_kwargs") for agent, algo_class in algos.items()]
    if reference_learner is not None:
        timesteps = settings.best_response_timesteps(0, reference=True)
        reference_kwargs = settings.reference_kwargs or {}
        learners += [(agent, reference_learner, dict(reference_kwargs), timesteps, "reference_kwargs") for agent in algos]
    for agent, algo_class, kwargs, timesteps, argument in learners:
        try:
            check_learner_kwargs(algo_class, kwargs)
            check_trains(kwargs, timesteps)
        except ValueError as error:
            raise LearnerArgumentError(agent, algo_class, str(error), argument) from error
        env = DummyVecEnv([functools.partial(SpacesEnv, observation_spaces[agent], action_spaces[agent])] * n_envs)
        try:
            with global_rngs_preserved(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                algo_class(policy, env, **{**copy.deepcopy(kwargs), "verbose": 0})
        except BUILD_ERRORS as error:
            reason = " ".join(str(error).split()) or type(error).__name__
            if isinstance(error, (MemoryError, OverflowError)):  # the message alone does not say what failed
                reason = f"{type(error).__name__}: {reason}"
            raise LearnerArgumentError(agent, algo_class, reason, argument) from error
        finally:
            env.close()


def per_agent(value: Any, name: str, agents: list[str]) -> dict[str, Any]:
    """``value`` for each player: a dict keyed by exactly the players, or one value for both."""
    if isinstance(value, dict):
        if set(value) != set(agents):
            raise ValueError(f"{name} as a dict needs exactly the players {agents}, got {sorted(value)}.")
        return dict(value)
    return dict.fromkeys(agents, value)


def warn_warm_start(algos: Iterable[type[BaseAlgorithm]], warm_start: bool) -> None:
    """Warm starts of diffusion best responses were measured no better than fresh ones: say so where they are asked."""
    diffusion = sorted({cls.__name__ for cls in algos if issubclass(cls, DiffusionOffPolicyAlgorithm)})
    if warm_start and diffusion:
        warnings.warn(
            f"warm_start=True with {', '.join(diffusion)} best responses: warm-started diffusion best responses "
            "were measured no better than fresh ones, and unstable (the documentation: the fictitious-play guide, "
            "'Warm starts', and the one-shot games' study it links).",
            UserWarning,
            stacklevel=3,
        )


def check_score_arguments(learner: Any, n: Any, done: int, episodes: Any, timesteps: Any) -> int:
    """The checks of :meth:`~sb3_difffp.fictitious_play.FictitiousPlay.score`; returns the profile's iteration."""
    if not is_int(n, 0) or n > done:
        raise ValueError(f"n_best_responses must be an integer from 0 to {done} (the iterations done), got {n!r}.")
    if not is_off_policy_class(learner):
        raise ValueError(f"The scoring learner must be an SB3 off-policy algorithm class, got {learner!r}.")
    if not is_int(episodes, 1):
        raise ValueError(f"eval_episodes must be an integer >= 1, got {episodes!r}.")
    if timesteps is not None and not is_int(timesteps, 1):
        raise ValueError(f"timesteps must be an integer >= 1, got {timesteps!r}.")
    return int(n)
