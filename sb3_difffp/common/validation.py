"""
The checks every argument of the package shares: what counts as a number and as an integer.

Python and NumPy scalars both count (a value read from an array is a NumPy scalar); a bool never does, though
Python's ``bool`` is an ``int``: ``n_iterations=True`` is a mistake, not 1.
"""

import math
from typing import Any

import numpy as np


def is_number(value: Any) -> bool:
    """A real number (Python or NumPy), not a bool: what the numeric arguments accept."""
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)


def is_finite_number(value: Any) -> bool:
    """A finite real number (Python or NumPy), not a bool: what the games' numeric arguments accept."""
    return is_number(value) and math.isfinite(value)


def is_int(value: Any, minimum: int | None = None) -> bool:
    """An integer (Python or NumPy), not a bool, and at least ``minimum`` if given."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
        return False
    return minimum is None or value >= minimum


def is_count(value: Any) -> bool:
    """An integer >= 0 (Python or NumPy), not a bool: what the step-count arguments accept."""
    return is_int(value, 0)
