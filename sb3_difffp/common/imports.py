"""
Objects named as ``"module:QualName"``: how configs name a learner class and manifests store algorithm classes
and weighting callables. Importing a name runs that module's code: a name read from a file goes through here only
if it is on an allowlist (the learners registered with the policy files) or the user said that
they trust the file (``trust_code``, ``trust_classes``).
"""

import importlib
from typing import Any

from sb3_difffp.common.io import quote

TRUSTED_PACKAGES = ("sb3_difffp", "stable_baselines3", "sb3_contrib")
"""The packages whose modules a config may name (``algo: "stable_baselines3:SAC"``, ``game:
"sb3_difffp.envs.one_shot:hide_and_seek"``) without ``trust_code``: importing them runs only the code of these
installed packages, where any other module name could be a file beside the config."""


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
