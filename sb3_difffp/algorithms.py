"""
The learners by short name, one table for the CLI, the experiment configs and rl-zoo3, and their tuned
hyperparameter files.

- :data:`ALGORITHMS`: ``diffusion_ql``, ``qsm`` (this package) and SB3's ``sac``, ``td3``, the names a config's
  ``algo``, ``sb3-difffp train --algo`` and rl-zoo3's ``--algo`` take;
- :data:`OUR_ALGORITHMS`: the ones this package adds to rl-zoo3;
- :func:`algorithm_class`: a short name or ``"module:Class"`` to an SB3 off-policy class (every best response of
  fictitious play is off-policy: it learns from a replay buffer while the opponent pool changes);
- :func:`hyperparams_path`: ``zoo_configs/<name>.yml``, the rl-zoo3-style file of each learner.
"""

from pathlib import Path
from typing import Any

from stable_baselines3 import SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_difffp.common.gaussian import SquashedGaussianPolicy
from sb3_difffp.common.imports import import_object
from sb3_difffp.common.io import quote
from sb3_difffp.common.off_policy import DiffusionOffPolicyAlgorithm
from sb3_difffp.common.policies import DiffusionPolicy
from sb3_difffp.diffusion_ql import DiffusionQL
from sb3_difffp.qsm import QSM
from sb3_difffp.store.policy_files import register_learner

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
register_learner("sb3_difffp.fictitious_play.distillation:fit_average", [SquashedGaussianPolicy])

OUR_ALGORITHMS = ("diffusion_ql", "qsm")
"""The learners of this package, which rl-zoo3 does not know until :func:`sb3_difffp.zoo.register`."""

TRUSTED_PACKAGES = ("sb3_difffp", "stable_baselines3", "sb3_contrib")
"""The packages whose modules a config may name (``algo: "stable_baselines3:SAC"``, ``game:
"sb3_difffp.envs.one_shot:hide_and_seek"``) without ``trust_code``: importing them runs only the code of these
installed packages, where any other module name could be a file beside the config."""


def is_trusted_module(name: str) -> bool:
    """Whether the ``"module:QualName"`` ``name`` lies in one of the :data:`TRUSTED_PACKAGES`."""
    return name.partition(":")[0].split(".")[0] in TRUSTED_PACKAGES


def import_named(name: str, what: str, trust_code: bool = False) -> Any:
    """
    The object a config names as ``"module:QualName"`` (its ``algo``, its ``game``), imported only from the
    :data:`TRUSTED_PACKAGES` unless ``trust_code``: a config received with a results folder must not make this machine
    import a module of its choosing (a file beside it, say).

    :param what: the config key, for the messages (``"algo"``, ``"game"``)
    :raises ValueError: for an untrusted module, or one that does not import; the message says what to do
    """
    if not (trust_code or is_trusted_module(name)):
        packages = ", ".join(TRUSTED_PACKAGES)
        noun = {"algo": "learners", "game": "games"}.get(what, "objects")
        raise ValueError(
            f"{what} {quote(name)} is outside the packages whose {noun} are imported without trust ({packages}): "
            f"importing it would run its module's code. If the code and the config are yours, pass --trust-code "
            "(sb3-difffp) or trust_code=True."
        )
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

    A ``"module:Class"`` name is imported, which runs its module's code: without ``trust_code`` only modules of the
    installed learner packages (:data:`TRUSTED_PACKAGES`) are
    (:func:`import_named`, which a config's ``game`` goes through too), so that a config received
    with a results folder cannot make this machine import a module of its choosing (a file beside it, say).

    :param name: a short name or ``"module:Class"``
    :param trust_code: import any ``"module:Class"`` (your own learner class, in a config you wrote)
    :raises ValueError: for an unknown name, an untrusted path, a path that does not import, or a class that is not an
        SB3 off-policy algorithm; the message says what is allowed
    """
    choices = ", ".join(ALGORITHMS)
    if not isinstance(name, str):
        raise ValueError(f"an algorithm is a name ({choices}) or 'module:Class', got {quote(name)}.")
    if name in ALGORITHMS:
        return ALGORITHMS[name]
    if ":" not in name:
        raise ValueError(f"unknown algo {quote(name)}: choose one of {choices}, or give 'module:Class'.")
    cls = import_named(name, "algo", trust_code)
    if not (isinstance(cls, type) and issubclass(cls, OffPolicyAlgorithm)):
        raise ValueError(f"algo {quote(name)} is not an SB3 off-policy algorithm; best responses need one (e.g. SAC).")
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
