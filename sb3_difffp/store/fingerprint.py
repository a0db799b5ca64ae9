"""
The fingerprint of a run's settings: what decides its results, as JSON data, so that a resume with other settings is
refused (``run.json``, key ``"fingerprint"``).

Every value is rendered stably, the same in every process: JSON types as they are (dict keys sorted, tuples as
lists), classes and functions by ``"module:QualName"``, numpy values as numbers or lists, objects by their ``repr``
(without a memory address) or, where that is the default one, by their class and attributes. A function is known by
its name only: two lambdas of one module, or two closures of one function, look the same.
"""

import json
import math
import re
from typing import Any

import numpy as np

_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def stable(value: Any, depth: int = 0) -> Any:
    """``value`` as JSON data that is the same in every process for the same setting."""
    if depth > 20:
        return _repr(value)
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, dict):
        return {str(key): stable(value[key], depth + 1) for key in sorted(value, key=str)}
    if isinstance(value, (list, tuple)):
        return [stable(item, depth + 1) for item in value]
    if isinstance(value, np.generic):
        return stable(value.item(), depth + 1)
    if isinstance(value, np.ndarray):
        return {"array": stable(value.tolist(), depth + 1), "dtype": str(value.dtype)}
    if isinstance(value, type) or (callable(value) and hasattr(value, "__qualname__") and hasattr(value, "__module__")):
        return f"{value.__module__}:{value.__qualname__}"
    if type(value).__repr__ is object.__repr__ and hasattr(value, "__dict__"):
        return {"class": stable(type(value), depth + 1), "attributes": stable(vars(value), depth + 1)}
    return _repr(value)


def _repr(value: Any) -> str:
    return _ADDRESS.sub("", repr(value))


def as_stored(fingerprint: dict[str, Any]) -> dict[str, Any]:
    """The fingerprint as it reads back from ``run.json`` (a JSON round trip)."""
    return json.loads(json.dumps(fingerprint))


def differences(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """
    The settings that differ, one phrase each (``"eval_episodes 20 (this run: 10)"``); a dict setting (the learners'
    keyword arguments, per player) is compared key by key.
    """
    found = []
    for key in sorted(set(stored) | set(current)):
        before, after = stored.get(key, "<unset>"), current.get(key, "<unset>")
        if before == after:
            continue
        if isinstance(before, dict) and isinstance(after, dict) and key.endswith("_kwargs"):
            found += _dict_differences(key, before, after)
        else:
            found.append(f"{key} {_short(before)} (this run: {_short(after)})")
    return found


def _dict_differences(name: str, before: dict[str, Any], after: dict[str, Any]) -> list[str]:
    found = []
    for key in sorted(set(before) | set(after)):
        old, new = before.get(key, "<unset>"), after.get(key, "<unset>")
        if old == new:
            continue
        if isinstance(old, dict) and isinstance(new, dict) and name == "algo_kwargs":  # one level per player
            found += [f"algo_kwargs of {key!r}: {phrase}" for phrase in _dict_differences("", old, new)]
        else:
            found.append(f"{name + ' ' if name else ''}{key} {_short(old)} (this run: {_short(new)})")
    return found


def _short(value: Any, limit: int = 80) -> str:
    text = json.dumps(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
