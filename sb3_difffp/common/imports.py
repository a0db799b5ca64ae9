"""
Objects named as ``"module:QualName"``: how configs name a learner class and manifests store algorithm classes
and weighting callables. Importing a name runs that module's code: a name read from a file goes through here only
if it is on an allowlist (:data:`ALGORITHM_CLASSES` and the allowlists of the policy files) or the user said that
they trust the file (``trust_code``, ``trust_classes``).
"""

import importlib
from typing import Any

ALGORITHM_CLASSES = frozenset(
    {
        "sb3_difffp.diffusion_ql.diffusion_ql:DiffusionQL",
        "sb3_difffp.qsm.qsm:QSM",
        "stable_baselines3.sac.sac:SAC",
        "stable_baselines3.td3.td3:TD3",
        "stable_baselines3.ddpg.ddpg:DDPG",
        "sb3_contrib.tqc.tqc:TQC",
        "sb3_contrib.crossq.crossq:CrossQ",
    }
)
"""The learner classes that a record may name without ``trust_classes``: this package's, SB3's and sb3-contrib's
off-policy algorithms (the name is information: a record's algorithm is never imported to rebuild a policy)."""

TRUSTED_PACKAGES = ("sb3_difffp", "stable_baselines3", "sb3_contrib")
"""The packages whose modules a config may name (``algo: "stable_baselines3:SAC"``) without ``trust_code``: importing
them runs only the code of these installed packages, where any other module name could be a file beside the config."""


def is_trusted_module(name: str) -> bool:
    """Whether the ``"module:QualName"`` ``name`` lies in one of the :data:`TRUSTED_PACKAGES`."""
    return name.partition(":")[0].split(".")[0] in TRUSTED_PACKAGES


def class_path(obj: Any) -> str:
    """The ``"module:QualName"`` of a class or function."""
    return f"{obj.__module__}:{obj.__qualname__}"


def import_object(name: str) -> Any:
    """
    The object named by ``"module:QualName"`` (``"module:Outer.Inner"`` for a nested one).

    :raises ValueError: if ``name`` is not of that form
    :raises ImportError, AttributeError: if the module or the object does not exist
    """
    module_name, sep, qualname = name.partition(":") if isinstance(name, str) else ("", "", "")
    if not sep or not module_name or not qualname:
        raise ValueError(f"{name!r} is not of the form 'module:QualName'.")
    obj: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj
