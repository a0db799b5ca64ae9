"""
A run described as a config of ``sb3-difffp fp`` would give it: what ``run.json`` records under ``"config"``, so that
the analysis commands (``sb3-difffp tournament``, ``exploitability``, ``plot``) open a run made from Python as they
open one made from a config. Where the run's settings are Python objects a config cannot name (a game built by a
lambda, a learner argument that is a class), ``run.json`` records under ``"config_unavailable"`` why, and what to pass
instead; the run itself is not affected.

The description names the game's factory and the learners as ``"module:QualName"``, the way a config names your own
game (``game: my_games:make_game``) and learner; the experiments layer reads it back as a config
(:func:`sb3_difffp.experiments.runs.load_run`).
"""

import functools
import math
from collections.abc import Callable, Mapping
from typing import Any

from sb3_difffp.common.imports import class_path, import_object
from sb3_difffp.fictitious_play.settings import UNRECORDED_KWARGS, FPSettings
from sb3_difffp.store.fingerprint import as_stored, stable

CONFIG_KEY = "config"
"""The key of ``run.json`` that holds the run as a config."""
UNAVAILABLE_KEY = "config_unavailable"
"""The key of ``run.json`` that says why the run has no config, and what to do."""


class NotDescribable(ValueError):
    """A setting of the run that a config cannot hold: the message names it and says what to pass instead."""


def describe_run(
    env_fn: Callable[..., Any],
    settings: FPSettings,
    agents: list[str],
    algos: Mapping[str, type],
    algo_kwargs: Mapping[str, dict[str, Any]],
    seed: int,
) -> dict[str, Any]:
    """
    ``{"config": {...}}`` for ``run.json``, or ``{"config_unavailable": "why, and what to do"}``: the arguments are
    :func:`run_config`'s.
    """
    try:
        return {CONFIG_KEY: run_config(env_fn, settings, agents, algos, algo_kwargs, seed)}
    except NotDescribable as error:
        return {UNAVAILABLE_KEY: str(error)}


def run_config(
    env_fn: Callable[..., Any],
    settings: FPSettings,
    agents: list[str],
    algos: Mapping[str, type],
    algo_kwargs: Mapping[str, dict[str, Any]],
    seed: int,
) -> dict[str, Any]:
    """
    The run as a config's keys (``config.yml``'s, with one seed).

    :param env_fn: the run's game factory (:func:`describe_factory`)
    :param settings: the run's settings
    :param agents: the players, in order
    :param algos: agent -> its learner's class
    :param algo_kwargs: agent -> its learner's keyword arguments
    :param seed: the run's seed
    :raises NotDescribable: naming the first setting a config cannot hold
    """
    game, env_kwargs = describe_factory(env_fn)
    if settings.reference_learner is not None:
        raise NotDescribable(
            "reference_learner is set, and a config has no key for it: score the run with `sb3-difffp exploitability` "
            "or FictitiousPlay.score() instead."
        )
    # In the fingerprint, so a config without them would not open the run, though alone they score nothing.
    defaults = FPSettings()
    for name in FPSettings.names(config=False):
        if name != "reference_learner" and getattr(settings, name) != getattr(defaults, name):
            raise NotDescribable(
                f"{name} is set without a reference_learner, where it changes nothing, and a config has no key for it: "
                "leave it out."
            )
    described = {}
    for name in FPSettings.names(config=True):
        value = getattr(settings, name)
        if callable(value):  # a function of the iteration, a rule's function, a policy class
            raise NotDescribable(f"{name} is a Python object ({value!r}), which a config cannot name: give a {_kind(name)}.")
        # distill_kwargs with every default filled in, as the fingerprint holds it: the config gives the same fit back.
        described[name] = plain(value, name)
    names = {agent: class_path(cls) for agent, cls in algos.items()}
    hyperparams = {
        agent: plain({key: kwargs[key] for key in kwargs if key not in UNRECORDED_KWARGS}, f"algo_kwargs of {agent!r}")
        for agent, kwargs in algo_kwargs.items()
    }
    # One value where every player's is the same (any number of players), else one per player.
    first = agents[0]
    return {
        "game": game,
        "env_kwargs": env_kwargs,
        "algo": names[first] if all(names[agent] == names[first] for agent in agents) else names,
        "hyperparams": hyperparams[first] if all(hyperparams[a] == hyperparams[first] for a in agents) else hyperparams,
        **described,
        "seeds": [seed],
    }


def _kind(name: str) -> str:
    return {"br_timesteps": "number of steps", "weighting": "rule's name", "policy": "policy alias such as 'MlpPolicy'"}[name]


def game_identity(env_fn: Any) -> dict[str, Any]:
    """
    The game as a resume compares it: the environment's class and ``metadata["name"]`` (one game is built to read
    them) and the keyword arguments of a ``functools.partial`` ``env_fn``. The factory's own name is left out: the API
    passes a game's public factory and a config builds it by its table entry, two names of one game.
    """
    env = env_fn()
    try:
        game = getattr(env, "unwrapped", env)
        name = getattr(game, "metadata", {}).get("name")
    finally:
        env.close()
    env_kwargs = env_fn.keywords if isinstance(env_fn, functools.partial) else {}
    return as_stored({"class": stable(type(game)), "name": stable(name), "env_kwargs": stable(env_kwargs)})


def describe_factory(env_fn: Any) -> tuple[str, dict[str, Any]]:
    """
    ``env_fn`` as a config's ``game`` and ``env_kwargs``: a function or class defined at the top of a module, or a
    ``functools.partial`` of one with keyword arguments only.

    :raises NotDescribable: for a lambda, a local function, an object of the script being run (``__main__``), a
    partial with positional arguments, or keyword arguments a config cannot hold
    """
    factory, kwargs = env_fn, {}
    if isinstance(env_fn, functools.partial):
        if env_fn.args:
            raise NotDescribable(
                f"env_fn is a functools.partial with positional arguments {env_fn.args!r}: give them by keyword "
                "(functools.partial(make_game, size=3)), so that a config's env_kwargs can hold them."
            )
        factory, kwargs = env_fn.func, dict(env_fn.keywords)
    what = "env_fn, which builds the game,"
    module, qualname = getattr(factory, "__module__", None), getattr(factory, "__qualname__", None)
    if not isinstance(module, str) or not isinstance(qualname, str) or "<" in qualname or module == "__main__":
        if isinstance(qualname, str) and "<" in qualname:
            found = f"{qualname!r}, a lambda or a function defined inside another"
        elif module == "__main__":
            found = f"{qualname!r}, defined in the script being run (__main__)"
        else:
            found = f"an object without a module and name ({type(factory).__name__})"
        raise NotDescribable(
            f"{what} is {found}, so the analysis commands cannot build the game again: define the game's class or "
            "factory at the top of a module of its own (my_games.py), and pass that or a functools.partial of it."
        )
    path = f"{module}:{qualname}"
    try:  # the name of the caller's own object, not one read from a file: it is already imported
        found = import_object(path)
    except (ImportError, AttributeError):
        found = None
    if found is not factory:
        raise NotDescribable(f"{what} {path!r} does not import back as itself: pass it from the module that defines it.")
    return path, plain(kwargs, "env_fn's keyword arguments")


def plain(value: Any, where: str) -> Any:
    """
    ``value`` as YAML data (tuples as lists), the form a config's keys hold.

    :raises NotDescribable: naming what in ``value`` is not plain data
    """
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise NotDescribable(f"{where} hold {value!r}, which a config cannot hold: give a finite number.")
        return value
    if isinstance(value, (list, tuple)):
        return [plain(item, where) for item in value]
    if isinstance(value, dict) and all(isinstance(key, str) for key in value):
        return {key: plain(item, f"{where}, {key!r}") for key, item in value.items()}
    raise NotDescribable(
        f"{where} hold {value!r}, which a config cannot hold: give plain values (numbers, strings, lists, dicts) for "
        "the analysis commands to rebuild the run, or write it as a config of sb3-difffp fp."
    )
