"""
The inert pieces of every file a run folder holds: sha256 digests, checked before any byte is decoded, and Gymnasium
spaces as JSON data.
"""

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces


class CheckpointIntegrityError(ValueError):
    """A checkpoint that cannot be loaded, or whose bytes or parameters are not the ones its record holds."""


def file_digest(data: bytes) -> str:
    """The sha256 of a file's bytes, as 64 hex digits."""
    return hashlib.sha256(data).hexdigest()


def is_digest(value: Any) -> bool:
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)


def read_verified(path: Path, digest: str, record: str) -> bytes:
    """
    The bytes of ``path``, after checking that their sha256 is ``digest``.

    :param record: the file that recorded the digest, for messages
    :raises FileNotFoundError: if the file is missing
    :raises CheckpointIntegrityError: naming the file, if its bytes are not the recorded ones
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing (listed in {record}).")
    data = path.read_bytes()
    actual = file_digest(data)
    if actual != digest:
        raise CheckpointIntegrityError(
            f"{path} is not the file recorded in {record}: sha256 {actual} != {digest}. The file was replaced or "
            "modified after it was written; it was not read."
        )
    return data


# -------------------------------------------------------------------------------------------- the JSON codec


def box_to_json(space: spaces.Box) -> dict[str, Any]:
    """A Box as JSON: its bounds, shape and dtype (a pool manifest's form; :func:`space_to_json` adds its type)."""
    return {"low": space.low.tolist(), "high": space.high.tolist(), "shape": list(space.shape), "dtype": space.dtype.name}


def box_from_json(data: dict[str, Any]) -> spaces.Box:
    """The Box of :func:`box_to_json`, its bounds checked against its shape."""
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
