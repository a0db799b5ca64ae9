"""
Objects named as ``"module:QualName"``: how configs name a learner class and manifests store algorithm classes
and weighting callables. Importing a name runs that module's code: a name read from a file goes through here only
if it is on an allowlist (the learners registered with the policy files) or the user said that
they trust the file (``trust_code``, ``trust_classes``).
"""

import importlib
from typing import Any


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
