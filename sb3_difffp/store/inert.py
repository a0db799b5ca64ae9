"""
The inert pieces of every file a run folder holds: sha256 digests, checked before any byte is decoded, and Gymnasium
spaces as JSON data.
"""

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_difffp.common.io import DamagedFileError, quote, read_bounded

MAX_POLICY_BYTES = 2**30
"""The largest policy weights file read (a policy of 250 million float32 parameters; the learners' are a few MB)."""
MAX_STATE_BYTES = 8 * 2**30
"""The largest learner-state file read (optimizers and a replay buffer: a million transitions of 500 numbers)."""


class CheckpointIntegrityError(ValueError):
    """A checkpoint that cannot be loaded, or whose bytes or parameters are not the ones its record holds."""


def file_digest(data: bytes) -> str:
    """The sha256 of a file's bytes, as 64 hex digits."""
    return hashlib.sha256(data).hexdigest()


def is_digest(value: Any) -> bool:
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)


def read_verified(path: Path, digest: str, record: str, limit: int = MAX_POLICY_BYTES) -> bytes:
    """
    The bytes of ``path``, a regular file of at most ``limit`` bytes (:func:`~sb3_difffp.common.io.read_bounded`),
    after checking that their sha256 is ``digest``. Allocates the file's size once; takes the time of hashing it.

    :param record: the file that recorded the digest, for messages
    :param limit: the most bytes the file may hold
    :raises FileNotFoundError: if the file is missing
    :raises CheckpointIntegrityError: naming the file and ``record``, if it is not a regular file, cannot be read
        (permissions, a name too long), is larger than ``limit`` or its bytes are not the recorded ones
    """
    path = Path(path)
    try:
        data = read_bounded(path, limit, "a checkpoint file")
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} is missing (listed in {record}).") from None
    except DamagedFileError as error:
        raise CheckpointIntegrityError(f"{error} It is listed in {record}; it was not read.") from None
    except OSError as error:  # a name too long for the system, a folder in its place, no permission: named by the record
        raise CheckpointIntegrityError(
            f"{path} cannot be read ({error.strerror or error}): it is listed in {record}; it was not read."
        ) from None
    actual = file_digest(data)
    if actual != digest:
        raise CheckpointIntegrityError(
            f"{path} is not the file recorded in {record}: sha256 {actual} != {digest}. The file was replaced or "
            "modified after it was written; it was not read."
        )
    return data


# -------------------------------------------------------------------------------------------- the JSON codec


BOX_DTYPES = ("bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "float16", "float32")
BOX_DTYPES += ("float64",)
"""The dtypes a stored Box may have, by name."""


def box_to_json(space: spaces.Box) -> dict[str, Any]:
    """A Box as JSON: its bounds, shape and dtype (a pool manifest's form; :func:`space_to_json` adds its type)."""
    return {"low": space.low.tolist(), "high": space.high.tolist(), "shape": list(space.shape), "dtype": space.dtype.name}


def box_from_json(data: dict[str, Any]) -> spaces.Box:
    """The Box of :func:`box_to_json`, its bounds checked against its shape."""
    # By name only: numpy parses other dtype strings (comma lists, shapes) with its own parser, which a damaged file can
    # make raise anything; and a string or void dtype's item may be of any size ("S2000000000": 2 GB of one bound).
    if data["dtype"] not in BOX_DTYPES:
        raise ValueError(f"a Box's dtype is the name of a numeric dtype ({', '.join(BOX_DTYPES)}), got {quote(data['dtype'])}")
    dtype = np.dtype(data["dtype"])
    low = np.asarray(data["low"], dtype=dtype)
    high = np.asarray(data["high"], dtype=dtype)
    shape = tuple(data["shape"])
    if low.shape != shape or high.shape != shape:
        raise ValueError(f"Box bounds of shapes {low.shape} and {high.shape} do not match its shape {shape}.")
    return spaces.Box(low=low, high=high, dtype=dtype)


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """A Box, Discrete, MultiDiscrete or MultiBinary space as JSON."""
    if isinstance(space, spaces.Box):
        return {"type": "Box", **box_to_json(space)}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiDiscrete):
        return {"type": "MultiDiscrete", "nvec": space.nvec.tolist()}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    raise ValueError(f"The space {space} cannot be stored (Box, Discrete, MultiDiscrete and MultiBinary can).")


def space_from_json(data: Any) -> spaces.Space:
    kind = data["type"]
    if kind == "Box":
        return box_from_json(data)
    if kind == "Discrete":
        return spaces.Discrete(int(data["n"]), start=int(data["start"]))
    if kind == "MultiDiscrete":
        return spaces.MultiDiscrete(np.asarray(data["nvec"], dtype=np.int64))
    if kind == "MultiBinary":
        return spaces.MultiBinary(data["n"])
    raise ValueError(f"unknown space type {kind!r}")
