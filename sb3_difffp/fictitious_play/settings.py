"""
The settings of a fictitious-play run: their checks, made before anything is written, and what ``run.json`` records
of them (the run's identity and the fingerprint of every setting that decides its results).
"""

import warnings
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.off_policy import DiffusionOffPolicyAlgorithm
from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.executors import check_executor, is_off_policy_class
from sb3_difffp.fictitious_play.meta_solvers import check_update
from sb3_difffp.store.fingerprint import as_stored, stable

if TYPE_CHECKING:
    from sb3_difffp.fictitious_play.trainer import FictitiousPlay


def check_arguments(
    n_iterations: Any,
    br_timesteps: Any,
    eval_episodes: Any,
    n_envs: Any,
    update: Any,
    warm_start: Any,
    keep_replay_buffer: Any,
    reference_learner: Any,
    reference_timesteps: Any,
    executor: Any,
) -> None:
    """Refuse a bad argument of :class:`~sb3_difffp.fictitious_play.FictitiousPlay`, saying what is allowed."""
    for name, value, minimum in (
        ("n_iterations", n_iterations, 0),
        ("eval_episodes", eval_episodes, 1),
        ("n_envs", n_envs, 1),
    ):
        if not is_int(value, minimum):
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    if not (callable(br_timesteps) or is_int(br_timesteps, 1)):
        raise ValueError(f"br_timesteps must be an integer >= 1 or a function of the iteration, got {br_timesteps!r}.")
    check_update(update)
    if keep_replay_buffer and not warm_start:
        raise ValueError(
            "keep_replay_buffer=True needs warm_start=True: the buffer is kept for the next best response of the same "
            "player, which starts from the previous one's weights and optimizers."
        )
    if reference_learner is not None and not is_off_policy_class(reference_learner):
        raise ValueError(f"reference_learner must be an SB3 off-policy algorithm class, got {reference_learner!r}.")
    if reference_timesteps is not None and not (callable(reference_timesteps) or is_int(reference_timesteps, 1)):
        raise ValueError(f"reference_timesteps must be an integer >= 1 or a function, got {reference_timesteps!r}.")
    check_executor(executor)


def warn_warm_start(algos: Iterable[type[BaseAlgorithm]], warm_start: bool) -> None:
    """Warm starts of diffusion best responses were measured no better than fresh ones: say so where they are asked."""
    diffusion = sorted({cls.__name__ for cls in algos if issubclass(cls, DiffusionOffPolicyAlgorithm)})
    if warm_start and diffusion:
        warnings.warn(
            f"warm_start=True with {', '.join(diffusion)} best responses: warm-started diffusion best responses "
            "were measured no better than fresh ones, and unstable: see benchmarks/RESULTS.md, 'Update orders and "
            "warm starts'.",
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


def run_settings(fp: "FictitiousPlay") -> dict[str, Any]:
    """What ``run.json`` holds: the run's identity (compared one by one) and the fingerprint."""
    return {
        "agents": fp.agents,
        "seed": fp.seed,
        "weighting": fp.weighting if isinstance(fp.weighting, str) else getattr(fp.weighting, "__qualname__", "callable"),
        "algos": {agent: f"{cls.__module__}:{cls.__qualname__}" for agent, cls in fp.algos.items()},
        "fingerprint": fingerprint(fp),
    }


def fingerprint(fp: "FictitiousPlay") -> dict[str, Any]:
    """
    The settings that decide a run's results, as stable JSON data (:mod:`~sb3_difffp.store.fingerprint`): a resume
    with other ones is refused. Not in it: ``n_iterations`` (a run may go on), the executor, torch's threads, the
    progress bar, ``verbose`` and ``tensorboard_log`` (also as learner arguments).
    """
    return as_stored(
        {
            "weighting": stable(fp.weighting),
            "br_timesteps": stable(fp.br_timesteps),
            "algo_kwargs": {
                agent: stable({key: value for key, value in kwargs.items() if key not in ("verbose", "tensorboard_log")})
                for agent, kwargs in fp.algo_kwargs.items()
            },
            "eval_episodes": fp.eval_episodes,
            "n_envs": fp.n_envs,
            "policy": stable(fp.policy),
            "warm_start": bool(fp.warm_start),
            "reference_learner": stable(fp.reference_learner),
            "reference_kwargs": stable(fp.reference_kwargs),
            "reference_timesteps": stable(fp.reference_timesteps),
            "update": fp.update,
            "deterministic_members": fp.deterministic_members,
        }
    )
