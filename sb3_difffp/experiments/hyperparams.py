"""
A learner's hyperparameters as a config gives them, rl-zoo3's style, turned into keyword arguments and checked
before anything runs: ``policy_kwargs`` strings read by an ``ast`` parser (literals, ``dict(...)`` and a named
whitelist of activation functions and optimizers; never evaluated), ``{zoo: ENV_ID}`` entries, ``lin_X`` schedules,
rl-zoo3's action noise, and every key checked against the learner's constructor.
"""

import ast
import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.algorithms import algorithm_class, hyperparams_path
from sb3_difffp.common.argument_checks import check_learner_kwargs, check_trains
from sb3_difffp.common.io import quote
from sb3_difffp.common.validation import is_number


class ConfigError(ValueError):
    """A fictitious-play config that cannot run: the message names the file, the key and what is allowed."""


# The learner's arguments that fictitious play sets itself, and rl-zoo3 keys that mean nothing here.
RESERVED_HYPERPARAMS = ("env", "seed", "policy", "n_timesteps", "n_envs")
UNSUPPORTED_HYPERPARAMS = ("normalize", "frame_stack", "env_wrapper", "callback", "vec_env_wrapper", "n_envs_eval")
# What a policy_kwargs string may name, as in rl-zoo3's files: dict(net_arch=[256, 256], activation_fn=nn.ReLU).
POLICY_KWARGS_ACTIVATIONS = ("ReLU", "Tanh", "Mish", "ELU", "LeakyReLU", "SiLU", "GELU", "SELU", "Sigmoid", "Softplus")
POLICY_KWARGS_OPTIMIZERS = ("Adam", "AdamW", "SGD", "RMSprop")


def resolve_algo(name: Any, where: str = "<config>", trust_code: bool = False) -> type[BaseAlgorithm]:
    """
    A learner class from its short name (diffusion_ql, qsm, sac, td3) or ``"module:Class"``: a registered learner's,
    or any with ``trust_code`` (see :func:`~sb3_difffp.algorithms.algorithm_class`).
    """
    try:
        return algorithm_class(name, trust_code)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from error


def preprocess_hyperparams(hyperparams: dict[str, Any], algo: str, where: str, trust_code: bool = False) -> dict[str, Any]:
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
        if not isinstance(kwargs["zoo"], str):
            raise ConfigError(f"{where}: zoo is {quote(kwargs['zoo'])}: give an environment id of the zoo file (a string).")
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
                raise ConfigError(f"{where}: {key} {quote(value)}: give a number or 'lin_<initial value>'.")
            from stable_baselines3.common.utils import LinearSchedule

            try:
                initial = float(value[4:])
            except ValueError as error:
                raise ConfigError(f"{where}: {key} {quote(value)}: give a number or 'lin_<initial value>'.") from error
            kwargs[key] = LinearSchedule(initial, 0.0, 1.0)
    if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    noise_type, noise_std = kwargs.pop("noise_type", None), kwargs.pop("noise_std", None)
    if noise_type is not None:
        if noise_std is not None and not (is_number(noise_std) and noise_std >= 0):
            raise ConfigError(f"{where}: noise_std must be a number >= 0, got {noise_std!r}.")
        kwargs["action_noise"] = ActionNoiseSpec(noise_type, float(noise_std or 0.1), where)
    check_hyperparams(kwargs, algo, where, trust_code)
    return kwargs


def check_hyperparams(kwargs: dict[str, Any], algo: str, where: str, trust_code: bool = False) -> None:
    """
    Refuse a learner's keyword arguments that its constructor does not take, or that no learner can train with
    (:func:`~sb3_difffp.common.argument_checks.check_learner_kwargs`), and a ``gradient_steps`` of 0 (a best response
    must learn), before anything is built.

    :raises ConfigError: naming ``where``, the key and what is allowed
    """
    algo_class = resolve_algo(algo, where, trust_code)
    # rl-zoo3's noise_type and noise_std, checked as they were read: the noise is built once the action size is known.
    kwargs = {key: None if isinstance(value, ActionNoiseSpec) else value for key, value in kwargs.items()}
    try:
        check_learner_kwargs(algo_class, kwargs)
        check_trains(kwargs)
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
            f"{where}: policy_kwargs {quote(text)} cannot be read ({error}); it may hold {POLICY_KWARGS_ALLOWED}."
        ) from error
    names = policy_kwargs_names()

    def refuse(node: ast.AST, why: str = "is not allowed") -> ConfigError:
        expression = f"{quote(text)}" if node is tree.body else f"{quote(text)}: {quote(ast.unparse(node))}"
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
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        noise = NormalActionNoise if self.kind == "normal" else OrnsteinUhlenbeckActionNoise
        return noise(np.zeros(n_actions), self.std * np.ones(n_actions))


def zoo_hyperparams(algo: str, env_id: str, where: str = "<config>") -> dict[str, Any]:
    """The entry ``env_id`` (else ``default``) of ``zoo_configs/<algo>.yml``."""
    path = hyperparams_path(algo)
    entries = yaml.safe_load(Path(path).read_text()) or {}
    entry = entries.get(env_id, entries.get("default"))
    if entry is None:
        raise ConfigError(f"{where}: {path} has no entry {env_id!r} and no 'default' entry.")
    return dict(entry)
