"""
Writes that a killed process cannot leave half done: every file of a run folder is written to a temporary name
beside its destination, flushed to disk, then renamed onto it (a rename within a folder is atomic).
"""

import contextlib
import io
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

TEMPORARY_SUFFIX = ".tmp"
"""The suffix of the temporary files (``.<name>.<random>.tmp``): a crash between write and rename leaves one."""


# What tempfile.mkstemp names a temporary of write_atomically: ".<name>." + 8 random characters + ".tmp".
_TEMPORARY_NAME = re.compile(r"\..+\.[a-z0-9_]{8}" + re.escape(TEMPORARY_SUFFIX))


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is named as a temporary file of :func:`write_atomically` (``.<name>.<random>.tmp``)."""
    return _TEMPORARY_NAME.fullmatch(Path(path).name) is not None


def remove_temporaries(folder: Path) -> list[Path]:
    """
    Remove the temporary files that interrupted writes left under ``folder``, in every subfolder: only plain files
    named as :func:`write_atomically` names them (dotfiles ``.<name>.<random>.tmp``); nothing else is touched, and
    links are not followed. Call it only where no other process is writing (when a run starts).

    :return: the files removed
    """
    removed = []
    for directory, _, files in os.walk(folder):
        for name in files:
            path = Path(directory) / name
            if is_temporary(path) and path.is_file() and not path.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path)
    return sorted(removed)


def write_atomically(path: Path, data: bytes) -> None:
    """
    Write ``data`` to a temporary file beside ``path``, flush it to disk, then rename it onto ``path``.

    :raises OSError: naming ``path`` (a read-only folder, a full disk, ...)
    """
    path = Path(path)
    try:
        fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX)
    except OSError as error:
        raise _naming(error, path) from error
    try:
        with os.fdopen(fd, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        if isinstance(error, OSError):
            raise _naming(error, path) from error
        raise


def _naming(error: OSError, path: Path) -> OSError:
    """``error`` with ``path`` as its file (a write to a descriptor, such as a full disk's, names none)."""
    if error.errno is None:
        return error
    return type(error)(error.errno, error.strerror, str(path))


class DamagedFileError(ValueError):
    """A file of a run folder that does not hold what it should (not JSON, cut short): the message names the file."""


def read_json(path: Path, kind: type | None = None, what: str = "") -> Any:
    """
    The JSON value in ``path``, a ``kind`` if given (``what`` says which, for the message).

    :raises DamagedFileError: naming ``path`` if it is not UTF-8 JSON or holds another kind of value
    """
    path = Path(path)
    try:
        value = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DamagedFileError(f"{path} is not valid JSON ({error}): the file is damaged (cut short?).") from error
    if kind is not None and not isinstance(value, kind):
        raise DamagedFileError(f"{path} must hold {what or kind.__name__}, got {type(value).__name__}.")
    return value


def write_json_atomically(path: Path, data: Any) -> None:
    """``data`` as indented JSON, through :func:`write_atomically`."""
    write_atomically(path, json.dumps(data, indent=2).encode("utf-8"))


def save_model_atomically(model: Any, path: Path) -> None:
    """``model.save(path)`` (an SB3 algorithm) through memory and :func:`write_atomically`: no half-written zip."""
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomically(path, buffer.getvalue())
