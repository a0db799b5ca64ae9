"""Fictitious play with learned best responses: Algorithm 1 of the paper, resumable.

One iteration k, in OpenSpiel's two named steps:

1. :meth:`FictitiousPlay.compute_best_responses`: each player i trains a best response ``BR^i_{k+1}`` to the other
   player's average strategy ``pi^-i_k`` (a pool of past best responses, one member drawn per episode inside
   :class:`~sb3_difffp.fictitious_play.wrapper.FPOpponentVecEnv`), with any SB3 off-policy algorithm, seeded from
   (seed, k, player). The two best responses are independent: both see ``pi_k``.
2. :meth:`FictitiousPlay.update_average_policies`: ``pi^i_{k+1} = (1 - alpha_k) pi^i_k + alpha_k BR^i_{k+1}``, by the
   run's meta-solver (:mod:`~sb3_difffp.fictitious_play.meta_solvers`).

Between the two, :meth:`FictitiousPlay.evaluate` scores the profile ``pi_k`` the best responses were trained against
(Eq. 3) from the run's payoff table (:mod:`~sb3_difffp.fictitious_play.payoffs`); on games with an exact analysis the
exact NashConv of ``pi_{k+1}`` is recorded too. Every step is written to the run folder (:mod:`sb3_difffp.store`)
as it completes, so :meth:`FictitiousPlay.learn` on the same ``save_dir`` picks up at the first step not on disk; one
process writes a folder at a time (its lock), and a folder whose files disagree with the run's settings is refused.
"""

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.io import read_json, write_json_atomically
from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.common.threads import torch_threads
from sb3_difffp.common.validation import is_int
from sb3_difffp.fictitious_play.averages import AverageStrategies
from sb3_difffp.fictitious_play.best_responses import (
    best_response_job,
    keep_learner_states,
    record_payoffs,
    train_or_load,
    write_weights,
)
from sb3_difffp.fictitious_play.distill_checks import check_distillation
from sb3_difffp.fictitious_play.distillation import distil_average
from sb3_difffp.fictitious_play.executors import check_executor, learners_per_agent, own_classes
from sb3_difffp.fictitious_play.history import IterationReport, TensorboardHistory
from sb3_difffp.fictitious_play.meta_solvers import MixingRate, meta_solver
from sb3_difffp.fictitious_play.opening import open_run
from sb3_difffp.fictitious_play.payoffs import PayoffTable
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.preflight import budget, check_learners, inspect_game, per_agent, warn_warm_start
from sb3_difffp.fictitious_play.scoring import history_exploitability, reference_record, score_profile
from sb3_difffp.fictitious_play.settings import FPSettings, check_iterations
from sb3_difffp.store.manifest import parameter_hash
from sb3_difffp.store.policy_files import StoredPolicy
from sb3_difffp.store.run_directory import RunDirectory, holding_the_lock

__all__ = ["FictitiousPlay"]

SETTING_NAMES = frozenset(FPSettings.names())


class FictitiousPlay(AverageStrategies):
    """
    Fictitious play in a two-player game, each best response learned from scratch by an SB3 algorithm.

    :param env_fn: builds one two-player PettingZoo ParallelEnv (Box spaces)
    :param algo: the best-response learner, an SB3 off-policy algorithm class (DiffusionQL, QSM, SAC, TD3, ...), or
        a dict agent -> class to use a different one per player
    :param algo_kwargs: keyword arguments of the learner (besides policy, env, seed), or a dict agent -> kwargs
    :settings:
    :param save_dir: where pools, best responses, history and logs live; a run started again on it resumes
    :param seed: seed of the run; best response i of iteration k is seeded with ``best_response_seed(seed, k, i)``
    :param torch_threads: torch's CPU threads while training (pinned, so that a seed gives the same run anywhere)
    :param progress_bar: show a progress bar over iterations
    :param tensorboard_log: a folder for tensorboard logs of the history (None: none)
    :param verbose: 0 silent, 1 one line per iteration
    :param executor: ``"local"`` trains the two best responses of an iteration one after the other in this process;
        ``"ray"`` as two parallel Ray tasks (``save_dir`` must then be a path every Ray worker reads and writes)
    :param ray_address: the Ray cluster to use with ``executor="ray"`` (default: ``RAY_ADDRESS``, else a local Ray)
    :param _init_run_folder: open (or create) ``save_dir`` now, as SB3's ``_init_setup_model`` builds the model; with
        False every check is made and nothing is written until :meth:`learn` (how ``sb3-difffp fp`` checks a config
        before it writes ``config.yml``)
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
        eval_episodes: int = 50,
        n_envs: int = 1,
        warm_start: bool = False,
        keep_replay_buffer: bool = False,
        deterministic_members: bool = False,
        opponent_sampling: str = "episode",
        random_prefill: int = 0,
        evaluation: str = "payoffs",
        average: str = "mixture",
        opponent: str = "mixture",
        distill_kwargs: dict[str, Any] | None = None,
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
        _init_run_folder: bool = True,
    ):
        # Every setting checked and held once; the run reads them as attributes (__getattr__).
        self.settings = FPSettings(
            n_iterations=n_iterations,
            br_timesteps=br_timesteps,
            weighting=weighting,
            update=update,
            eval_episodes=eval_episodes,
            n_envs=n_envs,
            warm_start=warm_start,
            keep_replay_buffer=keep_replay_buffer,
            deterministic_members=deterministic_members,
            opponent_sampling=opponent_sampling,
            random_prefill=random_prefill,
            evaluation=evaluation,
            average=average,
            opponent=opponent,
            distill_kwargs=distill_kwargs,
            policy=policy,
            reference_learner=reference_learner,
            reference_kwargs=reference_kwargs,
            reference_timesteps=reference_timesteps,
        )
        if not is_int(seed, 0):
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}.")
        check_executor(executor)
        self.env_fn = env_fn
        self.meta_solver = meta_solver(self.settings.weighting)  # the rule resolved once; bound to the run's table
        self.agents, self.observation_spaces, self.action_spaces, self._exact = inspect_game(env_fn, self.meta_solver)
        self.algos = per_agent(algo, "algo", self.agents)
        self.algo_kwargs = learners_per_agent(self.algos, algo_kwargs, self.agents)
        # The classes this run was given (as classes, by its owner) may be named by its own files.
        self._trust_classes = own_classes(self.algos.values(), policy)
        check_learners(
            self.algos,
            self.algo_kwargs,
            policy,
            (self.observation_spaces, self.action_spaces),
            self.settings.n_envs,
            br_timesteps,
            (reference_learner, self.settings.reference_kwargs, reference_timesteps),
        )
        warn_warm_start(self.algos.values(), warm_start)
        # The fit with its defaults filled in (the fingerprint's form), its policies built once on the players' spaces.
        fit = check_distillation(average, distill_kwargs, self.observation_spaces, self.action_spaces)
        self.settings = self.settings.replace(distill_kwargs=fit)
        self._distilled: dict[tuple[str, int], StoredPolicy] = {}  # the distilled averages read, by (player, iteration)

        self.save_dir = Path(save_dir)
        self.seed = int(seed)
        self.torch_threads = torch_threads
        self.progress_bar = progress_bar
        self.verbose = verbose
        self.tensorboard_log = tensorboard_log
        self._tensorboard = TensorboardHistory(tensorboard_log)
        self.executor, self.ray_address = executor, ray_address

        self.run_dir = RunDirectory(self.save_dir)
        self.payoffs: PayoffTable
        self.pools: dict[str, CheckpointPool] = {}
        self.history: list[dict[str, Any]] = []
        self.progress = Heartbeat("fictitious play", enabled=False)  # what learn() or score() does now (at(...))
        if _init_run_folder:
            with self.run_dir.lock():
                self.pools, self.history = open_run(self)
        else:  # nothing written, but a folder that is not a run's is refused now, as it would be then
            self.run_dir.refuse_foreign()

    # -- set-up ---------------------------------------------------------------------------------------------------

    def __getattr__(self, name: str) -> Any:
        # A setting reads as an attribute of the run (fp.eval_episodes), held once in fp.settings.
        if name in SETTING_NAMES and "settings" in self.__dict__:
            return getattr(self.__dict__["settings"], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def fingerprint(self) -> dict[str, Any]:
        """The settings that decide the run's results (:meth:`~sb3_difffp.fictitious_play.settings.FPSettings.fingerprint`)."""
        return self.settings.fingerprint(self.algo_kwargs)

    def _reopen(self) -> None:
        """Under the lock: read the folder again (another process may have written it since), with its checks."""
        pools, history = open_run(self)
        changed = any(pools[agent].members != self.pools.get(agent, pools[agent]).members for agent in self.agents)
        if not self.pools or history != self.history or changed:
            self.pools, self.history = pools, history
        else:  # the same pools, with their loaded members: they solve "nash" weights from the table read now
            for pool in self.pools.values():
                if pool.payoffs is not None:
                    pool.payoffs = self.payoffs

    def _other(self, agent: str) -> str:
        return self.agents[1] if agent == self.agents[0] else self.agents[0]

    def _timesteps(self, iteration: int, reference: bool = False) -> int:
        return budget(self.reference_timesteps if reference else None, self.br_timesteps, iteration)

    # -- Algorithm 1 ----------------------------------------------------------------------------------------------

    @property
    def iteration(self) -> int:
        """The number of completed iterations."""
        return len(self.history)

    @holding_the_lock
    def learn(self, n_iterations: int | None = None) -> "FictitiousPlay":
        """Run iterations until ``n_iterations`` (default: the constructor's) are complete, resuming from ``save_dir``."""
        target = self.n_iterations if n_iterations is None else check_iterations(n_iterations)
        self._reopen()
        with (
            torch_threads(self.torch_threads),
            IterationReport(target, self.iteration, self.progress_bar, self.verbose) as report,
        ):
            self.progress = report.heartbeat
            while self.iteration < target:
                report.done(self._run_iteration(self.iteration))
        return self

    def _run_iteration(self, k: int) -> dict[str, Any]:
        start = time.perf_counter()
        best_responses = self.compute_best_responses(k)
        # An evaluation staged by an interrupted run took its seconds in that run: count them too. One made now is
        # already inside this iteration's time.
        evaluated_before = self.run_dir.staged_evaluation(k).exists()
        record = self.evaluate(k, best_responses)
        self.update_average_policies(k, best_responses)
        if self.average == "distilled":
            record.update(self.update_distilled_averages(k, best_responses))
        if self._exact is not None:
            record["nash_conv"] = self.exact_nash_conv()
        record["seconds"] = time.perf_counter() - start + (record["seconds"] if evaluated_before else 0.0)
        self.history.append(record)
        self.run_dir.write_history(self.history)
        if self.warm_start:
            # After the history, from the staged files: the iteration's learner states replace the ones it started
            # from only once it is recorded (a run killed before then redoes it from those), and a run killed before
            # they are all kept keeps them when it is opened again (open_run).
            keep_learner_states(self, k)
        self._tensorboard.write(record)
        self.run_dir.remove_staged(k)
        return record

    @holding_the_lock
    def compute_best_responses(self, k: int) -> dict[str, BaseAlgorithm | StoredPolicy]:
        """Line 4 of Algorithm 1: each player's best response to the other's average ``pi_k`` (pools as they are now)."""
        if self.update == "alternating":
            first, second = self.agents
            models = train_or_load(self, [best_response_job(self, first, k)])
            # Line 5 for the first player now: the second best-responds to pi^0_{k+1} (Gauss-Seidel).
            record_payoffs(self, k, models)
            if self.pools[first].n_best_responses == k:  # not taken before the run was stopped
                self.pools[first].add(models[first], iteration=k + 1)
            write_weights(self)
            if self.average == "distilled":  # the second best-responds to it with opponent="distilled"
                distil_average(self, first, k)
            models |= train_or_load(self, [best_response_job(self, second, k, opponent_best_responses=k + 1)])
            return {agent: models[agent] for agent in self.agents}
        return train_or_load(self, [best_response_job(self, agent, k) for agent in self.agents])

    @holding_the_lock
    def update_average_policies(self, k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> None:
        """
        Line 5 of Algorithm 1: add ``BR_{k+1}`` to each pool with the weighting rule's ``alpha_k`` (with ``"nash"``, the
        pools' weights are the meta-game's equilibrium, its new pairs played first).
        """
        record_payoffs(self, k, best_responses)
        for agent, model in best_responses.items():
            latest = self.pools[agent].latest
            if latest.iteration == k + 1 and latest.param_hash == parameter_hash(StoredPolicy.of(model)):
                continue  # added already: the first player's with alternating updates, or before a run was killed
            # Iteration numbers start at 1: the uniform initial member is iteration 0.
            self.pools[agent].add(model, iteration=k + 1)
        write_weights(self)

    @holding_the_lock
    def evaluate(self, k: int, best_responses: dict[str, BaseAlgorithm | StoredPolicy]) -> dict[str, Any]:
        """
        Eq. 3 for the profile ``pi_k`` the best responses were trained against:
        ``eps_i = f_i(BR_i, pi^-i_k) - f_i(pi^i_k, pi^-i_k)``, total = sum, with standard errors, from the payoff
        table (the best responses' new pairs played first), or with ``evaluation="episodes"`` from games of the profile.
        """
        path = self.run_dir.staged_evaluation(k)
        if path.exists():
            return read_json(path, dict, "a JSON object (the iteration's evaluation)")
        start = time.perf_counter()
        self.progress.at(f"iteration {k + 1}: evaluation (Eq. 3)")
        record: dict[str, Any] = {"iteration": k + 1, "br_timesteps": self._timesteps(k)}
        record_payoffs(self, k, best_responses)
        result = history_exploitability(self, k, best_responses)
        record.update(result.record())
        if self.reference_learner is not None:
            record.update(reference_record(self, k, result.average_returns))
        record["seconds"] = time.perf_counter() - start
        write_json_atomically(path, record)
        return record

    @holding_the_lock
    def score(
        self,
        learner: type[BaseAlgorithm],
        learner_kwargs: dict[str, Any] | None = None,
        timesteps: int | None = None,
        n_best_responses: int | None = None,
        eval_episodes: int | None = None,
        average: str | None = None,
    ) -> dict[str, Any]:
        """
        Eq. 3 for the average profile ``pi_n`` after ``n = n_best_responses`` iterations (default: all, the final
        average, which the run's own history never scores), with a best response of ``learner`` trained afresh for each
        player against the other's ``pi_n``: one learner and budget score every run on one scale.

        It scores as ``reference_learner`` does, with the same seeds and games: a run made with
        ``reference_learner=learner`` records this ``exploitability`` as ``reference/exploitability`` of iteration
        ``n + 1``. The mixtures' returns are taken from the history where it played the same games. Best responses and
        result are kept in ``save_dir/scores/`` (killed, it resumes; asked again, it is read back).

        :param learner: an SB3 off-policy algorithm class
        :param learner_kwargs: its keyword arguments (besides policy, env, seed)
        :param timesteps: its training steps (default: ``br_timesteps`` of iteration n)
        :param n_best_responses: which average profile, 0 (the uniform initial members) to the iterations done
        :param eval_episodes: evaluation episodes per pair of members (default: the run's)
        :param average: the profile scored, ``"mixture"`` or ``"distilled"`` (default: the run's ``average``)
        :return: ``n_best_responses``, per player ``{agent}/best_response_return``, ``{agent}/average_return``,
            ``{agent}/exploitability`` (each with ``_se``), and the total ``exploitability`` with ``exploitability_se``
        """
        self._reopen()
        with torch_threads(self.torch_threads):
            return score_profile(self, learner, learner_kwargs, timesteps, n_best_responses, eval_episodes, average)


# The settings' docs are their fields' (FPSettings): written once, shown here among the other arguments.
FictitiousPlay.__doc__ = (FictitiousPlay.__doc__ or "").replace("    :settings:", FPSettings.param_docs())
