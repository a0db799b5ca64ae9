"""
The layout of the folders that fictitious play writes, in one place: the trainer, the experiments layer and the
CLI ask these types for a path and never spell one themselves.

A run folder (:class:`RunDirectory`, the ``save_dir`` of :class:`~sb3_difffp.fictitious_play.FictitiousPlay`)::

    run.json              the settings the run was started with, and their fingerprint (a resume must match them)
    run.lock              held by the one process that writes the folder (run.lock.owner: its pid and host)
    history.json          one record per completed iteration (docs/metrics.md lists the keys)
    progress.csv          the same records as a table
    pools/<player>/       each player's pool: manifest.json and two inert files per best response (docs/design.md)
    learners/<player>/    with warm starts: the optimizers (and replay buffer) of the best response of the last
                          iteration the history records, inert files
    distilled/<player>/   with average="distilled": the average strategy of each iteration as one policy, inert files
    staging/              best responses (inert files and a record) and evaluations of the iteration in progress
                          (deleted once the history records it and its learner states are kept)
    scores/<scoring>/     best responses and results of a reference scoring, one folder per learner and budget

An experiment folder (:class:`ExperimentDirectory`, the ``--out`` of ``sb3-difffp fp``) holds ``config.yml`` and
one run folder per seed, ``seed<k>/``; ``config.lock`` is held while ``config.yml`` is compared and written.

A run writes only into a folder that is new, empty, or a run folder (:meth:`RunDirectory.refuse_foreign`), checked
before anything in it is made or removed; it removes only its own temporaries, in its own folders, and its clean-ups
work through folders opened without following links.
"""

import contextlib
import datetime
import errno
import functools
import os
import re
import socket
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import filelock

from sb3_difffp.common.io import (
    DamagedFileError,
    is_temporary,
    read_bounded,
    read_json,
    remove_temporaries,
    write_atomically,
    write_json_atomically,
)

RUN_FILE = "run.json"
LOCK_FILE = "run.lock"
OWNER_FILE = "run.lock.owner"
HISTORY_FILE = "history.json"
PROGRESS_FILE = "progress.csv"
CONFIG_FILE = "config.yml"
CONFIG_LOCK_FILE = "config.lock"
CONFIG_LOCK_TIMEOUT = 30.0
"""Seconds a start waits for another start's comparison and write of ``config.yml`` (which take milliseconds)."""
MANIFEST_FILE = "manifest.json"
PAYOFFS_FILE = "payoffs.json"
RECORD_SUFFIX = ".record.json"
"""The suffix of a staged best response's record of its files and digests, beside them in ``staging/``."""
RUN_ENTRIES = frozenset(
    {RUN_FILE, LOCK_FILE, OWNER_FILE, HISTORY_FILE, PROGRESS_FILE, PAYOFFS_FILE}
    | {"pools", "learners", "distilled", "staging", "scores"}
)
"""What a run folder holds at its top (besides the temporaries of its files): what a new run may find there."""
# The files the package writes in each folder of a run ("*": each subfolder of the one before), whose temporaries a
# start removes: a name outside these, in a folder outside these, is never the package's.
_OWN_FILES: dict[tuple[str, ...], re.Pattern[str]] = {
    (): re.compile(r"run\.json|run\.lock\.owner|history\.json|progress\.csv|payoffs\.json"),
    ("staging",): re.compile(r"iteration_\d{4}_.+"),
    ("pools", "*"): re.compile(r"manifest\.json|iteration_\d{4}\..+"),
    ("learners", "*"): re.compile(r"state\.safetensors|state\.json|state\.record\.json"),
    ("distilled", "*"): re.compile(r"iteration_\d{4}\..+"),
    ("scores", "*"): re.compile(r"settings\.txt|after_\d{4}\.json|iteration_\d{4}_.+"),
}
_SEED_FOLDER = re.compile(r"seed\d+")


def run_folder_of(pool_directory: Path) -> Path:
    """The run folder a pool directory belongs to (``<run>/pools/<player>``), or the directory itself."""
    pool_directory = Path(pool_directory)
    return pool_directory.parent.parent if pool_directory.parent.name == "pools" else pool_directory


def scoring_result(scoring: Path, n_best_responses: int) -> Path:
    """The result of a reference scoring of the profile after ``n_best_responses`` iterations, in its folder."""
    return Path(scoring) / f"after_{n_best_responses:04d}.json"


def payoffs_file_of(pool_directory: Path) -> Path:
    """The payoff table of the run a pool directory belongs to."""
    return run_folder_of(pool_directory) / PAYOFFS_FILE


class RunFolderLinkError(ValueError):
    """A run folder that holds a symbolic link: the message names the links."""


class ForeignFolderError(ValueError):
    """A folder that is neither new, nor empty, nor a run folder: a run writes nothing there (the message names it)."""


class RunFolderInUseError(RuntimeError):
    """Another process holds the lock of a run folder (it writes there): the message names the folder and the holder."""


def _subfolders(fd: int) -> list[str]:
    """The names of the folders in the open folder ``fd``, links left out."""
    with os.scandir(fd) as entries:
        return sorted(entry.name for entry in entries if entry.is_dir(follow_symlinks=False))


def holding_the_lock(method: Callable[..., Any]) -> Callable[..., Any]:
    """A method of an object with a ``run_dir`` that writes that folder: it holds the folder's lock (reentrant)."""

    @functools.wraps(method)
    def locked(self: Any, *args: Any, **kwargs: Any) -> Any:
        with self.run_dir.lock():
            return method(self, *args, **kwargs)

    return locked


class RunDirectory:
    """
    One fictitious-play run's folder: where each of its files lives, and the reads and atomic writes of its records.

    One process at a time writes a run folder: it holds :meth:`lock` while it writes. Readers take no lock: they read
    the history and the pools' manifests, which are replaced atomically, and never ``staging/``.

    :param path: the folder (created by :meth:`create`, not by the constructor: a reader must not make folders)
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock: filelock.BaseFileLock | None = None

    def __repr__(self) -> str:
        return f"RunDirectory({str(self.path)!r})"

    def __fspath__(self) -> str:
        return str(self.path)

    def create(self) -> "RunDirectory":
        """
        Make the folder and its staging folder (for a run that writes), and remove the temporary files that writes
        interrupted by a crash left in the run's own folders (:meth:`remove_temporaries`); once the folder is known
        to be a new, empty or run folder (:meth:`refuse_foreign`) without links (:meth:`refuse_links`).

        :raises ForeignFolderError: for a folder that is none of those, before anything in it is made or removed
        :raises RunFolderLinkError: for a folder that holds links, before anything in it is made or removed
        """
        self.refuse_foreign()
        self.refuse_links()
        self.staging.mkdir(parents=True, exist_ok=True)
        self.remove_temporaries()
        return self

    def refuse_foreign(self) -> None:
        """
        Refuse a folder that a run must not write: one that exists and is not a folder, or whose entries are not all
        what a run folder holds (:data:`RUN_ENTRIES` and their temporaries, as a new run or one killed at its first
        start leaves them) unless it holds the ``run.json`` of a run (a JSON object with a fingerprint), beside
        which other files may lie. A new or empty folder passes. It reads, and writes nothing: whatever is not a run
        folder is left as it was.

        :raises ForeignFolderError: naming the folder and the entries that are not a run folder's (the first few)
        :raises RunFolderLinkError: if the folder is a symbolic link
        """
        if self.path.is_symlink():
            self.refuse_links()
        try:
            entries = sorted(os.listdir(self.path))
        except FileNotFoundError:
            return
        except NotADirectoryError:
            raise ForeignFolderError(
                f"{self.path} is a file, not a folder: a run writes its files in a folder of its own. Choose another."
            ) from None
        foreign = [name for name in entries if name not in RUN_ENTRIES and not is_temporary(name, _OWN_FILES[()])]
        if not foreign or self._holds_run_file():
            return
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ForeignFolderError(
            f"{self.path} is not a run folder: it holds {shown}, and no {RUN_FILE} of a run. A run starts only in a "
            "new or empty folder, or resumes in its own; nothing was written or removed there. Choose another folder."
        )

    def _holds_run_file(self) -> bool:
        """Whether ``run.json`` is a plain file that holds a run's settings (a JSON object with a fingerprint)."""
        with contextlib.suppress(OSError, ValueError):
            if stat.S_ISREG(os.lstat(self.run_file).st_mode):  # a link is no run's file
                settings = read_json(self.run_file)
                return isinstance(settings, dict) and isinstance(settings.get("fingerprint"), dict)
        return False

    def remove_temporaries(self) -> list[Path]:
        """
        Remove the temporary files that writes interrupted by a crash left in the run's own folders: the folder
        itself, ``staging/``, and each subfolder of ``pools/``, ``learners/``, ``distilled/`` and ``scores/``, and
        only the temporaries of the files the package writes there (:func:`~sb3_difffp.common.io.
        remove_temporaries`). Every folder is opened from the one above it without following a link, so a link put
        in place of a folder is never followed. Call it only with the lock held.

        :return: the files removed
        :raises RunFolderLinkError: if one of those folders has become a link
        """
        removed: list[Path] = []
        for parts, names in _OWN_FILES.items():
            each = parts[-1:] == ("*",)
            parent = parts[:-1] if each else parts
            with self._opened(*parent) as fd:
                if fd is None:
                    continue
                for folder in _subfolders(fd) if each else ["."]:
                    found = remove_temporaries(folder, names, dir_fd=fd)
                    removed += [self.path.joinpath(*parent, folder, name) for name in found]
        return sorted(removed)

    def remove_staged(self, iteration: int) -> list[Path]:
        """
        Remove the staged files of iteration ``iteration`` (0-based; see :meth:`staged_files`), through ``staging/``
        opened without following a link: a link put in its place since the folder was opened is refused, not
        followed, and a link among the staged files is removed itself, never what it points to.

        :return: the files removed
        :raises RunFolderLinkError: if the run folder or ``staging/`` has become a link
        """
        prefix = f"iteration_{iteration + 1:04d}_"
        removed = []
        with self._opened(self.staging.name) as fd:
            if fd is None:
                return []
            with os.scandir(fd) as entries:
                names = sorted(entry.name for entry in entries if entry.name.startswith(prefix))
            for name in names:
                with contextlib.suppress(FileNotFoundError):
                    if not stat.S_ISDIR(os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode):
                        os.unlink(name, dir_fd=fd)
                        removed.append(self.staging / name)
        return removed

    @contextlib.contextmanager
    def _opened(self, *parts: str) -> Iterator[int | None]:
        """
        A descriptor of the folder ``parts`` of the run folder (None if it is missing), each folder opened from the one
        above it without following a link: what is done through it stays inside the run folder.

        :raises RunFolderLinkError: if the run folder or one of ``parts`` is a link (or not a folder)
        """
        fd: int | None = None
        try:
            for depth, part in enumerate((str(self.path), *parts)):
                try:
                    opened = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
                except FileNotFoundError:
                    yield None
                    return
                except OSError as error:
                    if error.errno not in (errno.ELOOP, errno.ENOTDIR):
                        raise
                    where = self.path.joinpath(*parts[:depth])
                    raise RunFolderLinkError(
                        f"{where} is a symbolic link (or not a folder): a run folder is read and written only inside "
                        "itself. Replace the link by the folder it points to, or start the run in another folder."
                    ) from None
                if fd is not None:
                    os.close(fd)
                fd = opened
            yield fd
        finally:
            if fd is not None:
                os.close(fd)

    def refuse_links(self) -> None:
        """
        Refuse a run folder that holds a symbolic link (to a file or a folder), or is one: a run folder is read and
        written only inside itself, and a link (say ``staging/`` to another folder, in a folder shared as an archive)
        would have its writes, and the removal of its staged files, happen elsewhere. Links are not followed.

        :raises RunFolderLinkError: naming the links (the first few)
        """
        links = [self.path] if self.path.is_symlink() else []
        if not links and self.path.is_dir():
            for directory, folders, files in os.walk(self.path):
                links += [Path(directory) / name for name in (*folders, *files) if (Path(directory) / name).is_symlink()]
        if links:
            shown = ", ".join(str(link) for link in links[:3]) + (f" and {len(links) - 3} more" if len(links) > 3 else "")
            raise RunFolderLinkError(
                f"{self.path} holds symbolic links ({shown}): a run folder is read and written only inside itself. "
                "Replace each link by the file or folder it points to, or start the run in another folder."
            )

    @contextlib.contextmanager
    def lock(self) -> Iterator["RunDirectory"]:
        """
        Hold the folder's lock (``run.lock``, an OS-level lock that the system releases when its process ends, killed
        or not) for a write: a second writer is refused at once, with :class:`RunFolderInUseError`. The holder's pid,
        host and start time are written to ``run.lock.owner`` for that message, and removed on release. The lock is
        reentrant: a writer that holds it may take it again (the same :class:`RunDirectory` object).

        Makes the folder if needed, once it is known to be a new, empty or run folder (:meth:`refuse_foreign`).

        :raises ForeignFolderError: for a folder that is none of those, before anything in it is made
        :raises RunFolderInUseError: naming the folder and, where ``run.lock.owner`` says, the holder
        """
        if self._lock is None:
            self.refuse_foreign()
            self.path.mkdir(parents=True, exist_ok=True)
            self._lock = filelock.FileLock(self.lock_file, timeout=0)
        outer = not self._lock.is_locked
        try:
            self._lock.acquire(timeout=0)
        except filelock.Timeout:
            raise RunFolderInUseError(self._in_use_message()) from None
        try:
            if outer:
                owner = {
                    "pid": os.getpid(),
                    "host": socket.gethostname(),
                    "since": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
                }
                write_json_atomically(self.owner_file, owner)
            yield self
        finally:
            if outer:
                with contextlib.suppress(OSError):
                    self.owner_file.unlink()
            self._lock.release()

    def _in_use_message(self) -> str:
        holder = "another process"
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            owner = read_json(self.owner_file, dict)
            holder = f"process {int(owner['pid'])} on {owner['host']} (since {owner['since']})"
        return (
            f"{self.path} is in use: {holder} holds {self.lock_file} and writes the run there. Wait for it to end, "
            "or choose another folder (reading the run, as tournament and plot do, needs no lock)."
        )

    # -- paths ----------------------------------------------------------------------------------------------------

    @property
    def lock_file(self) -> Path:
        return self.path / LOCK_FILE

    @property
    def owner_file(self) -> Path:
        return self.path / OWNER_FILE

    @property
    def run_file(self) -> Path:
        return self.path / RUN_FILE

    @property
    def history_file(self) -> Path:
        return self.path / HISTORY_FILE

    @property
    def progress_file(self) -> Path:
        return self.path / PROGRESS_FILE

    @property
    def payoffs_file(self) -> Path:
        """The payoff table of every pair of members (:mod:`~sb3_difffp.fictitious_play.payoffs`)."""
        return self.path / PAYOFFS_FILE

    @property
    def staging(self) -> Path:
        return self.path / "staging"

    def pool(self, player: str) -> Path:
        """The folder of ``player``'s pool."""
        return self.path / "pools" / player

    def has_pool(self, player: str) -> bool:
        return (self.pool(player) / MANIFEST_FILE).exists()

    def has_pools(self) -> bool:
        """Whether a run has started here (the pools exist)."""
        return (self.path / "pools").is_dir()

    def staged(self, iteration: int, name: str, suffix: str) -> Path:
        """A file of iteration ``iteration`` (0-based) in progress: ``staging/iteration_<k+1>_<name><suffix>``."""
        return self.staging / f"iteration_{iteration + 1:04d}_{name}{suffix}"

    def staged_evaluation(self, iteration: int) -> Path:
        """The staged evaluation (Eq. 3 of the profile) of iteration ``iteration`` (0-based)."""
        return self.staged(iteration, "profile", ".json")

    def staged_files(self, iteration: int) -> list[Path]:
        """Every staged file of iteration ``iteration`` (0-based)."""
        return sorted(self.staging.glob(f"iteration_{iteration + 1:04d}_*"))

    def learner_state(self, player: str) -> Path:
        """
        The folder of the learner state of ``player``'s latest best response, with warm starts: ``state.safetensors``,
        ``state.json`` and ``state.record.json`` (:mod:`~sb3_difffp.store.learner_state`).
        """
        return self.path / "learners" / player

    def distilled(self, player: str) -> Path:
        """The folder of ``player``'s distilled average strategies, one per iteration (:mod:`~sb3_difffp.store.distilled`)."""
        return self.path / "distilled" / player

    @property
    def scores_root(self) -> Path:
        """The folder of the reference scorings, one subfolder each."""
        return self.path / "scores"

    def scores(self, name: str) -> Path:
        """The folder of one reference scoring."""
        return self.scores_root / name

    # -- records --------------------------------------------------------------------------------------------------

    def read_run(self) -> dict[str, Any] | None:
        """
        The settings in ``run.json``, or None before the run's first start.

        :raises DamagedFileError: naming the file if it is not a JSON object
        """
        return read_json(self.run_file, dict, "a JSON object (the run's settings)") if self.run_file.exists() else None

    def write_run(self, settings: dict[str, Any]) -> None:
        write_json_atomically(self.run_file, settings)

    def read_history(self) -> list[dict[str, Any]]:
        """
        The completed iterations' records (none before the first completes).

        :raises DamagedFileError: naming the file if it is not a JSON list of records
        """
        if not self.history_file.exists():
            return []
        history = read_json(self.history_file, list, "a JSON list of records, one per iteration")
        if not all(isinstance(record, dict) for record in history):
            raise DamagedFileError(f"{self.history_file} must hold a JSON list of records (objects), one per iteration.")
        return history

    def write_history(self, history: list[dict[str, Any]]) -> None:
        """``history.json`` and ``progress.csv`` (one column per key: iteration first, then the others by name)."""
        write_json_atomically(self.history_file, history)
        self.write_progress(history)

    def write_progress(self, history: list[dict[str, Any]], only_if_stale: bool = False) -> None:
        """
        ``progress.csv``, the history as a table; ``only_if_stale``: only if it does not hold it (a run killed between
        the two files of :meth:`write_history` left the table one record behind).
        """
        data = progress_table(history)
        if only_if_stale and (_holds(self.progress_file, data) if self.progress_file.is_file() else not history):
            return
        write_atomically(self.progress_file, data)


def _holds(path: Path, data: bytes) -> bool:
    """Whether ``path`` is a regular file that holds ``data`` (read only if it is no larger)."""
    with contextlib.suppress(OSError, DamagedFileError):
        return read_bounded(path, len(data), "the file") == data
    return False


def progress_table(history: list[dict[str, Any]]) -> bytes:
    """The bytes of ``progress.csv``: one column per key, iteration first, then the others by name."""
    keys = sorted({key for record in history for key in record}, key=lambda key: (key != "iteration", key))
    lines = [",".join(keys)]
    lines += [",".join(str(record.get(key, "")) for key in keys) for record in history]
    return ("\n".join(lines) + "\n").encode("utf-8")


class ExperimentDirectory:
    """
    An experiment's folder: ``config.yml`` and one :class:`RunDirectory` per seed, ``seed<k>/``.

    :param path: the folder
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"ExperimentDirectory({str(self.path)!r})"

    @property
    def config_file(self) -> Path:
        return self.path / CONFIG_FILE

    @contextlib.contextmanager
    def config_lock(self) -> Iterator["ExperimentDirectory"]:
        """
        Hold ``config.lock`` while ``config.yml`` is compared with a config and written: starts on one folder at the
        same time (the seeds split between processes, each of which then locks its own run folder) all see one config,
        and a start with another config is refused rather than racing the first one's write. Makes the folder, once
        each of its ``seed<k>`` entries is known to be an empty or run folder (:meth:`RunDirectory.refuse_foreign`):
        an experiment whose seed folder a run would refuse gets nothing written, ``config.yml`` included.

        :raises ForeignFolderError: for a ``seed<k>`` entry that is neither, before anything is written
        :raises RunFolderInUseError: if another process has held it for :data:`CONFIG_LOCK_TIMEOUT` seconds
        """
        if self.path.is_dir():
            for name in sorted(os.listdir(self.path)):
                if _SEED_FOLDER.fullmatch(name):
                    RunDirectory(self.path / name).refuse_foreign()
        self.path.mkdir(parents=True, exist_ok=True)
        lock = filelock.FileLock(self.path / CONFIG_LOCK_FILE, timeout=CONFIG_LOCK_TIMEOUT)
        try:
            lock.acquire()
        except filelock.Timeout:
            raise RunFolderInUseError(
                f"{self.path / CONFIG_LOCK_FILE} has been held by another process for {CONFIG_LOCK_TIMEOUT:g} s: "
                f"another start is writing {self.config_file}. Try again once it has started."
            ) from None
        try:
            yield self
        finally:
            lock.release()

    def run(self, seed: int) -> RunDirectory:
        """The run folder of ``seed``."""
        return RunDirectory(self.path / f"seed{seed}")

    def runs(self) -> list[RunDirectory]:
        """The run folders in which a run has started (their pools exist), in the order of their names."""
        return [RunDirectory(path) for path in sorted(self.path.glob("seed*")) if RunDirectory(path).has_pools()]

    @classmethod
    def of(cls, path: str | Path) -> tuple["ExperimentDirectory", list[RunDirectory]] | None:
        """
        The experiment folder ``path`` with its started runs, or the experiment above a run folder ``path`` with that
        run alone; None if ``path`` is neither.
        """
        path = Path(path)
        if (path / CONFIG_FILE).exists():
            experiment = cls(path)
            return experiment, experiment.runs()
        if (path.parent / CONFIG_FILE).exists() and RunDirectory(path).has_pools():
            return cls(path.parent), [RunDirectory(path)]
        return None
