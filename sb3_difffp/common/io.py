"""
Writes that a killed process cannot leave half done: every file of a run folder is written to a temporary name
beside its destination, flushed to disk, then renamed onto it (a rename within a folder is atomic).
"""

import contextlib
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

TEMPORARY_SUFFIX = ".tmp"
"""The suffix of the temporary files (``.<name>.<random>.tmp``): a crash between write and rename leaves one."""


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, flush it to disk, then rename it onto ``path``."""
    path = Path(path)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def write_json_atomically(path: Path, data: Any) -> None:
    """``data`` as indented JSON, through :func:`write_atomically`."""
    write_atomically(path, json.dumps(data, indent=2).encode("utf-8"))


def save_model_atomically(model: Any, path: Path) -> None:
    """``model.save(path)`` (an SB3 algorithm) through memory and :func:`write_atomically`: no half-written zip."""
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomically(path, buffer.getvalue())
