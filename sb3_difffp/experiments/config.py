"""
Fictitious-play experiments from YAML, in rl-zoo3's habits: one file names the game, the best-response learner and
its hyperparameters, and the FP schedule; :func:`run_experiment` runs it for every seed into one results folder.

A config (``zoo_configs/fp/*.yml``)::

    game: hide_and_seek            # see GAMES
    env_kwargs: {}                 # passed to the game's factory
    algo: diffusion_ql             # diffusion_ql, qsm, sac, td3, "module:Class", or one per player: {ego: ..., adversary: ...}
    hyperparams:                   # the learner's keyword arguments, rl-zoo3 style (policy_kwargs may be a string)
      learning_starts: 100
      policy_kwargs: "dict(net_arch=[64, 64])"
    n_iterations: 10
    br_timesteps: 800
    weighting: fictitious          # fictitious, linear, self_play
    eval_episodes: 50
    n_envs: 1
    warm_start: false
    seeds: [0, 1, 2]

``hyperparams`` may also be one dict per player (keyed by the game's player names), or ``{zoo: ENV_ID}`` to take
the entry ``ENV_ID`` (or ``default``) of the learner's rl-zoo3 file in ``zoo_configs/``.

The results folder holds ``config.yml`` (the config it was started with) and one FictitiousPlay ``save_dir`` per
seed, ``seed<k>/``; started again, every seed resumes where it stopped.
"""

import ast
import copy
import difflib
import functools
import inspect
import math
import os
import random
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.algorithms import ALGORITHMS, algorithm_class, hyperparams_path
from sb3_difffp.common.io import write_atomically
from sb3_difffp.common.off_policy import check_off_policy_arguments
from sb3_difffp.common.validation import is_int, is_number
from sb3_difffp.envs.games import GAMES
from sb3_difffp.fictitious_play.run_directory import ExperimentDirectory
from sb3_difffp.fictitious_play.weighting import WEIGHTING_RULES

ALGOS = tuple(ALGORITHMS)
"""The learners' short names (:data:`sb3_difffp.algorithms.ALGORITHMS`)."""
REQUIRED_KEYS = ("game", "algo", "n_iterations", "br_timesteps")
OPTIONAL_KEYS = {
    "env_kwargs": {},
    "hyperparams": {},
    "weighting": "fictitious",
    "eval_episodes": 50,
    "n_envs": 1,
    "warm_start": False,
    "keep_replay_buffer": False,
    "seeds": [0],
    "policy": "MlpPolicy",
}
# The learner's arguments that fictitious play sets itself, and rl-zoo3 keys that mean nothing here.
RESERVED_HYPERPARAMS = ("env", "seed", "policy", "n_timesteps", "n_envs")
UNSUPPORTED_HYPERPARAMS = ("normalize", "frame_stack", "env_wrapper", "callback", "vec_env_wrapper", "n_envs_eval")
# What a policy_kwargs string may name, as in rl-zoo3's files: dict(net_arch=[256, 256], activation_fn=nn.ReLU).
POLICY_KWARGS_ACTIVATIONS = ("ReLU", "Tanh", "Mish", "ELU", "LeakyReLU", "SiLU", "GELU", "SELU", "Sigmoid", "Softplus")
POLICY_KWARGS_OPTIMIZERS = ("Adam", "AdamW", "SGD", "RMSprop")


class ConfigError(ValueError):
    """A fictitious-play config that cannot run: the message names the file, the key and what is allowed."""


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
    eval_episodes: int = 50
    n_envs: int = 1
    warm_start: bool = False
    keep_replay_buffer: bool = False
    seeds: list[int] = field(default_factory=lambda: [0])
    policy: str = "MlpPolicy"
    source: str = "<dict>"

    def env_fn(self, **overrides: Any) -> Callable[[], ParallelEnv]:
        """A picklable factory of the game with its env_kwargs, any of them replaced by ``overrides``."""
        return functools.partial(GAMES[self.game].make, **{**self.env_kwargs, **overrides})

    def as_dict(self) -> dict[str, Any]:
        """The config as its YAML file holds it."""
        keys = (*REQUIRED_KEYS, *OPTIONAL_KEYS)
        return {key: copy.deepcopy(getattr(self, key)) for key in keys}


def _yaml() -> Any:
    try:
        import yaml
    except ImportError as error:  # pragma: no cover - pyyaml is a dependency
        raise ImportError("Fictitious-play configs need PyYAML: pip install pyyaml.") from error
    return yaml


def read_mapping(source: str | os.PathLike | dict[str, Any], what: str) -> tuple[dict[str, Any], str]:
    """
    A config's raw keys, from a YAML file or a dict (copied), and where they come from, for error messages.

    :raises ConfigError: if the file is missing, is not YAML, or does not hold a mapping
    """
    if isinstance(source, dict):
        data, where = copy.deepcopy(source), "<dict>"
    else:
        where = str(source)
        try:
            data = _yaml().safe_load(Path(source).read_text())
        except FileNotFoundError as error:
            raise ConfigError(f"No {what} file at {where}.") from error
        except _yaml().YAMLError as error:
            raise ConfigError(f"{where} is not valid YAML: {error}") from error
    if not isinstance(data, dict):
        raise ConfigError(
            f"{where}: a {what} is a mapping of keys ({', '.join(REQUIRED_KEYS)}, ...), got {type(data).__name__}."
        )
    return data, where


def load_config(source: str | os.PathLike | dict[str, Any]) -> ExperimentConfig:
    """
    Read and check a config, from a YAML file or a dict: every error names the key and what is allowed, before any
    environment or learner is built.

    :raises ConfigError: on a missing or unknown key, a bad value, an unknown game, learner or weighting
    """
    data, where = read_mapping(source, "config")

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

    if values["game"] not in GAMES:
        raise fail("game", f"is {values['game']!r}: choose one of {', '.join(GAMES)}.")
    if not isinstance(values["env_kwargs"], dict):
        raise fail("env_kwargs", f"must be a mapping of the game's keyword arguments, got {values['env_kwargs']!r}.")
    for key in ("n_iterations", "br_timesteps", "eval_episodes", "n_envs"):
        if not is_int(values[key]) or values[key] < 1:
            raise fail(key, f"must be an integer >= 1, got {values[key]!r}.")
    for key in ("warm_start", "keep_replay_buffer"):
        if not isinstance(values[key], bool):
            raise fail(key, f"must be true or false, got {values[key]!r}.")
    if values["weighting"] not in WEIGHTING_RULES:
        raise fail("weighting", f"is {values['weighting']!r}: choose one of {', '.join(WEIGHTING_RULES)}.")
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

    try:
        players = list(GAMES[values["game"]].make(**values["env_kwargs"]).possible_agents)
    except ImportError as error:
        raise ConfigError(f"{where}: game {values['game']!r} needs an optional dependency: {error}") from error
    except (TypeError, ValueError) as error:
        raise fail("env_kwargs", f"are not accepted by game {values['game']!r}: {error}") from error

    algo = values["algo"]
    per_player_algo = isinstance(algo, dict)
    if per_player_algo and set(algo) != set(players):
        raise fail("algo", f"per player must name exactly the game's players {players}, got {sorted(algo)}.")
    for name in algo.values() if per_player_algo else [algo]:
        resolve_algo(name, where)
    hyperparams = values["hyperparams"]
    if not isinstance(hyperparams, dict):
        raise fail("hyperparams", f"must be a mapping (the learner's keyword arguments), got {hyperparams!r}.")
    if hyperparams and set(hyperparams) == set(players):
        for player, player_kwargs in hyperparams.items():
            algo_name = algo[player] if per_player_algo else algo
            hyperparams[player] = preprocess_hyperparams(player_kwargs, algo_name, f"{where}: hyperparams of {player!r}")
    else:  # one set for both players, checked against each learner it is given to
        names = set(algo.values()) if per_player_algo else {algo}
        for name in names:
            preprocess_hyperparams(hyperparams, name, f"{where}: hyperparams")
    return ExperimentConfig(**values, source=where)


def resolve_algo(name: Any, where: str = "<config>") -> type[BaseAlgorithm]:
    """A learner class from its short name (diffusion_ql, qsm, sac, td3) or ``"module:Class"``."""
    try:
        return algorithm_class(name)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from error


def preprocess_hyperparams(hyperparams: dict[str, Any], algo: str, where: str) -> dict[str, Any]:
    """
    The learner's keyword arguments from rl-zoo3-style hyperparameters: ``{zoo: ENV_ID}`` is replaced by that entry
    of the learner's zoo file; a ``policy_kwargs`` string is read by :func:`parse_policy_kwargs` (never evaluated);
    ``"lin_X"`` learning rates become linear schedules; rl-zoo3's ``noise_type``/``noise_std`` become an action noise.
    Keys fictitious play sets itself (env, seed, policy, n_timesteps, n_envs) are dropped.
    """
    if not isinstance(hyperparams, dict):
        raise ConfigError(f"{where} must be a mapping, got {hyperparams!r}.")
    kwargs = copy.deepcopy(hyperparams)
    if "zoo" in kwargs:
        if len(kwargs) != 1:
            raise ConfigError(f"{where}: {{zoo: ENV_ID}} takes the whole zoo entry; give no other key beside it.")
        kwargs = zoo_hyperparams(algo, kwargs["zoo"], where)
    unsupported = sorted(set(kwargs) & set(UNSUPPORTED_HYPERPARAMS))
    if unsupported:
        raise ConfigError(f"{where}: {unsupported} not supported in fictitious play (the game is not a Gymnasium env id).")
    for key in RESERVED_HYPERPARAMS:
        kwargs.pop(key, None)
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = parse_policy_kwargs(kwargs["policy_kwargs"], where)
    for key in ("learning_rate", "action_lr"):
        value = kwargs.get(key)
        if isinstance(value, str):
            if not value.startswith("lin_"):
                raise ConfigError(f"{where}: {key} {value!r}: give a number or 'lin_<initial value>'.")
            from stable_baselines3.common.utils import LinearSchedule

            try:
                initial = float(value[4:])
            except ValueError as error:
                raise ConfigError(f"{where}: {key} {value!r}: give a number or 'lin_<initial value>'.") from error
            kwargs[key] = LinearSchedule(initial, 0.0, 1.0)
    if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    noise_type, noise_std = kwargs.pop("noise_type", None), kwargs.pop("noise_std", None)
    if noise_type is not None:
        if noise_std is not None and not (is_number(noise_std) and noise_std >= 0):
            raise ConfigError(f"{where}: noise_std must be a number >= 0, got {noise_std!r}.")
        kwargs["action_noise"] = ActionNoiseSpec(noise_type, float(noise_std or 0.1), where)
    check_hyperparams(kwargs, algo, where)
    return kwargs


def learner_parameters(algo_class: type) -> set[str] | None:
    """
    The keyword arguments a learner class takes, from the signatures of its constructors (following ``**kwargs`` up
    to the class that spells them out); None if every constructor takes ``**kwargs``.
    """
    names: set[str] = set()
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    for cls in algo_class.__mro__:
        if "__init__" not in vars(cls):
            continue
        parameters = list(inspect.signature(cls.__init__).parameters.values())[1:]  # without self
        names |= {parameter.name for parameter in parameters if parameter.kind in named}
        if not any(parameter.kind is inspect.Parameter.VAR_KEYWORD for parameter in parameters):
            return names
    return None


def check_hyperparams(kwargs: dict[str, Any], algo: str, where: str) -> None:
    """
    Refuse a learner's keyword arguments that its constructor does not take (naming the closest one it does), and the
    SB3 off-policy arguments no learner can train with (``batch_size``, ``gamma``, ``tau``, ... of
    :func:`~sb3_difffp.common.off_policy.check_off_policy_arguments`), before anything is built.

    :raises ConfigError: naming ``where``, the key and what is allowed
    """
    algo_class = resolve_algo(algo, where)
    allowed = learner_parameters(algo_class)
    if allowed is not None:
        allowed -= {"policy", "env", "seed", "_init_setup_model"}
        for key in kwargs:
            if key not in allowed:
                close = difflib.get_close_matches(key, sorted(allowed), n=1)
                hint = f"did you mean {close[0]!r}?" if close else f"it takes {', '.join(sorted(allowed))}."
                raise ConfigError(f"{where}: {key!r} is not a hyperparameter of {algo_class.__name__}: {hint}")
    try:
        check_off_policy_arguments(**kwargs)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from error


def policy_kwargs_names() -> dict[str, Any]:
    """
    The names a ``policy_kwargs`` string may use: the activation functions and optimizers of
    :data:`POLICY_KWARGS_ACTIVATIONS` and :data:`POLICY_KWARGS_OPTIMIZERS`, as ``nn.X``, ``th.nn.X``, ``torch.nn.X``
    and ``th.optim.X``, ``torch.optim.X``.
    """
    from torch import nn, optim

    names: dict[str, Any] = {}
    for name in POLICY_KWARGS_ACTIVATIONS:
        for prefix in ("nn", "th.nn", "torch.nn"):
            names[f"{prefix}.{name}"] = getattr(nn, name)
    for name in POLICY_KWARGS_OPTIMIZERS:
        for prefix in ("th.optim", "torch.optim"):
            names[f"{prefix}.{name}"] = getattr(optim, name)
    return names


POLICY_KWARGS_ALLOWED = (
    "numbers, strings, True/False/None, lists, tuples, {...} dicts, dict(key=value, ...), the activation functions "
    f"nn.{', nn.'.join(POLICY_KWARGS_ACTIVATIONS)} (also as th.nn.X) and the optimizers "
    f"th.optim.{', th.optim.'.join(POLICY_KWARGS_OPTIMIZERS)}"
)


def _dotted_name(node: ast.expr) -> str | None:
    """``a.b.c`` for a chain of plain names, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


def parse_policy_kwargs(text: str, where: str) -> Any:
    """
    An rl-zoo3 ``policy_kwargs`` string, such as ``"dict(net_arch=[256, 256], activation_fn=nn.ReLU)"``, read as data:
    it is parsed with :mod:`ast`, never evaluated, and may hold only what :data:`POLICY_KWARGS_ALLOWED` lists.

    :param where: the file and key, for the error message
    :raises ConfigError: on a string that does not parse, or any other expression (a call, an attribute, a name,
        an operator), naming it and what is allowed
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as error:
        raise ConfigError(
            f"{where}: policy_kwargs {text!r} cannot be read ({error}); it may hold {POLICY_KWARGS_ALLOWED}."
        ) from error
    names = policy_kwargs_names()

    def refuse(node: ast.AST, why: str = "is not allowed") -> ConfigError:
        expression = f"{text!r}" if node is tree.body else f"{text!r}: {ast.unparse(node)!r}"
        return ConfigError(f"{where}: policy_kwargs {expression} {why}; it may hold {POLICY_KWARGS_ALLOWED}.")

    def value(node: ast.expr) -> Any:
        if isinstance(node, ast.Constant) and (node.value is None or isinstance(node.value, (bool, int, float, str))):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = node.operand
            if isinstance(operand, ast.Constant) and type(operand.value) in (int, float):
                return -operand.value if isinstance(node.op, ast.USub) else operand.value
            raise refuse(node, "is not allowed (a sign goes before a number only)")
        if isinstance(node, ast.List):
            return [value(item) for item in node.elts]
        if isinstance(node, ast.Tuple):
            return tuple(value(item) for item in node.elts)
        if isinstance(node, ast.Dict):
            if any(key is None for key in node.keys):
                raise refuse(node, "is not allowed (no ** unpacking)")
            result = {}
            for key_node, item in zip(node.keys, node.values, strict=True):
                key = value(key_node)  # type: ignore[arg-type]
                if not isinstance(key, (str, int, float, bool, type(None), tuple)):
                    raise refuse(key_node, "is not allowed as a dict key")  # type: ignore[arg-type]
                result[key] = value(item)
            return result
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
            if node.args or any(keyword.arg is None for keyword in node.keywords):
                raise refuse(node, "is not allowed (dict(...) takes key=value arguments only)")
            return {keyword.arg: value(keyword.value) for keyword in node.keywords}
        if isinstance(node, (ast.Name, ast.Attribute)):
            name = _dotted_name(node)
            if name in names:
                return names[name]
            raise refuse(node, "is not allowed (not one of the names listed)")
        raise refuse(node)

    return value(tree.body)


@dataclass(frozen=True)
class ActionNoiseSpec:
    """rl-zoo3's ``noise_type``/``noise_std``, turned into an SB3 action noise once the action size is known."""

    kind: str
    std: float
    where: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("normal", "ornstein-uhlenbeck"):
            raise ConfigError(f"{self.where}: noise_type {self.kind!r}: choose 'normal' or 'ornstein-uhlenbeck'.")

    def build(self, n_actions: int) -> Any:
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        noise = NormalActionNoise if self.kind == "normal" else OrnsteinUhlenbeckActionNoise
        return noise(np.zeros(n_actions), self.std * np.ones(n_actions))


def zoo_hyperparams(algo: str, env_id: str, where: str = "<config>") -> dict[str, Any]:
    """The entry ``env_id`` (else ``default``) of ``zoo_configs/<algo>.yml``."""
    path = hyperparams_path(algo)
    entries = _yaml().safe_load(Path(path).read_text()) or {}
    entry = entries.get(env_id, entries.get("default"))
    if entry is None:
        raise ConfigError(f"{where}: {path} has no entry {env_id!r} and no 'default' entry.")
    return dict(entry)


def learner_kwargs(config: ExperimentConfig) -> tuple[dict[str, type[BaseAlgorithm]] | type[BaseAlgorithm], dict[str, Any]]:
    """The ``algo`` and ``algo_kwargs`` arguments of FictitiousPlay for this config."""
    env = config.env_fn()()
    players = list(env.possible_agents)

    def kwargs_for(player: str) -> dict[str, Any]:
        algo_name = config.algo[player] if isinstance(config.algo, dict) else config.algo
        raw = config.hyperparams.get(player, {}) if set(config.hyperparams) == set(players) else config.hyperparams
        kwargs = preprocess_hyperparams(raw, algo_name, config.source)
        if isinstance(kwargs.get("action_noise"), ActionNoiseSpec):
            kwargs["action_noise"] = kwargs["action_noise"].build(int(math.prod(env.action_space(player).shape)))
        return kwargs

    algos = {player: resolve_algo(config.algo[player] if isinstance(config.algo, dict) else config.algo) for player in players}
    env.close()
    return algos, {player: kwargs_for(player) for player in players}


class _SpacesEnv(gym.Env):
    """An environment with a player's spaces that is never stepped: what :func:`check_learners` builds learners on."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space):
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:  # pragma: no cover - never stepped
        return self.observation_space.sample(), 0.0, True, False, {}


def check_learners(config: ExperimentConfig) -> None:
    """
    Build each player's learner once, with its hyperparameters, on that player's spaces: a value of the right name but
    of a wrong type or range fails here, before anything is written, not at the first best response. The global
    random states are put back as they were, and the learners are thrown away.

    :raises ConfigError: naming the config, the player, the learner and the learner's message
    """
    import torch as th
    from stable_baselines3.common.vec_env import DummyVecEnv

    algos, algo_kwargs = learner_kwargs(config)
    game = config.env_fn()()
    states = random.getstate(), np.random.get_state(), th.get_rng_state()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for player, algo_class in algos.items():
                spaces = game.observation_space(player), game.action_space(player)
                env = DummyVecEnv([functools.partial(_SpacesEnv, *spaces)] * config.n_envs)
                try:
                    algo_class(config.policy, env, **{**copy.deepcopy(algo_kwargs[player]), "verbose": 0})
                except (TypeError, ValueError, AssertionError, KeyError) as error:
                    raise ConfigError(
                        f"{config.source}: hyperparams of {player!r} are refused by {algo_class.__name__}: {error}"
                    ) from error
                finally:
                    env.close()
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        th.set_rng_state(states[2])
        game.close()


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
    check_learners(config)
    experiment = ExperimentDirectory(out)
    experiment.path.mkdir(parents=True, exist_ok=True)
    stored_path = experiment.config_file
    current = config.as_dict()
    if stored_path.exists():
        stored = load_config(stored_path).as_dict()
        changed = [key for key in current if key not in ("n_iterations", "seeds") and current[key] != stored[key]]
        if changed:
            raise ConfigError(
                f"{stored_path} was written by a config with other {changed}: resume with the same config (n_iterations "
                "and seeds may grow), or choose another results folder."
            )
    write_atomically(stored_path, _yaml().safe_dump(current, sort_keys=False).encode())
    folders = []
    for seed in config.seeds if seeds is None else seeds:
        save_dir = experiment.run(seed).path
        fictitious_play(config, save_dir, seed, progress_bar=progress_bar, verbose=verbose).learn()
        folders.append(save_dir)
    return folders


def fictitious_play(config: ExperimentConfig, save_dir: str | os.PathLike, seed: int, **kwargs: Any) -> Any:
    """
    The :class:`~sb3_difffp.fictitious_play.FictitiousPlay` of one seed of ``config`` in ``save_dir``; on a seed
    folder of a results folder, it opens that run where it stands.

    :param kwargs: further FictitiousPlay arguments (progress_bar, verbose, executor, ...)
    """
    from sb3_difffp.fictitious_play import FictitiousPlay

    algos, algo_kwargs = learner_kwargs(config)
    return FictitiousPlay(
        config.env_fn(),
        algos,
        algo_kwargs,
        n_iterations=config.n_iterations,
        br_timesteps=config.br_timesteps,
        weighting=config.weighting,
        save_dir=save_dir,
        seed=seed,
        eval_episodes=config.eval_episodes,
        n_envs=config.n_envs,
        warm_start=config.warm_start,
        keep_replay_buffer=config.keep_replay_buffer,
        policy=config.policy,
        **kwargs,
    )
