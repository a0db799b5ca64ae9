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
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pettingzoo import ParallelEnv

from sb3_difffp.algorithms import ALGORITHMS, import_trusted, refusal
from sb3_difffp.common.argument_checks import MAX_LEARNING_RATE
from sb3_difffp.common.io import DamagedFileError, one_line, quote
from sb3_difffp.common.validation import (
    MAX_BATCH_SIZE,
    MAX_ENVS,
    MAX_EPISODES,
    MAX_ITERATIONS,
    MAX_TIMESTEPS,
    is_int,
    is_number,
)
from sb3_difffp.common.yaml_files import read_yaml
from sb3_difffp.envs.games import GAME_ENTRY_POINTS, GAMES, game_named_by, registered_factory

# The hyperparameters' reading and checks live in hyperparams.py; these names were imported from here before.
from sb3_difffp.experiments.hyperparams import ConfigError, preprocess_hyperparams, resolve_algo
from sb3_difffp.experiments.hyperparams import parse_policy_kwargs as parse_policy_kwargs
from sb3_difffp.experiments.hyperparams import zoo_hyperparams as zoo_hyperparams
from sb3_difffp.fictitious_play.distillation import AVERAGES, DISTILLED_POLICIES
from sb3_difffp.fictitious_play.meta_solvers import EVALUATIONS, UPDATES, WEIGHTINGS
from sb3_difffp.fictitious_play.settings import SETTINGS_ADDED_LATER
from sb3_difffp.fictitious_play.wrapper import OPPONENT_SAMPLINGS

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
    # Far beyond any run: a typo of many digits would run for years, or fail as an allocation of terabytes.
    for key, limit in (("n_iterations", MAX_ITERATIONS), ("br_timesteps", MAX_TIMESTEPS), ("eval_episodes", MAX_EPISODES)):
        if values[key] > limit:
            raise fail(key, f"must be <= {limit}, got {quote(values[key])}.")
    if values["n_envs"] > MAX_ENVS:
        raise fail("n_envs", f"must be <= {MAX_ENVS} (copies of the game stepped at once), got {quote(values['n_envs'])}.")
    if values["evaluation"] not in EVALUATIONS:
        raise fail("evaluation", f"is {values['evaluation']!r}: choose one of {', '.join(EVALUATIONS)}.")
    if not is_int(values["random_prefill"], 0) or values["random_prefill"] > MAX_TIMESTEPS:
        raise fail(
            "random_prefill",
            f"must be an integer >= 0 and <= {MAX_TIMESTEPS} (environment steps), got {quote(values['random_prefill'])}.",
        )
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
    # The fit's budget and batch, bounded as the run's are (the other checks of distill_kwargs are FictitiousPlay's).
    distill = values["distill_kwargs"] or {}
    if not isinstance(distill.get("policy", ""), str):  # a list or a mapping is no name to look up
        choices = ", ".join(map(repr, DISTILLED_POLICIES))
        raise fail("distill_kwargs", f"policy must be one of {choices}, got {quote(distill['policy'])}.")
    limits = {"episodes": MAX_EPISODES, "gradient_steps": MAX_TIMESTEPS, "batch_size": MAX_BATCH_SIZE}
    limits["learning_rate"] = MAX_LEARNING_RATE  # beyond it the fit's Adam steps overflow float32
    for key, limit in limits.items():
        if is_number(distill.get(key)) and distill[key] > limit:
            raise fail("distill_kwargs", f"{key} must be <= {limit}, got {quote(distill[key])}.")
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
