"""
Writes that a killed process cannot leave half done: every file of a run folder is written to a temporary name
beside its destination, flushed to disk, then renamed onto it (a rename within a folder is atomic); and that stay where
they were meant to go: a folder whose writes must stay inside another one (a run folder's ``staging/``, its pools) is
reached through descriptors opened without following links (:func:`open_folders_with`). And reads that a
hostile file cannot turn into a hang or a traceback: every file is read through :func:`read_bounded` (a regular file
only, its size checked before a byte is read, the read stopped at the limit), every JSON and YAML document is bounded
in size and depth by checks linear in its size, YAML aliases and repeated keys are refused, and an error is one line
naming the file that quotes at most :data:`QUOTE_LIMIT` characters of a value.
"""

import contextlib
import errno
import gc
import io
import json
import os
import re
import secrets
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

TEMPORARY_SUFFIX = ".tmp"
"""The suffix of the temporary files (``.<name>.<random>.tmp``): a crash between write and rename leaves one."""


# What tempfile.mkstemp names a temporary of write_atomically: ".<name>." + 8 random characters + ".tmp".
_TEMPORARY_NAME = re.compile(r"\.(.+)\.[a-z0-9_]{8}" + re.escape(TEMPORARY_SUFFIX))


def is_temporary(path: str | Path, names: re.Pattern[str] | None = None) -> bool:
    """
    Whether ``path`` is named as a temporary file of :func:`write_atomically` (``.<name>.<random>.tmp``); with
    ``names``, as the temporary of a file whose name ``names`` matches whole.
    """
    match = _TEMPORARY_NAME.fullmatch(Path(path).name)
    return match is not None and (names is None or names.fullmatch(match.group(1)) is not None)


def remove_temporaries(folder: str | Path, names: re.Pattern[str], dir_fd: int | None = None) -> list[str]:
    """
    Remove the temporary files that interrupted writes left in ``folder`` (not in its subfolders): only plain files
    named as :func:`write_atomically` names the temporary of a file whose name ``names`` matches whole; nothing else
    is touched. The folder is opened without following a link (relative to the open folder ``dir_fd`` if given) and
    each file is removed through that descriptor, so a link put in the folder's place, or in a file's, is never
    followed. Call it only where no other process is writing (when a run starts).

    :return: the names of the files removed (none for a missing folder)
    :raises OSError: if ``folder`` is a link (``ELOOP``) or not a folder (``ENOTDIR``)
    """
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=dir_fd)
    except FileNotFoundError:
        return []
    removed = []
    try:
        with os.scandir(fd) as entries:
            candidates = [entry.name for entry in entries if is_temporary(entry.name, names)]
        for name in candidates:
            with contextlib.suppress(FileNotFoundError):
                if stat.S_ISREG(os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode):
                    os.unlink(name, dir_fd=fd)
                    removed.append(name)
    finally:
        os.close(fd)
    return sorted(removed)


FolderOpener = Callable[[Path, Path], contextlib.AbstractContextManager[int | None]]
"""
``opener(folder, target)``: a context manager of a descriptor of ``folder`` for writing ``target`` in it (the folder
made if it is missing), or of None for a folder it does not guard (then the path is used as it is).
"""
_folder_opener: FolderOpener | None = None
# What tempfile.mkstemp draws a temporary's random part from (and _TEMPORARY_NAME matches).
_NAME_CHARACTERS = "abcdefghijklmnopqrstuvwxyz0123456789_"


def open_folders_with(opener: FolderOpener | None) -> None:
    """
    Have :func:`write_atomically` and :func:`make_folders` reach every folder they write in through ``opener``
    (:data:`FolderOpener`), or by its path again with None. :mod:`sb3_difffp.store.folder_guard`, which knows a run
    folder's layout, sets it when it is imported: every write into a run's own folders then goes through folders opened
    without following links, whoever makes it (the trainer, a best response's worker process).
    """
    global _folder_opener
    _folder_opener = opener


def _opened_folder(folder: Path, target: Path) -> contextlib.AbstractContextManager[int | None]:
    return contextlib.nullcontext(None) if _folder_opener is None else _folder_opener(folder, target)


def make_folders(folder: str | os.PathLike) -> None:
    """
    Make ``folder`` and the folders above it that are missing (``mkdir -p``); a folder that :func:`open_folders_with`
    guards is made through the descriptor of the one above it, so a link put in place of one is refused, not followed.

    :raises OSError: naming the folder (a read-only folder, a file in its place)
    """
    folder = Path(folder)
    with _opened_folder(folder, folder) as fd:
        if fd is None:
            folder.mkdir(parents=True, exist_ok=True)


def write_atomically(path: Path, data: bytes) -> None:
    """
    Write ``data`` to a temporary file beside ``path``, flush it to disk, then rename it onto ``path``; in a folder that
    :func:`open_folders_with` guards, through that folder's descriptor (the temporary made without following a link, the
    rename within the folder opened, so a link in place of ``path`` is replaced, never written through).

    :raises OSError: naming ``path`` (a read-only folder, a full disk, ...)
    """
    path = Path(path)
    with _opened_folder(path.parent, path) as fd:
        if fd is not None:
            _write_in_folder(fd, path, data)
            return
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


def _write_in_folder(fd: int, path: Path, data: bytes) -> None:
    """
    :func:`write_atomically` of ``path`` into the folder opened as ``fd``: the temporary is made there, without following
    a link; the rename is by path (what a fault-injection test observes, as of every write), once the path is checked,
    right before it, to lead to that same folder still.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):  # as mkstemp: another name for a name taken (by another writer's temporary)
        # secrets, not random: a run seeds random, and its results must not depend on how many files it wrote.
        temporary = f".{path.name}.{''.join(secrets.choice(_NAME_CHARACTERS) for _ in range(8))}{TEMPORARY_SUFFIX}"
        try:
            file_fd = os.open(temporary, flags, 0o600, dir_fd=fd)
            break
        except FileExistsError:
            continue
        except OSError as error:
            raise _naming(error, path) from error
    else:
        raise FileExistsError(errno.EEXIST, "no free temporary name beside the file", str(path))
    try:
        with os.fdopen(file_fd, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        if not _leads_to(path.parent, fd):  # the folder was swapped (for a link) since it was opened
            with _opened_folder(path.parent, path):  # the refusal that names the link, if a link is in the way
                pass
            raise OSError(errno.ESTALE, "its folder was replaced while it was written; nothing was renamed", str(path))
        os.replace(path.parent / temporary, path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            os.unlink(temporary, dir_fd=fd)
        if isinstance(error, OSError):
            raise _naming(error, path) from error
        raise


def _leads_to(folder: Path, fd: int) -> bool:
    """Whether the path ``folder`` leads to the folder open as ``fd`` (the same file on the same device)."""
    try:
        here, there = os.stat(folder), os.fstat(fd)
    except OSError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _naming(error: OSError, path: Path) -> OSError:
    """``error`` with ``path`` as its file (a write to a descriptor, such as a full disk's, names none)."""
    if error.errno is None:
        return error
    return type(error)(error.errno, error.strerror, str(path))


class DamagedFileError(ValueError):
    """A file of a run folder that does not hold what it should (not JSON, cut short): the message names the file."""


MAX_DEPTH = 64
"""How deeply a JSON or YAML document may nest: the package's own files nest a few levels; far deeper is hostile."""
MAX_JSON_BYTES = 16 * 2**20
"""
The largest JSON file read (a history or a manifest of 1000 iterations is about 1 MB): parsed in under a second.
The payoff table, which grows as the square of the iterations, has its own limit
(:data:`~sb3_difffp.store.payoff_file.MAX_PAYOFFS_BYTES`).
"""
MAX_YAML_BYTES = 64 * 2**10
"""The largest YAML document read (configs are under 1 kB): parsed in well under a second."""
QUOTE_LIMIT = 200
"""The most characters of a value that an error message quotes."""


def quote(value: Any, limit: int = QUOTE_LIMIT) -> str:
    """``repr(value)``, cut to ``limit`` characters (with the length it had) for an error message."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 3]}... ({len(text)} characters)"


def one_line(text: Any) -> str:
    """``str(text)`` with its line breaks and runs of spaces made single spaces: a library's message as one line."""
    return " ".join(str(text).split())


# What a file that is not a regular file is, for messages.
_FILE_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def _refuse_unless_regular(path: Path, mode: int) -> None:
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _FILE_KINDS if test(mode)), "a special file")
        raise DamagedFileError(f"{path} is {kind}, not a regular file: only regular files are read here.")


def read_bounded(path: str | os.PathLike, limit: int, what: str = "a file") -> bytes:
    """
    The bytes of ``path``, read only if it is a regular file of at most ``limit`` bytes: a FIFO, a device or a socket
    is refused without waiting on it (it is opened without blocking and checked on the open descriptor), and the size
    is taken from that descriptor before a byte is read, so a sparse file of any size costs nothing. The read stops at
    ``limit + 1`` bytes, for a file that grows while it is read. Allocates at most the file's size, plus one byte.

    :param limit: the most bytes the file may hold
    :param what: what the file is, for the message (``"a JSON file"``)
    :raises FileNotFoundError: if ``path`` does not exist
    :raises DamagedFileError: naming ``path`` if it is not a regular file, holds more than ``limit`` bytes, or is no
        file name (a NUL byte in it)
    :raises OSError: naming ``path``, if it cannot be opened or read (permissions, a name too long)
    """
    path = Path(path)
    try:
        # A socket cannot be opened, and a FIFO or device is best refused before it is: its kind from stat first.
        _refuse_unless_regular(path, os.stat(path).st_mode)
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
        fd = os.open(path, flags)
    except (FileNotFoundError, DamagedFileError):
        raise
    except OSError as error:
        raise _naming(error, path) from error
    except ValueError:  # os.stat's refusal of a name with a NUL byte, which a record may list
        raise DamagedFileError(f"{quote(str(path))} is not a file name: it holds a NUL byte.") from None
    with os.fdopen(fd, "rb") as file:
        status = os.fstat(file.fileno())  # of what was opened: a file swapped in since the stat is refused as well
        _refuse_unless_regular(path, status.st_mode)
        if status.st_size > limit:
            raise DamagedFileError(f"{path} holds {status.st_size} bytes, more than the {limit} {what} may hold here.")
        try:
            data = file.read(status.st_size + 1)
            if len(data) > status.st_size:  # it grew since the fstat: read on, to the limit
                data += file.read(limit + 1 - len(data))
        except OSError as error:
            raise _naming(error, path) from error
    if len(data) > limit:
        raise DamagedFileError(f"{path} holds more than the {limit} bytes {what} may hold here (it grew as it was read).")
    return data


def decode_text(data: bytes, where: Any, what: str = "a text file") -> str:
    """
    ``data`` decoded as UTF-8, read from ``where`` (for messages).

    :raises DamagedFileError: naming ``where`` and the first byte that is not UTF-8
    """
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise DamagedFileError(
            f"{where} is not UTF-8 text ({error.reason} at byte {error.start}): {what} is read as UTF-8."
        ) from None


_DEPTH_CHUNK = 2**20
"""Bytes of a JSON document scanned at once by :func:`json_depth` (its working arrays are a few times this)."""
_QUOTE, _BACKSLASH = ord('"'), ord("\\")
_BRACKET_STEP = np.zeros(256, dtype=np.int8)
_BRACKET_STEP[[ord("["), ord("{")]] = 1
_BRACKET_STEP[[ord("]"), ord("}")]] = -1


def json_depth(data: bytes) -> int:
    """
    How deeply the JSON document ``data`` nests its arrays and objects (0 for a scalar), without parsing it: one pass
    over the bytes, in chunks of :data:`_DEPTH_CHUNK`, whatever the bytes are (a fixed few operations per byte, and
    working arrays of a few megabytes, whatever the size).

    The pass is a state machine run with array operations: a quote opens or closes a string unless an odd run of
    backslashes precedes it, and brackets count only outside strings. On a valid document it is the exact depth; on
    another it is at least the depth that a parser reaches before it finds the first error (the bytes before that
    error are a valid start of a document), so the check bounds the parser either way.
    """
    view = np.frombuffer(data, dtype=np.uint8)
    in_string = 0  # whether the chunk starts inside a string
    odd_run = False  # whether the bytes before the chunk end in an odd run of backslashes (the next byte is escaped)
    depth = deepest = 0
    for start in range(0, len(view), _DEPTH_CHUNK):
        chunk = view[start : start + _DEPTH_CHUNK]
        quotes = chunk == _QUOTE
        backslashes = chunk == _BACKSLASH
        if odd_run or backslashes.any():
            positions = np.arange(len(chunk), dtype=np.int32)
            # The last byte at or before each position that is not a backslash (before the chunk: -1, or -2 after an
            # odd run), so that position - last is the length, or its parity, of the run of backslashes ending there.
            last = np.maximum.accumulate(np.where(backslashes, np.int32(-2 if odd_run else -1), positions))
            ends_odd_run = backslashes & ((positions - last) & 1).astype(bool)
            quotes[0] &= not odd_run
            quotes[1:] &= ~ends_odd_run[:-1]
            odd_run = bool(ends_odd_run[-1])
        inside = ((np.cumsum(quotes, dtype=np.int32) + in_string) & 1).astype(bool)
        in_string = int(inside[-1])
        steps = _BRACKET_STEP[chunk]
        steps[inside] = 0
        levels = np.cumsum(steps, dtype=np.int32)
        deepest = max(deepest, depth + int(levels.max()))
        depth += int(levels[-1])
    return deepest


def parse_json(data: bytes, where: Any, limit: int = MAX_JSON_BYTES) -> Any:
    """
    The JSON value of ``data``, read from ``where`` (a path, for messages), once its size (at most ``limit`` bytes)
    and depth (:func:`json_depth`) are checked. The values Python makes of a document take at most about 40 times its
    size (a list of empty lists, ``[[],[],...]``, is the worst case), besides the document decoded as text (once to
    four times its size).

    :raises DamagedFileError: naming ``where`` if it is too large, nested too deeply, not UTF-8 or not JSON, or holds
        a value Python cannot make (an integer of more than 4300 digits) or memory cannot hold
    """
    if len(data) > limit:
        raise DamagedFileError(f"{where} holds {len(data)} bytes, more than the {limit} a JSON file may hold here.")
    depth = json_depth(data)
    if depth > MAX_DEPTH:
        raise DamagedFileError(f"{where} nests {depth} levels deep, more than the {MAX_DEPTH} a JSON file may here.")
    collecting = gc.isenabled()
    gc.disable()  # the values made are all new and hold no cycle: collecting as they are made only costs time
    try:
        return json.loads(bytes(data).decode("utf-8"))
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError, and int()'s refusal of more than 4300 digits
        raise DamagedFileError(f"{where} is not valid JSON ({one_line(error)}): the file is damaged (cut short?).") from error
    except MemoryError:
        raise DamagedFileError(f"{where} holds more values than memory holds: it is not a file this package wrote.") from None
    finally:
        if collecting:
            gc.enable()


def read_json(path: Path, kind: type | None = None, what: str = "", limit: int = MAX_JSON_BYTES) -> Any:
    """
    The JSON value in ``path``, a ``kind`` if given (``what`` says which, for the message), read through
    :func:`read_bounded` (at most ``limit`` bytes) and bounded as :func:`parse_json` says.

    :raises FileNotFoundError: if ``path`` does not exist
    :raises DamagedFileError: naming ``path`` if it is not a regular file, is not UTF-8 JSON, is too large or too
        deep, or holds another kind of value
    """
    path = Path(path)
    value = parse_json(read_bounded(path, limit, "a JSON file"), path, limit)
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
