"""Fictitious play with learned best responses: Algorithm 1 of the paper, resumable.

One iteration k, in OpenSpiel's two named steps:

1. :meth:`FictitiousPlay.compute_best_responses`: each player i trains a best response ``BR^i_{k+1}`` to the other
   player's average strategy ``pi^-i_k`` (a pool of past best responses, one member drawn per episode inside
   :class:`~sb3_difffp.fictitious_play.wrapper.FPOpponentVecEnv`), with any SB3 off-policy algorithm, seeded from
   (seed, k, player). The two best responses are independent: both see ``pi_k``.
2. :meth:`FictitiousPlay.update_average_policies`: ``pi^i_{k+1} = (1 - alpha_k) pi^i_k + alpha_k BR^i_{k+1}``, by the
   weighting rule of the pools.

Between the two, the profile ``pi_k`` the best responses were trained against is scored (Eq. 3):
``eps_i = f_i(BR^i_{k+1}, pi^-i_k) - f_i(pi^i_k, pi^-i_k)``, undiscounted, every mixture evaluated exactly by its
weights from the run's payoff table (:mod:`~sb3_difffp.fictitious_play.payoffs`), in which every pair of members is
played once, on games seeded for the pair: an iteration plays its best responses against the other pool's members
and each other, never the pairs before (the scorings are in :mod:`~sb3_difffp.fictitious_play.exploitability`). On
games with an exact analysis (an :class:`~sb3_difffp.fictitious_play.exploitability.ExactGame`, the one-shot games)
the exact NashConv of the updated profile ``pi_{k+1}`` is recorded too.

Nothing is lost when a run is killed: each best response's policy is saved as inert files (to a temporary name, then
renamed) as soon as it is trained, with a record of their digests written after them, the evaluation likewise, the
pools' manifests and the history are written atomically, and :meth:`FictitiousPlay.learn` on the same
``save_dir`` picks up at the first step not on disk.

One process writes a run folder at a time: opening it, :meth:`FictitiousPlay.learn` and :meth:`FictitiousPlay.score`
hold its lock (:meth:`~sb3_difffp.store.run_directory.RunDirectory.lock`), and a second writer is refused at
once. Opening an existing folder checks that its files agree with each other and with this run's settings (their
fingerprint in ``run.json``): the pools hold the best responses of the iterations of the history, in order, with the
weighting rule's weights, and a file that is missing or was changed is refused, named.
"""

import json
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch as th
from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.io import write_json_atomically
from sb3_difffp.common.off_policy import DiffusionOffPolicyAlgorithm
from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.executors import (
    BestResponseJob,
    check_executor,
    is_off_policy_class,
    learners_per_agent,
    own_classes,
    run_jobs,
    staged_learner_state,
)
from sb3_difffp.fictitious_play.exploitability import ExactGame, ProfileScorer, Returns, table_exploitability
from sb3_difffp.fictitious_play.history import TensorboardHistory
from sb3_difffp.fictitious_play.meta_solvers import MixingRate, check_update, check_weighting, meta_solver, uses_payoffs
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.seeding import best_response_seed
from sb3_difffp.fictitious_play.wrapper import check_two_player_env
from sb3_difffp.store.checks import check_missing_pool, check_progress, check_settings
from sb3_difffp.store.fingerprint import as_stored, stable
from sb3_difffp.store.learner_state import keep_learner_state, kept_learner_state
from sb3_difffp.store.manifest import parameter_hash
from sb3_difffp.store.policy_files import StoredPolicy
from sb3_difffp.store.run_directory import HISTORY_FILE, PROGRESS_FILE, RUN_FILE, RunDirectory

__all__ = ["HISTORY_FILE", "PROGRESS_FILE", "RUN_FILE", "FictitiousPlay", "best_response_seed"]


class FictitiousPlay:
    """
    Fictitious play in a two-player game, each best response learned from scratch by an SB3 algorithm.

    :param env_fn: builds one two-player PettingZoo ParallelEnv (Box spaces)
    :param algo: the best-response learner, an SB3 off-policy algorithm class (DiffusionQL, QSM, SAC, TD3, ...), or
        a dict agent -> class to use a different one per player
    :param algo_kwargs: keyword arguments of the learner (besides policy, env, seed), or a dict agent -> kwargs
    :param n_iterations: number of FP iterations K
    :param br_timesteps: environment steps of each best response, or a function of the iteration k (0-based)
    :param weighting: the averaging rule: "fictitious", "linear", "self_play" or a callable alpha(k); or "nash", PSRO's
        Nash meta-solver: each pool weighted by its player's equilibrium strategy in the zero-sum meta-game among the
        pools' members (the run's payoff table, ``payoffs.json``; ties broken toward the fictitious-play weights).
        Zero-sum games only: a game whose ``zero_sum`` attribute is False is refused, and so is a table whose returns
        do not sum to a constant
    :param update: the order of an iteration's best responses: ``"simultaneous"`` (Algorithm 1, both against
        ``pi_k``) or ``"alternating"`` (Gauss-Seidel: the first player's best response against ``pi^1_k`` joins its
        pool, then the second player's is trained against the updated ``pi^0_{k+1}``). With alternating updates the
        second player's term of Eq. 3 in the history plays a best response trained against ``pi^0_{k+1}`` against
        ``pi^0_k``: a lower bound of that term (the exact NashConv of an exact game is unaffected)
    :param save_dir: where pools, best responses, history and logs live; a run started again on it resumes
    :param seed: seed of the run; best response i of iteration k is seeded with ``best_response_seed(seed, k, i)``
    :param eval_episodes: evaluation episodes per pair of mixture members
    :param n_envs: parallel copies of the game per best response (opponent inference batched across them)
    :param warm_start: start each best response where that player's previous best response ended: its weights (the
        whole policy, critics and targets included, from the pool's verified safetensors file), its optimizers and
        torch variables (SAC's entropy coefficient), kept as inert files in ``learners/<player>/``; the step counters
        start at 0 (the warm-up and the exploration schedule run again)
    :param keep_replay_buffer: with ``warm_start``, the replay buffer too (its filled rows, as arrays; not for HER)
    :param deterministic_members: the pools' members play their deterministic actions (``predict(deterministic=True)``)
        wherever they act, as opponents of a best response and in every evaluation, so that an average strategy is a
        mixture of pure strategies and its randomness is the weights' alone (PSRO's view; ``"nash"`` weights then mix
        the members exactly as the meta-game says). Default: each member plays its own stochastic policy
    :param policy: the policy alias or class given to the learner
    :param torch_threads: torch's CPU threads while training (pinned, so that a seed gives the same run anywhere)
    :param progress_bar: show a progress bar over iterations
    :param reference_learner: optional second scoring of every profile: a fresh best response of this SB3 off-policy
        algorithm class against ``pi^-i_k`` replaces ``BR_i`` in Eq. 3 (keys ``reference/...``). Each algorithm's own
        best response flatters a weak learner (the paper's "apparent" convergence of SAC and TD3); one shared, strong
        learner scores every run on the same scale. :meth:`score` does the same afterwards, for any profile.
    :param reference_kwargs: keyword arguments of the reference learner
    :param reference_timesteps: its training steps (default: ``br_timesteps``)
    :param tensorboard_log: a folder for tensorboard logs of the history (None: none)
    :param verbose: 0 silent, 1 one line per iteration
    :param executor: ``"local"`` trains the two best responses of an iteration one after the other in this process;
        ``"ray"`` as two parallel Ray tasks (``save_dir`` must then be a path every Ray worker reads and writes)
    :param ray_address: the Ray cluster to use with ``executor="ray"`` (default: ``RAY_ADDRESS``, else a local Ray)
    """

    def __init__(
        self,
        env_fn: Callable[[], ParallelEnv],
        algo: type[BaseAlgorithm] | dict[str, type[BaseAlgorithm]],
        algo_kwargs: dict[str, Any] | dict[str, dict[str, Any]] | None = None,
        n_iterations: int = 10,
        br_timesteps: int | Callable[[int], int] = 10_000,
        weighting: str | MixingRate = "fictitious",
        update: str = "simultaneous",
        save_dir: str | os.PathLike = "fp_run",
        seed: int = 0,
        eval_episodes: int = 100,
        n_envs: int = 1,
        warm_start: bool = False,
        keep_replay_buffer: bool = False,
        deterministic_members: bool = False,
        policy: str | type = "MlpPolicy",
        torch_threads: int | None = 1,
        progress_bar: bool = False,
        reference_learner: type[BaseAlgorithm] | None = None,
        reference_kwargs: dict[str, Any] | None = None,
        reference_timesteps: int | Callable[[int], int] | None = None,
        tensorboard_log: str | os.PathLike | None = None,
        verbose: int = 0,
        executor: str = "local",
        ray_address: str | None = None,
    ):
        env = env_fn()
        self.agents = list(getattr(env, "possible_agents", []))
        check_two_player_env(env, self.agents[0] if self.agents else "")
        self.env_fn = env_fn
        self.observation_spaces = {agent: env.observation_space(agent) for agent in self.agents}
        self.action_spaces = {agent: env.action_space(agent) for agent in self.agents}
        self._exact = env if isinstance(env, ExactGame) else None
        check_weighting(weighting)  # refuses an unknown rule now
        if uses_payoffs(weighting) and getattr(getattr(env, "unwrapped", env), "zero_sum", None) is False:
            env.close()
            raise ValueError(
                f"weighting={weighting!r} needs a zero-sum game, and this game says it is not (zero_sum=False): make it "
                "zero-sum (racing: zero_sum=True) or choose a weighting rule such as 'fictitious'."
            )
        if self._exact is None:
            env.close()

        self.algos = self._per_agent(algo, "algo")
        self.algo_kwargs = learners_per_agent(self.algos, algo_kwargs, self.agents)
        # The classes this run was given (as classes, by its owner) may be named by its own files.
        self._trust_classes = own_classes(self.algos.values(), policy)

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
        diffusion = sorted({cls.__name__ for cls in self.algos.values() if issubclass(cls, DiffusionOffPolicyAlgorithm)})
        if warm_start and diffusion:
            warnings.warn(
                f"warm_start=True with {', '.join(diffusion)} best responses: warm-started diffusion best responses "
                "were measured no better than fresh ones, and unstable: see benchmarks/RESULTS.md, 'Update orders and "
                "warm starts'.",
                UserWarning,
                stacklevel=2,
            )

        self.n_iterations = int(n_iterations)
        self.br_timesteps = br_timesteps
        self.weighting = weighting
        self.update = update
        self.save_dir = Path(save_dir)
        self.seed = int(seed)
        self.eval_episodes = int(eval_episodes)
        self.n_envs = int(n_envs)
        self.warm_start = warm_start
        self.keep_replay_buffer = keep_replay_buffer
        self.deterministic_members = bool(deterministic_members)
        self.policy = policy
        self.torch_threads = torch_threads
        self.progress_bar = progress_bar
        self.verbose = verbose
        if reference_learner is not None and not is_off_policy_class(reference_learner):
            raise ValueError(f"reference_learner must be an SB3 off-policy algorithm class, got {reference_learner!r}.")
        if reference_timesteps is not None and not (callable(reference_timesteps) or is_int(reference_timesteps, 1)):
            raise ValueError(f"reference_timesteps must be an integer >= 1 or a function, got {reference_timesteps!r}.")
        self.reference_learner = reference_learner
        self.reference_kwargs = dict(reference_kwargs or {})
        self.reference_timesteps = reference_timesteps
        self.tensorboard_log = tensorboard_log
        self._tensorboard = TensorboardHistory(tensorboard_log)
        check_executor(executor)
        self.executor = executor
        self.ray_address = ray_address

        self.run_dir = RunDirectory(self.save_dir)
        self.payoffs: PayoffTable
        self.pools: dict[str, CheckpointPool] = {}
        self.history: list[dict[str, Any]] = []
        with self.run_dir.lock():
            self.pools, self.history = self._open_run()

    # -- set-up ---------------------------------------------------------------------------------------------------

    def _per_agent(self, value: Any, name: str) -> dict[str, Any]:
        if isinstance(value, dict):
            unknown = set(value) - set(self.agents)
            missing = set(self.agents) - set(value)
            if unknown or missing:
                raise ValueError(f"{name} as a dict needs exactly the players {self.agents}, got {sorted(value)}.")
            return dict(value)
        return dict.fromkeys(self.agents, value)

    def _settings(self) -> dict[str, Any]:
        """What ``run.json`` holds: the run's identity (compared one by one, as before fingerprints) and the fingerprint."""
        return {
            "agents": self.agents,
            "seed": self.seed,
            "weighting": self.weighting
            if isinstance(self.weighting, str)
            else getattr(self.weighting, "__qualname__", "callable"),
            "algos": {agent: f"{cls.__module__}:{cls.__qualname__}" for agent, cls in self.algos.items()},
            "fingerprint": self.fingerprint(),
        }

    def fingerprint(self) -> dict[str, Any]:
        """
        The settings that decide the run's results, as stable JSON data (:mod:`~sb3_difffp.store.fingerprint`):
        a resume with other ones is refused. Not in it: ``n_iterations`` (a run may go on), the executor, torch's
        threads, the progress bar, ``verbose`` and ``tensorboard_log`` (also as learner arguments).
        """
        fingerprint = {
            "weighting": stable(self.weighting),
            "br_timesteps": stable(self.br_timesteps),
            "algo_kwargs": {
                agent: stable({key: value for key, value in kwargs.items() if key not in ("verbose", "tensorboard_log")})
                for agent, kwargs in self.algo_kwargs.items()
            },
            "eval_episodes": self.eval_episodes,
            "n_envs": self.n_envs,
            "policy": stable(self.policy),
            "warm_start": bool(self.warm_start),
            "reference_learner": stable(self.reference_learner),
            "reference_kwargs": stable(self.reference_kwargs),
            "reference_timesteps": stable(self.reference_timesteps),
            "update": self.update,
            "deterministic_members": self.deterministic_members,
        }
        return as_stored(fingerprint)

    def _open_run(self) -> tuple[dict[str, CheckpointPool], list[dict[str, Any]]]:
        """
        Open the run folder (the lock held): check ``run.json``, the pools and the history against each other and
        against this run's settings, create what a new run lacks, and tidy what a killed run left (temporary files,
        the staged files of completed iterations, a stale ``progress.csv``).

        :raises ValueError: for other settings, naming each one, or files that disagree, naming the file
        """
        self.run_dir.create()
        settings = self._settings()
        stored = self.run_dir.read_run()
        history = self.run_dir.read_history()
        if stored is not None:
            check_settings(self.run_dir, stored, settings)
        self.payoffs = PayoffTable.open(
            self.run_dir.payoffs_file, self.agents, self.eval_episodes, self.seed, self.deterministic_members
        )
        existing = {agent: self._load_pool(agent) for agent in self.agents if self.run_dir.has_pool(agent)}
        if stored is None:
            done = [f"{len(history)} iterations in {self.run_dir.history_file}"] if history else []
            done += [f"{pool.n_best_responses} best responses in {pool.manifest_path}" for pool in existing.values()]
            if any(pool.n_best_responses for pool in existing.values()) or history:
                raise ValueError(
                    f"{self.run_dir.run_file} is missing, but the run folder holds {', '.join(done)}: restore the file, "
                    "or start the run in another save_dir."
                )
            self.run_dir.write_run(settings)
        for agent in self.agents:
            if agent not in existing:
                check_missing_pool(self.run_dir, agent, history, existing)
        pools = {agent: existing[agent] if agent in existing else self._new_pool(agent) for agent in self.agents}
        check_progress(self.run_dir, self.agents, self._rule_label(), pools, history, self.update)
        changed = False
        for agent, pool in pools.items():
            self.payoffs.check_pool(agent, pool.member_ids())
            # Exactly the pools' members: one listed ahead of its pool is listed and played again when it joins, and
            # a run made before payoff tables lists its members now (their pairs played when they are needed).
            changed |= self.payoffs.truncate(agent, len(pool))
            for position, identity in enumerate(pool.member_ids()):
                changed |= self.payoffs.register(agent, position, identity)
        if changed:
            self.payoffs.save()
        if uses_payoffs(self.weighting):  # the pools' weights need their pairs: a lost table is played again
            self.payoffs.play(self.env_fn, lambda agent, position: pools[agent].policy(position))
        for k in range(len(history)):  # a run killed while it removed a completed iteration's staged files
            for path in self.run_dir.staged_files(k):
                path.unlink()
        self.run_dir.write_progress(history, only_if_stale=True)
        return pools, history

    def _rule_label(self) -> str | dict[str, str] | None:
        """The rule as the pools' manifests record it (None for a callable object without a name: not compared)."""
        if isinstance(self.weighting, str) or hasattr(self.weighting, "__qualname__"):
            return meta_solver(self.weighting, self.payoffs).label
        return None

    def _load_pool(self, agent: str) -> CheckpointPool:
        # The run's rule, for a callable the manifest cannot name: the weights are checked against it.
        weighting = None if isinstance(self.weighting, str) else self.weighting
        payoffs = self.payoffs if uses_payoffs(self.weighting) else None
        return CheckpointPool.load(
            self.run_dir.pool(agent), weighting=weighting, trust_classes=self._trust_classes, payoffs=payoffs
        )

    def _new_pool(self, agent: str) -> CheckpointPool:
        # Both pools start from the same kind of member: a uniform-random policy seeded with the run's seed.
        return CheckpointPool(
            self.run_dir.pool(agent),
            agent,
            self.action_spaces[agent],
            weighting=self.weighting,
            seed=self.seed,
            observation_space=self.observation_spaces[agent],
            trust_classes=self._trust_classes,
            payoffs=self.payoffs if uses_payoffs(self.weighting) else None,
        )

    def _reopen(self) -> None:
        """Under the lock: read the folder again (another process may have written it since), with its checks."""
        pools, history = self._open_run()
        if history != self.history or any(pools[agent].members != self.pools[agent].members for agent in self.agents):
            self.pools, self.history = pools, history
        else:  # the same pools, with their loaded members: they solve "nash" weights from the table read now
            for pool in self.pools.values():
                if pool.payoffs is not None:
                    pool.payoffs = self.payoffs

    @property
    def _scorer(self) -> ProfileScorer:
        """Eq. 3 for this run's profiles, with the run's settings as they are now."""
        return ProfileScorer(
            self.env_fn, self.pools, self.seed, self.policy, self.n_envs, self.torch_threads, self.deterministic_members
        )

    def _other(self, agent: str) -> str:
        return self.agents[1] if agent == self.agents[0] else self.agents[0]

    def _timesteps(self, iteration: int, reference: bool = False) -> int:
        budget = self.reference_timesteps if reference and self.reference_timesteps is not None else self.br_timesteps
        steps = budget(iteration) if callable(budget) else budget
        if not is_int(steps, 1):
            name = "reference_timesteps" if budget is self.reference_timesteps else "br_timesteps"
            raise ValueError(f"{name}({iteration}) must be an integer >= 1, got {steps!r}.")
        return int(steps)

    # -- Algorithm 1 ----------------------------------------------------------------------------------------------

    @property
    def iteration(self) -> int:
        """The number of completed iterations."""
        return len(self.history)

    def learn(self, n_iterations: int | None = None) -> "FictitiousPlay":
        """
        Run iterations until ``n_iterations`` (default: the constructor's) are complete, resuming from ``save_dir``.
        """
        target = self.n_iterations if n_iterations is None else int(n_iterations)
        with self.run_dir.lock():
            self._reopen()
            return self._learn(target)

    def _learn(self, target: int) -> "FictitiousPlay":
        threads = th.get_num_threads()
        if self.torch_threads is not None:
            th.set_num_threads(self.torch_threads)
        progress = None
        if self.progress_bar:
            from tqdm.auto import tqdm

            progress = tqdm(total=target, initial=min(self.iteration, target), desc="fictitious play", unit="iteration")
        try:
            while self.iteration < target:
                record = self._run_iteration(self.iteration)
                if progress is not None:
                    progress.update(1)
                    progress.set_postfix(exploitability=f"{record['exploitability']:.3g}")
                if self.verbose:
                    exact = f", exact NashConv {record['nash_conv']:.4f}" if "nash_conv" in record else ""
                    print(f"iteration {record['iteration']}: exploitability {record['exploitability']:.4f}{exact}")
        finally:
            if progress is not None:
                progress.close()
            th.set_num_threads(threads)
        return self

    def _run_iteration(self, k: int) -> dict[str, Any]:
        start = time.perf_counter()
        best_responses = self.compute_best_responses(k)
        # An evaluation staged by an interrupted run took its seconds in that run: count them too. One made now is
        # already inside this iteration's time.
        evaluated_before = self._staged(k, "profile", ".json").exists()
        record = self.evaluate(k, best_responses)
        self.update_average_policies(k, best_responses)
        if self.warm_start:  # before the history: a run killed in between redoes it from the staged files
            self._keep_learner_states(k)
        if self._exact is not None:
            record["nash_conv"] = self.exact_nash_conv()
        record["seconds"] = time.perf_counter() - start + (record["seconds"] if evaluated_before else 0.0)
        self.history.append(record)
        self.run_dir.write_history(self.history)
        self._tensorboard.write(record)
        for path in self.run_dir.staged_files(k):
            path.unlink()
        return record

    def compute_best_responses(self, k: int) -> dict[str, BaseAlgorithm | StoredPolicy]:
        """
        Line 4 of Algorithm 1: each player's best response to the other's average ``pi_k`` (pools as they are now).
        Both train at once with ``executor="ray"``; one after the other with ``"local"``.
        """
        with self.run_dir.lock():
            return self._compute_best_responses(k)

    def _compute_best_responses(self, k: int) -> dict[str, BaseAlgorithm | StoredPolicy]:
        if self.update == "alternating":
            first, second = self.agents
            models = self._train_or_load([self._best_response_job(first, k)])
            # Line 5 for the first player now: the second best-responds to pi^0_{k+1} (Gauss-Seidel).
            self._record_payoffs(k, models)
            if self.pools[first].n_best_responses == k:  # not taken before the run was stopped
                self.pools[first].add(models[first], iteration=k + 1)
            self._write_weights()
            models |= self._train_or_load([self._best_response_job(second, k, opponent_best_responses=k + 1)])
            return {agent: models[agent] for agent in self.agents}
        return self._train_or_load([self._best_response_job(agent, k) for agent in self.agents])

    def _train_or_load(self, jobs: list[BestResponseJob]) -> dict[str, BaseAlgorithm | StoredPolicy]:
        """Each job's best response: read back if it was trained before the run was interrupted, else trained now."""
        models: dict[str, BaseAlgorithm | StoredPolicy] = {}
        to_train = []
        for job in jobs:
            if job.is_saved():  # its record lists its files
                models[job.agent] = job.load_trained()
            else:
                to_train.append(job)
        for job, model in zip(to_train, run_jobs(to_train, self.executor, self.ray_address)):
            models[job.agent] = model
        return {job.agent: models[job.agent] for job in jobs}

    def _staged(self, k: int, agent: str, suffix: str) -> Path:
        return self.run_dir.staged(k, agent, suffix)

    def _best_response_job(self, agent: str, k: int, opponent_best_responses: int | None = None) -> BestResponseJob:
        """
        The job of ``agent``'s best response of iteration ``k``, with the player's own learner: against ``pi^-agent_k``,
        or the opponent's average after ``opponent_best_responses`` iterations (alternating updates).
        """
        job = BestResponseJob(
            env_fn=self.env_fn,
            agent=agent,
            algo=self.algos[agent],
            policy=self.policy,
            algo_kwargs=self.algo_kwargs[agent],
            seed=best_response_seed(self.seed, k, self.agents.index(agent)),
            timesteps=self._timesteps(k),
            opponent_pool=self.pools[self._other(agent)].directory,
            n_envs=self.n_envs,
            path=self._staged(k, agent, ""),
            torch_threads=self.torch_threads,
            iteration=k,
            opponent_best_responses=opponent_best_responses,
            trust_classes=self._trust_classes,
            save_state=bool(self.warm_start),
            keep_replay_buffer=bool(self.keep_replay_buffer),
            deterministic_opponent=self.deterministic_members,
        )
        # The player's best response of the iteration before, whatever the pool holds now: a run stopped after its pools
        # took iteration k's members resumes iteration k, and must start from the same member as the first time.
        previous = self.pools[agent].members[k]
        if self.warm_start and previous.kind == "checkpoint":
            job.warm_start_from = (self.pools[agent].directory, previous.files, previous.param_hash)
            directory = self.run_dir.learner_state(agent)
            job.warm_start_state = (directory, kept_learner_state(directory, previous.iteration, str(previous.param_hash)))
        return job

    def _keep_learner_states(self, k: int) -> None:
        """With warm starts: each player's learner state of iteration ``k``, from staging to ``learners/<player>/``."""
        for agent in self.agents:
            path = self._staged(k, agent, "")
            files, param_hash = staged_learner_state(path)
            keep_learner_state(path.parent, files, self.run_dir.learner_state(agent), k + 1, param_hash)

    def _record_payoffs(self, k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> None:
        """
        List the best responses of iteration ``k`` as their players' members ``k + 1`` in the payoff table and play
        every pair not played yet: each new member against the other pool's members (and the other new one).
        """
        changed = False
        for agent, model in best_responses.items():
            changed |= self.payoffs.register(agent, k + 1, parameter_hash(StoredPolicy.of(model)))

        def member(agent: str, position: int) -> Any:
            if position < len(self.pools[agent]):
                return self.pools[agent].policy(position)
            return best_responses[agent]

        if not self.payoffs.play(self.env_fn, member) and changed:
            self.payoffs.save()

    def _write_weights(self) -> None:
        """A ``"nash"`` pool's weights change as the other pool grows: its manifest shows them as they are now."""
        if uses_payoffs(self.weighting):
            for pool in self.pools.values():
                pool.write_weights()

    def update_average_policies(self, k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> None:
        """
        Line 5 of Algorithm 1: add ``BR_{k+1}`` to each pool with the weighting rule's ``alpha_k`` (with ``"nash"``, the
        pools' weights are the meta-game's equilibrium, its new pairs played first).
        """
        with self.run_dir.lock():
            self._record_payoffs(k, best_responses)
            for agent, model in best_responses.items():
                latest = self.pools[agent].latest
                if latest.iteration == k + 1 and latest.param_hash == parameter_hash(StoredPolicy.of(model)):
                    continue  # added already: the first player's with alternating updates, or before a run was killed
                # Iteration numbers start at 1: the uniform initial member is iteration 0.
                self.pools[agent].add(model, iteration=k + 1)
            self._write_weights()

    def evaluate(self, k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> dict[str, Any]:
        """
        Eq. 3 for the profile ``pi_k`` the best responses were trained against:
        ``eps_i = f_i(BR_i, pi^-i_k) - f_i(pi^i_k, pi^-i_k)``, total = sum, with standard errors, from the payoff
        table (the best responses' new pairs played first).
        """
        with self.run_dir.lock():
            return self._evaluate(k, best_responses)

    def _evaluate(self, k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> dict[str, Any]:
        path = self._staged(k, "profile", ".json")
        if path.exists():
            return json.loads(path.read_text())
        start = time.perf_counter()
        record: dict[str, Any] = {"iteration": k + 1, "br_timesteps": self._timesteps(k)}
        self._record_payoffs(k, best_responses)
        weights = {agent: self.pools[agent].weights_after(k) for agent in self.agents}
        result = table_exploitability(self.payoffs, k, weights)
        record.update(result.record())
        if self.reference_learner is not None:
            steps = self._timesteps(k, reference=True)
            reference = self._scorer.reference(
                k,
                self.reference_learner,
                self.reference_kwargs,
                steps,
                self.eval_episodes,
                result.average_returns,
                self.run_dir.staging,
            )
            record.update({f"reference/{key}": value for key, value in reference.record().items()})
        record["seconds"] = time.perf_counter() - start
        write_json_atomically(path, record)
        return record

    def average_policy(self, agent: str, seed: int | None = None, n_best_responses: int | None = None) -> MixturePolicy:
        """
        Player ``agent``'s average strategy: the mixture of its pool (one member drawn per episode), now or as it was
        after ``n_best_responses`` iterations.
        """
        if agent not in self.pools:
            raise ValueError(f"Unknown player {agent!r}: the players are {self.agents}.")
        return self.pools[agent].mixture(seed=seed, n_best_responses=n_best_responses)

    def score(
        self,
        learner: type[BaseAlgorithm],
        learner_kwargs: dict[str, Any] | None = None,
        timesteps: int | None = None,
        n_best_responses: int | None = None,
        eval_episodes: int | None = None,
    ) -> dict[str, Any]:
        """
        Eq. 3 for the average profile ``pi_n`` after ``n = n_best_responses`` iterations (default: all of them, the
        final average, which the run's own history never scores), with a best response of ``learner`` trained afresh
        for each player against the other's ``pi_n``: one learner and budget scores every run on the same scale,
        where each run's own best responses flatter a weak learner (the paper's "apparent" convergence of SAC and
        TD3).

        It scores as ``reference_learner`` does, with the same seeds and games: a run made with
        ``reference_learner=learner`` records this ``exploitability`` as ``reference/exploitability`` of iteration
        ``n + 1``. The profile's returns are taken from the history where it played the same games. The scoring's best
        responses and result are kept in ``save_dir/scores/``: killed, it resumes; asked again, it is read back.

        :param learner: an SB3 off-policy algorithm class
        :param learner_kwargs: its keyword arguments (besides policy, env, seed)
        :param timesteps: its training steps (default: ``br_timesteps`` of iteration n)
        :param n_best_responses: which average profile, 0 (the uniform initial members) to the iterations done
        :param eval_episodes: evaluation episodes per pair of members (default: the run's)
        :return: ``n_best_responses``, per player ``{agent}/best_response_return``, ``{agent}/average_return``,
            ``{agent}/exploitability`` (each with ``_se``), and the total ``exploitability`` with ``exploitability_se``
        """
        with self.run_dir.lock():
            self._reopen()
            return self._score(learner, learner_kwargs, timesteps, n_best_responses, eval_episodes)

    def _score(
        self,
        learner: type[BaseAlgorithm],
        learner_kwargs: dict[str, Any] | None,
        timesteps: int | None,
        n_best_responses: int | None,
        eval_episodes: int | None,
    ) -> dict[str, Any]:
        done = min(pool.n_best_responses for pool in self.pools.values())
        n = done if n_best_responses is None else n_best_responses
        if not is_int(n, 0) or n > done:
            raise ValueError(f"n_best_responses must be an integer from 0 to {done} (the iterations done), got {n!r}.")
        n = int(n)
        if not is_off_policy_class(learner):
            raise ValueError(f"The scoring learner must be an SB3 off-policy algorithm class, got {learner!r}.")
        episodes = self.eval_episodes if eval_episodes is None else eval_episodes
        if not is_int(episodes, 1):
            raise ValueError(f"eval_episodes must be an integer >= 1, got {episodes!r}.")
        if timesteps is not None and not is_int(timesteps, 1):
            raise ValueError(f"timesteps must be an integer >= 1, got {timesteps!r}.")
        steps = self._timesteps(n) if timesteps is None else int(timesteps)
        kwargs = dict(learner_kwargs or {})
        threads = th.get_num_threads()
        if self.torch_threads is not None:
            th.set_num_threads(self.torch_threads)
        try:
            return self._scorer.score(
                self.run_dir.scores_root, n, learner, kwargs, steps, episodes, lambda: self._average_returns(n, episodes)
            )
        finally:
            th.set_num_threads(threads)

    def _average_returns(self, k: int, episodes: int) -> Returns:
        """``f_i(pi^i_k, pi^-i_k)`` with standard errors, on the games iteration ``k + 1`` played."""
        if k < len(self.history) and episodes == self.eval_episodes:
            record = self.history[k]
            if all(f"{agent}/average_return_se" in record for agent in self.agents):
                return {
                    agent: (record[f"{agent}/average_return"], record[f"{agent}/average_return_se"]) for agent in self.agents
                }
        return self._scorer.average_returns(k, episodes)

    def exact_nash_conv(self, samples_per_member: int | None = None) -> float:
        """
        The exact NashConv of the current average profile on a game with an exact analysis (an
        :class:`~sb3_difffp.fictitious_play.exploitability.ExactGame`, such as the one-shot games): each member's
        actions are sampled on the game's constant observation, weighted by the member's weight.
        """
        if self._exact is None:
            raise ValueError("This game has no exact analysis (no nash_conv method): use the learned exploitability.")
        n = samples_per_member or self.eval_episodes
        return self._scorer.exact_nash_conv(self._exact, self.observation_spaces, n)
