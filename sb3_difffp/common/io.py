"""
Writes that a killed process cannot leave half done: every file of a run folder is written to a temporary name
beside its destination, flushed to disk, then renamed onto it (a rename within a folder is atomic). And reads that a
hostile file cannot turn into a hang or a traceback: every JSON and YAML document the package reads is bounded in
size and depth, YAML aliases are refused, and an error quotes at most :data:`QUOTE_LIMIT` characters of a value.
"""

import contextlib
import io
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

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


MAX_DEPTH = 64
"""How deeply a JSON or YAML document may nest: the package's own files nest a few levels; far deeper is hostile."""
MAX_JSON_BYTES = 64 * 2**20
"""The largest JSON file read (a payoff table of 100 iterations is about 1 MB)."""
MAX_YAML_BYTES = 2**20
"""The largest YAML document read (configs and hyperparameter files are a few kB)."""
QUOTE_LIMIT = 200
"""The most characters of a value that an error message quotes."""

# A JSON string, with its escapes: its brackets do not nest.
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def quote(value: Any, limit: int = QUOTE_LIMIT) -> str:
    """``repr(value)``, cut to ``limit`` characters (with the length it had) for an error message."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 3]}... ({len(text)} characters)"


def json_depth(data: bytes) -> int:
    """How deeply the JSON document ``data`` nests its arrays and objects (0 for a scalar), without parsing it."""
    brackets = np.frombuffer(_JSON_STRING.sub(b'""', data), dtype=np.uint8)
    steps = np.isin(brackets, (ord("["), ord("{"))).astype(np.int64) - np.isin(brackets, (ord("]"), ord("}")))
    return int(np.cumsum(steps).max(initial=0))


def parse_json(data: bytes, where: Any) -> Any:
    """
    The JSON value of ``data``, read from ``where`` (a path, for messages), once its size and depth are checked.

    :raises DamagedFileError: naming ``where`` if it is too large, nested too deeply, not UTF-8 or not JSON
    """
    if len(data) > MAX_JSON_BYTES:
        raise DamagedFileError(f"{where} holds {len(data)} bytes, more than the {MAX_JSON_BYTES} a JSON file may hold here.")
    depth = json_depth(data)
    if depth > MAX_DEPTH:
        raise DamagedFileError(f"{where} nests {depth} levels deep, more than the {MAX_DEPTH} a JSON file may here.")
    try:
        return json.loads(data.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DamagedFileError(f"{where} is not valid JSON ({error}): the file is damaged (cut short?).") from error


def parse_yaml(text: str, where: Any) -> Any:
    """
    The YAML document ``text``, read from ``where`` (for messages), as PyYAML's ``safe_load`` gives it, but bounded:
    at most :data:`MAX_YAML_BYTES` and :data:`MAX_DEPTH` levels, and no aliases (``*name``), whose expansion turns a
    small file into an unbounded value.

    :raises DamagedFileError: naming ``where`` if it is too large, nested too deeply or uses an alias
    :raises yaml.YAMLError: if it is not YAML
    """
    import yaml

    if len(text) > MAX_YAML_BYTES:
        raise DamagedFileError(f"{where} holds {len(text)} characters, more than the {MAX_YAML_BYTES} a YAML file may here.")

    class BoundedLoader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise DamagedFileError(f"{where} uses a YAML alias (line {mark.line + 1}): aliases are not accepted here.")
            self.depth += 1
            try:
                if self.depth > MAX_DEPTH:
                    raise DamagedFileError(f"{where} nests more than {MAX_DEPTH} levels deep, more than a YAML file may here.")
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

    loader = BoundedLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_json(path: Path, kind: type | None = None, what: str = "") -> Any:
    """
    The JSON value in ``path``, a ``kind`` if given (``what`` says which, for the message), bounded as
    :func:`parse_json` says.

    :raises DamagedFileError: naming ``path`` if it is not UTF-8 JSON, is too large or too deep, or holds another kind
        of value
    """
    path = Path(path)
    value = parse_json(path.read_bytes(), path)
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
