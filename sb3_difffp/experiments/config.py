"""
Fictitious-play experiments from YAML, in rl-zoo3's habits: one file names the game, the best-response learner and
its hyperparameters, and the FP schedule; :func:`run_experiment` runs it for every seed into one results folder.

A config (``zoo_configs/fp/*.yml``)::

    game: hide_and_seek            # see GAMES, an installed game's entry point, or "module:factory" (with trust_code)
    env_kwargs: {}                 # passed to the game's factory
    algo: diffusion_ql             # diffusion_ql, qsm, sac, td3, "module:Class", or one per player: {ego: ..., adversary: ...}
    hyperparams:                   # the learner's keyword arguments, rl-zoo3 style (policy_kwargs may be a string)
      learning_starts: 100
      policy_kwargs: "dict(net_arch=[64, 64])"
    n_iterations: 10
    br_timesteps: 800
    weighting: fictitious          # fictitious, linear, self_play, or nash (the meta-game's equilibrium; zero-sum games)
    update: simultaneous           # simultaneous (both against pi_k) or alternating (player 1 against pi^0_{k+1})
    eval_episodes: 50
    n_envs: 1
    warm_start: false
    deterministic_members: false   # true: the pools' members play their deterministic actions
    opponent_sampling: episode     # episode (one member per episode) or step (one drawn before each action)
    random_prefill: 0              # uniform-random steps that fill a best response's empty replay buffer first
    evaluation: payoffs            # payoffs (Eq. 3 exact over the weights, every pair) or episodes (games of the profile)
    average: mixture               # mixture, or distilled: each average also fitted into one diffusion policy
    opponent: mixture              # mixture, or distilled: best responses train against the distilled average
    distill_kwargs: null           # with average: distilled, the fit (episodes, gradient_steps, batch_size, ...)
    seeds: [0, 1, 2]

``hyperparams`` may also be one dict per player (keyed by the game's player names), or ``{zoo: ENV_ID}`` to take
the entry ``ENV_ID`` (or ``default``) of the learner's rl-zoo3 file in ``zoo_configs/``.

The results folder holds ``config.yml`` (the config it was started with) and one FictitiousPlay ``save_dir`` per
seed, ``seed<k>/``; started again, every seed resumes where it stopped.
"""

import copy
import functools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.algorithms import ALGORITHMS, import_trusted, refusal
from sb3_difffp.common.io import DamagedFileError, one_line, quote, read_yaml, write_atomically
from sb3_difffp.common.validation import MAX_ITERATIONS, is_int
from sb3_difffp.envs.games import GAME_ENTRY_POINTS, GAMES, game_named_by, registered_factory

# The hyperparameters' reading and checks live in hyperparams.py; these names were imported from here before.
from sb3_difffp.experiments.hyperparams import ActionNoiseSpec, ConfigError, preprocess_hyperparams, resolve_algo
from sb3_difffp.experiments.hyperparams import parse_policy_kwargs as parse_policy_kwargs
from sb3_difffp.experiments.hyperparams import zoo_hyperparams as zoo_hyperparams
from sb3_difffp.fictitious_play.distillation import AVERAGES
from sb3_difffp.fictitious_play.meta_solvers import EVALUATIONS, UPDATES, WEIGHTINGS
from sb3_difffp.fictitious_play.settings import SETTINGS_ADDED_LATER, LearnerArgumentError
from sb3_difffp.fictitious_play.sharing import policy_spaces
from sb3_difffp.fictitious_play.wrapper import OPPONENT_SAMPLINGS
from sb3_difffp.store.run_directory import ExperimentDirectory

ALGOS = tuple(ALGORITHMS)
"""The learners' short names (:data:`sb3_difffp.algorithms.ALGORITHMS`)."""
REQUIRED_KEYS = ("game", "algo", "n_iterations", "br_timesteps")
OPTIONAL_KEYS = {
    "env_kwargs": {},
    "hyperparams": {},
    "weighting": "fictitious",
    "update": "simultaneous",
    "eval_episodes": 50,
    "n_envs": 1,
    "warm_start": False,
    "keep_replay_buffer": False,
    "deterministic_members": False,
    **SETTINGS_ADDED_LATER,  # opponent_sampling ... distill_kwargs: FictitiousPlay's defaults, which old runs had
    "seeds": [0],
    "policy": "MlpPolicy",
}


@dataclass
class ExperimentConfig:
    """A validated fictitious-play config (see the module docstring for the keys)."""

    game: str
    algo: str | dict[str, str]
    n_iterations: int
    br_timesteps: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    weighting: str = "fictitious"
    update: str = "simultaneous"
    eval_episodes: int = 50
    n_envs: int = 1
    warm_start: bool = False
    keep_replay_buffer: bool = False
    deterministic_members: bool = False
    opponent_sampling: str = "episode"
    random_prefill: int = 0
    evaluation: str = "payoffs"
    average: str = "mixture"
    opponent: str = "mixture"
    distill_kwargs: dict[str, Any] | None = None
    seeds: list[int] = field(default_factory=lambda: [0])
    policy: str = "MlpPolicy"
    source: str = "<dict>"
    trust_code: bool = field(default=False, compare=False)

    def env_fn(self, **overrides: Any) -> Callable[[], ParallelEnv]:
        """A picklable factory of the game with its env_kwargs, any of them replaced by ``overrides``."""
        return functools.partial(game_factory(self.game, self.trust_code), **{**self.env_kwargs, **overrides})

    def as_dict(self) -> dict[str, Any]:
        """The config as its YAML file holds it."""
        keys = (*REQUIRED_KEYS, *OPTIONAL_KEYS)
        return {key: copy.deepcopy(getattr(self, key)) for key in keys}


def game_factory(name: Any, trust_code: bool = False) -> Callable[..., ParallelEnv]:
    """
    What builds a config's game: a registered game (:func:`~sb3_difffp.envs.games.registered_factory`: a name of
    :data:`~sb3_difffp.envs.games.GAMES`, a shipped game's ``"module:function"``, or an installed package's entry
    point), compared with the registries before anything is imported; or, only with ``trust_code``, any
    ``"module:factory"``, a function or class that builds a PettingZoo ``ParallelEnv`` from the config's
    ``env_kwargs``. Nothing is called here: the config's ``env_kwargs`` reach only a factory found this way.

    :raises ValueError: for an unknown name, an unregistered name without ``trust_code``, a missing module, or an
        object that is not callable
    """
    factory = registered_factory(name) if isinstance(name, str) else None
    if factory is not None:
        return factory
    if not isinstance(name, str) or ":" not in name:
        raise ValueError(
            f"'game' is {quote(name)}: choose one of {', '.join(GAMES)}, or give 'module:factory' (your own game)."
        )
    if not trust_code:
        raise refusal(
            "game",
            name,
            f"{', '.join(GAMES)}, their factories as 'module:function', or a '{GAME_ENTRY_POINTS}' entry point of an "
            "installed package",
        )
    factory = import_trusted(name, "game")
    if not callable(factory):
        raise ValueError(f"game {quote(name)} is not callable: name a function or class that builds a PettingZoo ParallelEnv.")
    return factory


def _yaml() -> Any:
    try:
        import yaml
    except ImportError as error:  # pragma: no cover - pyyaml is a dependency
        raise ImportError("Fictitious-play configs need PyYAML: pip install pyyaml.") from error
    return yaml


def read_mapping(
    source: str | os.PathLike | dict[str, Any], what: str, where: str | None = None
) -> tuple[dict[str, Any], str]:
    """
    A config's raw keys, from a YAML file or a dict (copied), and where they come from, for error messages (``where``
    for a dict: the file it was read from).

    :raises ConfigError: if the file is missing, is not YAML, or does not hold a mapping
    """
    if isinstance(source, dict):
        data, where = copy.deepcopy(source), where or "<dict>"
    else:
        where = str(source)
        try:
            # A regular file, bounded, UTF-8, without aliases or repeated keys: a config may come from someone else.
            data = read_yaml(source, where)
        except FileNotFoundError as error:
            raise ConfigError(f"No {what} file at {where}.") from error
        except DamagedFileError as error:
            raise ConfigError(str(error)) from error
        except _yaml().YAMLError as error:
            raise ConfigError(f"{where} is not valid YAML: {quote(str(error))}") from error
    if not isinstance(data, dict):
        raise ConfigError(
            f"{where}: a {what} is a mapping of keys ({', '.join(REQUIRED_KEYS)}, ...), got {type(data).__name__}."
        )
    return data, where


def load_config(
    source: str | os.PathLike | dict[str, Any], trust_code: bool = False, where: str | None = None
) -> ExperimentConfig:
    """
    Read and check a config, from a YAML file or a dict: every error names the key and what is allowed, before any
    learner is built. Nothing in it is evaluated. Without ``trust_code`` its ``game`` and ``algo`` resolve only to
    registered games and learners, compared by name before anything is imported; the game's factory is called with the
    config's ``env_kwargs`` (to learn its players) only once it is found so.

    :param trust_code: import any ``"module:Class"`` learner and ``"module:factory"`` game the config names (only for
        a config you trust: importing runs the module's code)
    :param where: for a dict, where it was read from (the messages name it)
    :raises ConfigError: on a missing or unknown key, a bad value, an unknown game, learner or weighting
    """
    data, where = read_mapping(source, "config", where)

    def fail(key: str, message: str) -> ConfigError:
        return ConfigError(f"{where}: {key!r} {message}")

    unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}: allowed keys are {sorted((*REQUIRED_KEYS, *OPTIONAL_KEYS))}.")
    missing = [key for key in REQUIRED_KEYS if key not in data]
    if missing:
        raise ConfigError(f"{where}: missing key(s) {missing} (required: {list(REQUIRED_KEYS)}).")
    values = {key: data.get(key, copy.deepcopy(default)) for key, default in OPTIONAL_KEYS.items()}
    values.update({key: data[key] for key in REQUIRED_KEYS})

    if isinstance(values["game"], str):  # a shipped game's own factory, as a run made from Python records it
        values["game"] = game_named_by(values["game"]) or values["game"]
    try:
        make_game = game_factory(values["game"], trust_code)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from error
    if not isinstance(values["env_kwargs"], dict):
        raise fail("env_kwargs", f"must be a mapping of the game's keyword arguments, got {values['env_kwargs']!r}.")
    for key in ("n_iterations", "br_timesteps", "eval_episodes", "n_envs"):
        if not is_int(values[key]) or values[key] < 1:
            raise fail(key, f"must be an integer >= 1, got {values[key]!r}.")
    if values["n_iterations"] > MAX_ITERATIONS:
        raise fail("n_iterations", f"must be <= {MAX_ITERATIONS}, got {quote(values['n_iterations'])}.")
    if values["evaluation"] not in EVALUATIONS:
        raise fail("evaluation", f"is {values['evaluation']!r}: choose one of {', '.join(EVALUATIONS)}.")
    if not is_int(values["random_prefill"], 0):
        raise fail("random_prefill", f"must be an integer >= 0 (environment steps), got {values['random_prefill']!r}.")
    for key in ("warm_start", "keep_replay_buffer", "deterministic_members"):
        if not isinstance(values[key], bool):
            raise fail(key, f"must be true or false, got {values[key]!r}.")
    if values["weighting"] not in WEIGHTINGS:
        raise fail("weighting", f"is {values['weighting']!r}: choose one of {', '.join(WEIGHTINGS)}.")
    if values["update"] not in UPDATES:
        raise fail("update", f"is {values['update']!r}: choose one of {', '.join(UPDATES)}.")
    if values["opponent_sampling"] not in OPPONENT_SAMPLINGS:
        raise fail("opponent_sampling", f"is {values['opponent_sampling']!r}: choose one of {', '.join(OPPONENT_SAMPLINGS)}.")
    for key in ("average", "opponent"):
        if values[key] not in AVERAGES:
            raise fail(key, f"is {values[key]!r}: choose one of {', '.join(AVERAGES)}.")
    if values["distill_kwargs"] is not None and not isinstance(values["distill_kwargs"], dict):
        raise fail(
            "distill_kwargs", f"must be a mapping (episodes, gradient_steps, ...) or null, got {values['distill_kwargs']!r}."
        )
    seeds = values["seeds"]
    if is_int(seeds):
        seeds = [seeds]
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(is_int(s) and s >= 0 for s in seeds)
        or len(set(seeds)) != len(seeds)
    ):
        raise fail("seeds", f"must be a list of distinct integers >= 0, got {values['seeds']!r}.")
    values["seeds"] = [int(s) for s in seeds]

    # Every name the config gives is resolved through the registries (or trusted) before anything it names is called.
    algo = values["algo"]
    per_player_algo = isinstance(algo, dict)
    for name in algo.values() if per_player_algo else [algo]:
        resolve_algo(name, where, trust_code)
    try:
        players = list(make_game(**values["env_kwargs"]).possible_agents)
    except ImportError as error:
        raise ConfigError(f"{where}: game {values['game']!r} needs an optional dependency: {error}") from error
    except (TypeError, ValueError) as error:
        raise fail("env_kwargs", f"are not accepted by game {values['game']!r}: {one_line(error)}") from error
    except Exception as error:  # the game's own checks, on values of any kind a config may give (10**100 steps)
        reason = f"{type(error).__name__}: {one_line(error)}"
        raise fail("env_kwargs", f"are not accepted by game {values['game']!r}: {quote(reason)}") from error

    if per_player_algo and set(algo) != set(players):
        raise fail("algo", f"per player must name exactly the game's players {players}, got {sorted(algo)}.")
    hyperparams = values["hyperparams"]
    if not isinstance(hyperparams, dict):
        raise fail("hyperparams", f"must be a mapping (the learner's keyword arguments), got {hyperparams!r}.")
    if hyperparams and set(hyperparams) == set(players):
        for player, player_kwargs in hyperparams.items():
            algo_name = algo[player] if per_player_algo else algo
            hyperparams[player] = preprocess_hyperparams(
                player_kwargs, algo_name, f"{where}: hyperparams of {player!r}", trust_code
            )
    else:  # one set for both players, checked against each learner it is given to
        names = set(algo.values()) if per_player_algo else {algo}
        for name in names:
            preprocess_hyperparams(hyperparams, name, f"{where}: hyperparams", trust_code)
    return ExperimentConfig(**values, source=where, trust_code=trust_code)


def learner_kwargs(config: ExperimentConfig) -> tuple[dict[str, type[BaseAlgorithm]] | type[BaseAlgorithm], dict[str, Any]]:
    """The ``algo`` and ``algo_kwargs`` arguments of FictitiousPlay for this config."""
    env = config.env_fn()()
    players = list(env.possible_agents)

    def kwargs_for(player: str) -> dict[str, Any]:
        algo_name = config.algo[player] if isinstance(config.algo, dict) else config.algo
        raw = config.hyperparams.get(player, {}) if set(config.hyperparams) == set(players) else config.hyperparams
        kwargs = preprocess_hyperparams(raw, algo_name, config.source, config.trust_code)
        if isinstance(kwargs.get("action_noise"), ActionNoiseSpec):
            kwargs["action_noise"] = kwargs["action_noise"].build(int(math.prod(policy_spaces(env, player)[1].shape)))
        return kwargs

    names = {player: config.algo[player] if isinstance(config.algo, dict) else config.algo for player in players}
    algos = {player: resolve_algo(name, config.source, config.trust_code) for player, name in names.items()}
    env.close()
    return algos, {player: kwargs_for(player) for player in players}


def run_experiment(
    config: ExperimentConfig | str | os.PathLike | dict[str, Any],
    out: str | os.PathLike,
    seeds: list[int] | None = None,
    progress_bar: bool = False,
    verbose: int = 0,
) -> list[Path]:
    """
    Run (or resume) fictitious play for every seed of ``config`` into ``out/seed<k>``.

    The first start writes ``out/config.yml``; a later start on the same folder must give the same config, except
    for a larger ``n_iterations`` (the run goes on) or more seeds.

    :return: the seed folders
    """
    if not isinstance(config, ExperimentConfig):
        config = load_config(config)
    if seeds is not None and not set(seeds) <= set(config.seeds):
        raise ConfigError(f"seeds {sorted(set(seeds) - set(config.seeds))} are not among the config's seeds {config.seeds}.")
    experiment = ExperimentDirectory(out)
    current = config.as_dict()
    chosen = config.seeds if seeds is None else seeds
    # Every check first, the learners built once on the game's spaces, writing nothing: a refused config leaves
    # nothing behind, and a corrected one starts where it would have.
    check_stored_config(experiment, config, current)
    fictitious_play(config, experiment.run(chosen[0]).path, chosen[0], _init_run_folder=False)
    with experiment.config_lock():  # compared and written by one start at a time
        check_stored_config(experiment, config, current)
        write_atomically(experiment.config_file, _yaml().safe_dump(current, sort_keys=False).encode())
    folders = []
    for seed in chosen:
        save_dir = experiment.run(seed).path
        fictitious_play(config, save_dir, seed, progress_bar=progress_bar, verbose=verbose).learn()
        folders.append(save_dir)
    return folders


def check_stored_config(experiment: ExperimentDirectory, config: ExperimentConfig, current: dict[str, Any]) -> None:
    """Refuse a config other than the one the results folder was started with (n_iterations and seeds may grow)."""
    if experiment.config_file.exists():
        stored = load_config(experiment.config_file, config.trust_code).as_dict()
        changed = [key for key in current if key not in ("n_iterations", "seeds") and current[key] != stored[key]]
        if changed:
            raise ConfigError(
                f"{experiment.config_file} was written by a config with other {changed}: resume with the same config "
                "(n_iterations and seeds may grow), or choose another results folder."
            )


def fictitious_play(config: ExperimentConfig, save_dir: str | os.PathLike, seed: int, **kwargs: Any) -> Any:
    """
    The :class:`~sb3_difffp.fictitious_play.FictitiousPlay` of one seed of ``config`` in ``save_dir``; on a seed
    folder of a results folder, it opens that run where it stands.

    :param kwargs: further FictitiousPlay arguments (progress_bar, verbose, executor, ...)
    """
    from sb3_difffp.fictitious_play import FictitiousPlay

    algos, algo_kwargs = learner_kwargs(config)
    try:
        return FictitiousPlay(
            config.env_fn(),
            algos,
            algo_kwargs,
            n_iterations=config.n_iterations,
            br_timesteps=config.br_timesteps,
            weighting=config.weighting,
            update=config.update,
            save_dir=save_dir,
            seed=seed,
            eval_episodes=config.eval_episodes,
            n_envs=config.n_envs,
            warm_start=config.warm_start,
            keep_replay_buffer=config.keep_replay_buffer,
            deterministic_members=config.deterministic_members,
            opponent_sampling=config.opponent_sampling,
            random_prefill=config.random_prefill,
            evaluation=config.evaluation,
            average=config.average,
            opponent=config.opponent,
            distill_kwargs=copy.deepcopy(config.distill_kwargs),
            policy=config.policy,
            **kwargs,
        )
    except LearnerArgumentError as error:  # said of the config's hyperparams, where the user fixes them
        raise ConfigError(
            f"{config.source}: hyperparams of {error.agent!r} are refused by {error.learner.__name__}: {error.reason}"
        ) from error
