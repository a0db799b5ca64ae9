"""
The learners by short name, one table for the CLI, the experiment configs and rl-zoo3, and their tuned
hyperparameter files.

- :data:`ALGORITHMS`: ``diffusion_ql``, ``qsm`` (this package) and SB3's ``sac``, ``td3``, the names a config's
  ``algo``, ``sb3-difffp train --algo`` and rl-zoo3's ``--algo`` take;
- :data:`OUR_ALGORITHMS`: the ones this package adds to rl-zoo3;
- :func:`algorithm_class`: a short name or ``"module:Class"`` to an SB3 off-policy class (every best response of
  fictitious play is off-policy: it learns from a replay buffer while the opponent pool changes): without
  ``trust_code`` only a registered learner (:func:`registered_learners`: the table's classes, the learners registered
  with the policy files, and those installed packages declare as ``sb3_difffp.learners`` entry points);
- :func:`hyperparams_path`: ``zoo_configs/<name>.yml``, the rl-zoo3-style file of each learner.
"""

from pathlib import Path
from typing import Any

from stable_baselines3 import SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_difffp.common.gaussian import SquashedGaussianPolicy
from sb3_difffp.common.imports import class_path, import_object, import_registered, registered_as, registered_entry_points
from sb3_difffp.common.io import quote
from sb3_difffp.diffusion.off_policy import DiffusionOffPolicyAlgorithm
from sb3_difffp.diffusion.policies import DiffusionPolicy
from sb3_difffp.diffusion_ql import DiffusionQL
from sb3_difffp.qsm import QSM
from sb3_difffp.store.policy_files import register_learner, registered_classes

ALGORITHMS: dict[str, type[OffPolicyAlgorithm]] = {"diffusion_ql": DiffusionQL, "qsm": QSM, "sac": SAC, "td3": TD3}
"""Every learner by its short name (rl-zoo3's names for SAC and TD3)."""

RECORDED_ALGORITHMS = ("stable_baselines3.ddpg.ddpg:DDPG", "sb3_contrib.tqc.tqc:TQC", "sb3_contrib.crossq.crossq:CrossQ")
"""Off-policy learners outside the table that a policy file may still name as the algorithm that trained it."""

# What a run folder may name without trust_classes: each learner of the table with its policy classes (the diffusion
# learners' common base too, which a user may pass as the policy), and the further learners by name.
for _learner in ALGORITHMS.values():
    _diffusion = [DiffusionPolicy] if issubclass(_learner, DiffusionOffPolicyAlgorithm) else []
    register_learner(_learner, [*_learner.policy_aliases.values(), *_diffusion])
for _name in RECORDED_ALGORITHMS:
    register_learner(_name)
# Fictitious play's distilled averages (sb3_difffp.fictitious_play.distillation): a diffusion policy, registered above,
# or the Gaussian control, fitted by the distiller that their files name.
_DISTILLER = "sb3_difffp.fictitious_play.distillation:fit_average"
register_learner(_DISTILLER, [SquashedGaussianPolicy])

OUR_ALGORITHMS = ("diffusion_ql", "qsm")
"""The learners of this package, which rl-zoo3 does not know until :func:`sb3_difffp.zoo.register`."""

LEARNER_ENTRY_POINTS = "sb3_difffp.learners"
"""The entry-point group through which an installed package registers its learners: ``name = "module:Class"``."""

# A policy file's distiller is registered as the algorithm of the distilled averages' files, but it is no learner.
_NOT_LEARNERS = frozenset({_DISTILLER})


def _spellings(path: str) -> list[str]:
    """
    ``"module:QualName"`` and the same name in each package above the module, where users import it from:
    ``stable_baselines3.sac.sac:SAC`` also as ``stable_baselines3.sac:SAC`` and ``stable_baselines3:SAC``.
    """
    module, _, qualname = path.partition(":")
    parts = module.split(".")
    return [path] + (
        [f"{'.'.join(parts[:n])}:{qualname}" for n in range(len(parts) - 1, 0, -1)] if "." not in qualname else []
    )


def registered_learners(installed: bool = True) -> dict[str, type | str]:
    """
    Every name a config's ``algo`` may give without ``trust_code`` besides the short names of :data:`ALGORITHMS`,
    mapped to the learner class (a class of the table) or to the exact ``"module:QualName"`` to import (a learner
    registered by name, with :func:`~sb3_difffp.store.policy_files.register_learner` or an entry point of the group
    :data:`LEARNER_ENTRY_POINTS`). A learner's spelling in a package above its module reads as the same learner; a
    spelling two learners would share is neither. Built from the registries only: nothing is imported.

    :param installed: include the entry points of installed packages (read from their metadata)
    """
    table: dict[str, type | str] = {}
    aliases: dict[str, set[type | str]] = {}

    def add(path: str, target: type | str) -> None:
        table[path] = target
        for alias in _spellings(path)[1:]:
            aliases.setdefault(alias, set()).add(target)

    for cls in ALGORITHMS.values():
        add(class_path(cls), cls)
    for path in sorted(registered_classes()[1] - _NOT_LEARNERS):
        if path not in table:
            add(path, path)
    for name, path in (registered_entry_points(LEARNER_ENTRY_POINTS) if installed else {}).items():
        if path not in table:
            add(path, path)
        if name not in ALGORITHMS:
            aliases.setdefault(name, set()).add(table[path])
    for alias, targets in aliases.items():
        if alias not in table and len(targets) == 1:
            table[alias] = next(iter(targets))
    return table


def refusal(what: str, name: Any, registered: str) -> ValueError:
    """
    The one-line refusal of a ``"module:QualName"`` that no registry holds, read without ``trust_code``.

    :param what: the config key (``"algo"``, ``"game"``)
    :param registered: what may be named instead
    """
    return ValueError(
        f"{what} {quote(name)} is not a registered {'learner' if what == 'algo' else what} ({registered}), and without "
        "trust a config names nothing else (a name outside the registries could run any code). If the code and the "
        "config are yours, pass --trust-code (sb3-difffp) or trust_code=True."
    )


def import_trusted(name: str, what: str) -> Any:
    """
    The object of ``"module:QualName"`` (its attribute path walked) that the user trusts (``trust_code``).

    :param what: the config key, for the messages (``"algo"``, ``"game"``)
    :raises ValueError: if it does not import, saying what to check
    """
    try:
        return import_object(name)
    except (ImportError, AttributeError) as error:
        raise ValueError(
            f"cannot import {what} {quote(name)} ({error}): is its module on the Python path (PYTHONPATH)?"
        ) from error


HYPERPARAMS_DIR = Path(__file__).resolve().parent / "zoo_configs"
"""The hyperparameter files, package data (the repository's top-level ``zoo_configs`` links here)."""


def algorithm_class(name: Any, trust_code: bool = False) -> type[OffPolicyAlgorithm]:
    """
    The learner class of a short name (a key of :data:`ALGORITHMS`) or of ``"module:Class"``.

    Without ``trust_code`` only a registered learner is resolved (:func:`registered_learners`): the name is compared
    with the registries before anything is imported, so that a config received with a results folder cannot make this
    machine import a module of its choosing (a file beside it) or reach an object through a module (``os.system``).

    :param name: a short name, a registered learner's ``"module:Class"`` (or its entry point's name), or, with
        ``trust_code``, any ``"module:Class"``
    :param trust_code: import any ``"module:Class"`` (your own learner class, in a config you wrote)
    :raises ValueError: for an unknown name, an unregistered name without ``trust_code``, a name that does not
        import, or a class that is not an SB3 off-policy algorithm; the message says what is allowed
    """
    choices = ", ".join(ALGORITHMS)
    if not isinstance(name, str):
        raise ValueError(f"an algorithm is a name ({choices}) or 'module:Class', got {quote(name)}.")
    if name in ALGORITHMS:
        return ALGORITHMS[name]
    # The package's own registries first: the installed packages' metadata is read only for a name they lack.
    target = registered_learners(installed=False).get(name) or registered_learners().get(name)
    if target is None:  # an installed learner by its class's own name, as a run made from Python records it
        target = registered_as(name, registered_entry_points(LEARNER_ENTRY_POINTS).values())
    if isinstance(target, str):  # registered by name: its own module imported, its one attribute read
        try:
            cls = import_registered(target, {target})
        except (ImportError, AttributeError) as error:
            raise ValueError(
                f"algo {quote(name)} is registered as {target!r}, which does not import ({error}): is its package installed?"
            ) from error
    elif target is not None:
        cls = target
    elif ":" not in name:
        raise ValueError(f"unknown algo {quote(name)}: choose one of {choices}, or give 'module:Class'.")
    elif not trust_code:
        raise refusal(
            "algo",
            name,
            f"{choices}, their classes as 'module:Class', or a '{LEARNER_ENTRY_POINTS}' entry point of an installed package",
        )
    else:
        cls = import_trusted(name, "algo")
    if not (isinstance(cls, type) and issubclass(cls, OffPolicyAlgorithm)):
        raise ValueError(f"algo {quote(name)} is not an SB3 off-policy algorithm; best responses need one (e.g. SAC).")
    if isinstance(target, str):  # an installed learner's policies, which its runs' pools name, are then readable too
        register_learner(cls, cls.policy_aliases.values())
    return cls


def hyperparams_path(name: str) -> Path:
    """
    The rl-zoo3-style hyperparameter file of the learner ``name``: ``zoo_configs/<name>.yml``.

    :param name: a key of :data:`ALGORITHMS`
    :raises ValueError: for a learner without a file
    """
    path = HYPERPARAMS_DIR / f"{name}.yml"
    if name not in ALGORITHMS or not path.is_file():
        raise ValueError(f"No sb3-difffp zoo config for algo {quote(name)}: there are {', '.join(map(repr, ALGORITHMS))}.")
    return path
