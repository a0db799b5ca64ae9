"""
Where best responses are trained: in this process (``"local"``) or as Ray tasks (``"ray"``).

A best response is a self-contained job, :class:`BestResponseJob`: it reads the opponent's pool from disk, trains,
and writes its checkpoint (and replay buffer) to the run's staging folder. The two best responses of an iteration
see the same ``pi_k`` and are independent (Algorithm 1, line 4), so they can run at the same time, on any machine
that reads and writes the run's ``save_dir`` (a shared file system on a cluster).

The same seed gives the same best responses with either executor: each job seeds its learner with its own seed and
pins torch's CPU threads (Ray sets ``OMP_NUM_THREADS=1`` in its workers, which changes nothing here, since the
thread count is set inside the job).
"""

import copy
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch as th
from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_difffp.common.io import save_model_atomically
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.wrapper import FPOpponentVecEnv

EXECUTORS = ("local", "ray")


@dataclass
class BestResponseJob:
    """
    Everything one best response needs, picklable (the environment factory included: Ray sends it with cloudpickle).

    :param env_fn: builds the two-player game
    :param agent: the player learning
    :param algo: its SB3 off-policy algorithm class
    :param policy: the policy alias or class
    :param algo_kwargs: the learner's keyword arguments (copied before use)
    :param seed: the learner's and the environments' seed
    :param timesteps: the training budget
    :param opponent_pool: the other player's pool directory (its mixture ``pi^-agent_k``)
    :param opponent_best_responses: play the opponent's average strategy as it was after this many iterations
        (default: its pool as it is)
    :param n_envs: copies of the game, opponent inference batched across them
    :param path: where the trained learner is saved
    :param warm_start_from: a checkpoint to continue from instead of a fresh learner
    :param load_buffer: a replay buffer to load into the warm-started learner
    :param stage_buffer: where to save the trained learner's replay buffer (before its checkpoint)
    :param torch_threads: torch's CPU threads while training (None: leave as is)
    """

    env_fn: Callable[[], ParallelEnv]
    agent: str
    algo: type[BaseAlgorithm]
    policy: str | type
    algo_kwargs: dict[str, Any]
    seed: int
    timesteps: int
    opponent_pool: Path
    n_envs: int
    path: Path
    warm_start_from: Path | None = None
    load_buffer: Path | None = None
    stage_buffer: Path | None = None
    torch_threads: int | None = 1
    opponent_best_responses: int | None = None

    def environment(self) -> FPOpponentVecEnv:
        """The learner's vectorised environment against the opponent pool as it is on disk."""
        pool = CheckpointPool.load(self.opponent_pool)
        opponent = (
            pool if self.opponent_best_responses is None else pool.mixture(n_best_responses=self.opponent_best_responses)
        )
        return FPOpponentVecEnv([self.env_fn] * self.n_envs, self.agent, opponent)

    def load_trained(self) -> BaseAlgorithm:
        """
        The learner this job saved. Without an environment: it is only evaluated and added to its pool, and building
        one would load every checkpoint of the opponent's pool.
        """
        return self.algo.load(self.path, device="cpu")


def train_best_response(job: BestResponseJob) -> BaseAlgorithm:
    """Train one best response and save it (and its replay buffer) under the job's paths; return the learner."""
    threads = th.get_num_threads()
    if job.torch_threads is not None:
        th.set_num_threads(job.torch_threads)
    try:
        env = job.environment()
        env.seed(job.seed)
        if job.warm_start_from is not None:
            model = job.algo.load(job.warm_start_from, env=env, device="cpu")
            model.set_random_seed(job.seed)
            if job.load_buffer is not None and job.load_buffer.exists():
                model.load_replay_buffer(job.load_buffer)
        else:
            # A deep copy: SB3 keeps (and SAC writes into) the policy_kwargs dict it is given, shared by both players.
            model = job.algo(job.policy, env, seed=job.seed, **copy.deepcopy(job.algo_kwargs))
        model.learn(job.timesteps, reset_num_timesteps=job.warm_start_from is None)
        if job.stage_buffer is not None:
            # Staged before the model: a run killed at any point resumes with the buffer an uninterrupted run had.
            tmp_buffer = job.stage_buffer.with_suffix(".tmp.pkl")
            model.save_replay_buffer(tmp_buffer)
            os.replace(tmp_buffer, job.stage_buffer)
        save_model_atomically(model, job.path)
        return model
    finally:
        th.set_num_threads(threads)


def is_off_policy_class(value: Any) -> bool:
    """An SB3 off-policy algorithm class: the learners a best response accepts (DiffusionQL, QSM, SAC, TD3, ...)."""
    return isinstance(value, type) and issubclass(value, OffPolicyAlgorithm)


def learners_per_agent(
    algos: dict[str, Any], algo_kwargs: dict[str, Any] | None, agents: list[str]
) -> dict[str, dict[str, Any]]:
    """
    Check each player's learner class and split the learners' keyword arguments by player.

    :param algos: agent -> learner class
    :param algo_kwargs: one set of keyword arguments for every player, or a dict agent -> kwargs
    :return: agent -> a copy of its learner's keyword arguments
    :raises ValueError: for a learner that is not an SB3 off-policy class, or kwargs that set what a job sets itself
    """
    for agent, algo_class in algos.items():
        if not is_off_policy_class(algo_class):
            raise ValueError(
                f"The best-response learner of {agent!r} must be an SB3 off-policy algorithm class (DiffusionQL, QSM, "
                f"SAC, TD3, ...), got {algo_class!r}."
            )
    kwargs = algo_kwargs or {}
    per_agent = bool(kwargs) and set(kwargs) <= set(agents) and all(isinstance(v, dict) for v in kwargs.values())
    by_agent = {agent: dict(kwargs.get(agent, {})) if per_agent else dict(kwargs) for agent in agents}
    for agent, agent_kwargs in by_agent.items():
        for reserved in ("policy", "env", "seed"):
            if reserved in agent_kwargs:
                raise ValueError(f"algo_kwargs of {agent!r} sets {reserved!r}, which FictitiousPlay sets itself.")
    return by_agent


def _train_on_a_worker(job: BestResponseJob) -> None:
    # The learner stays on disk (job.path): the driver loads it from there, rather than Ray sending it back.
    train_best_response(job)


def check_executor(executor: Any) -> None:
    """Refuse an unknown executor, and ``"ray"`` without Ray installed, before anything runs."""
    if executor not in EXECUTORS:
        raise ValueError(f"Unknown executor {executor!r}: choose one of {', '.join(map(repr, EXECUTORS))}.")
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise ImportError("executor='ray' needs Ray: pip install 'sb3-difffp[ray]'.") from error


def connect_ray(ray_address: str | None = None) -> Any:
    """
    The ``ray`` module, connected: to the Ray that runs already, else to the cluster at ``ray_address`` (default
    ``RAY_ADDRESS``), else to a local Ray started here.
    """
    import ray

    if not ray.is_initialized():
        address = ray_address or os.environ.get("RAY_ADDRESS")
        if address is None:
            # A local Ray started here runs its workers at niceness 0, not Ray's 15: the driver only waits on them, and
            # niced workers starve behind any other job on a shared machine (20x slower here, on 2 loaded cores).
            os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    return ray


def run_jobs(jobs: list[BestResponseJob], executor: str, ray_address: str | None = None) -> list[BaseAlgorithm]:
    """
    Train the jobs; return the learners in the jobs' order. ``"ray"`` runs them as parallel tasks (one CPU each) on
    the Ray cluster at ``ray_address`` (default: ``RAY_ADDRESS``, else a local Ray started here, unless one runs
    already), then loads each learner from its checkpoint.
    """
    if executor == "local" or len(jobs) == 0:
        return [train_best_response(job) for job in jobs]
    ray = connect_ray(ray_address)
    task = ray.remote(num_cpus=1)(_train_on_a_worker)
    ray.get([task.remote(job) for job in jobs])
    return [job.load_trained() for job in jobs]
