"""
Objects named as ``"module:QualName"``: how configs name a game or a learner and manifests store algorithm classes
and weighting callables. Importing a name runs that module's code, and reading an attribute path can reach any object
the module holds (``os.system`` through a module that imports ``os``). So a name read from a file is resolved in one
of two ways only:

- :func:`import_registered`: the name is compared with an allowlist of exact names (the registered games and
  learners, the policy classes of the policy files) before anything is imported, then exactly its module is imported
  and exactly its attribute read;
- :func:`import_object`: any name, its attribute path walked, only when the user said that they trust the file
  (``trust_code``, ``trust_classes``, ``trusted``).

Installed packages register their games and learners through entry points (:func:`registered_entry_points`), read
from the packages' metadata without importing them.
"""

import importlib
import importlib.metadata
from collections.abc import Collection, Iterable
from typing import Any


class UnregisteredNameError(ValueError):
    """A ``"module:QualName"`` that is not on the allowlist it was to be resolved through; nothing was imported."""


def class_path(obj: Any) -> str:
    """The ``"module:QualName"`` of a class or function."""
    return f"{obj.__module__}:{obj.__qualname__}"


def split_name(name: Any) -> tuple[str, str]:
    """
    The module and the QualName of ``"module:QualName"``.

    :raises ValueError: if ``name`` is not of that form
    """
    module_name, sep, qualname = name.partition(":") if isinstance(name, str) else ("", "", "")
    if not sep or not module_name or not qualname:
        raise ValueError(f"{name!r} is not of the form 'module:QualName'.")
    return module_name, qualname


def import_object(name: str) -> Any:
    """
    The object named by ``"module:QualName"`` (``"module:Outer.Inner"`` for a nested one), its attribute path walked:
    only for a name the user trusts, or one already compared equal to an allowlisted name (:func:`import_registered`).

    :raises ValueError: if ``name`` is not of that form
    :raises ImportError, AttributeError: if the module or the object does not exist
    """
    module_name, qualname = split_name(name)
    obj: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def import_registered(name: str, allowed: Collection[str]) -> Any:
    """
    The object of ``name``, one of the exact names ``allowed``: the string is compared before anything is imported,
    then only its own module is imported and only its registered attribute read.

    :raises UnregisteredNameError: if ``name`` is not in ``allowed`` (nothing was imported)
    :raises ImportError, AttributeError: if the registered module or object does not exist
    """
    if not isinstance(name, str) or name not in allowed:
        raise UnregisteredNameError(f"{name!r} is not a registered name; it was not imported.")
    return import_object(name)


def registered_entry_points(group: str) -> dict[str, str]:
    """
    The entry points of ``group`` that installed packages declare, by name, each as ``"module:QualName"``: read from
    the packages' metadata, importing nothing. A name that two packages declare differently is left out (neither is
    what the name means), and so is an entry point that names a module alone.
    """
    found: dict[str, set[str]] = {}
    for entry_point in importlib.metadata.entry_points(group=group):
        if entry_point.attr:
            found.setdefault(entry_point.name, set()).add(f"{entry_point.module}:{entry_point.attr}")
    return {name: next(iter(values)) for name, values in sorted(found.items()) if len(values) == 1}


def registered_as(name: str, paths: Iterable[str]) -> str | None:
    """
    The one of the registered ``paths`` (an entry-point group's) whose object is named ``name`` by its own
    ``"module:QualName"``, which a run made from Python records and which may differ from where its package registers
    it (``my_games.chase:ChaseGame`` for ``my_games:ChaseGame``); None if none. Only for a name no registry spells:
    each registered object is imported (its own module, its one attribute) and compared, none is called; one that does
    not import is skipped.
    """
    if not isinstance(name, str) or ":" not in name:
        return None
    for path in sorted(set(paths)):
        try:
            obj = import_registered(path, {path})
        except Exception:  # an installed package that does not import registers nothing here
            continue
        module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
        if isinstance(module, str) and isinstance(qualname, str) and f"{module}:{qualname}" == name:
            return path
    return None
