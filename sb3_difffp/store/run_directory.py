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

An experiment folder (:class:`~sb3_difffp.store.experiment_directory.ExperimentDirectory`, the ``--out`` of
``sb3-difffp fp``) holds ``config.yml`` and one run folder per seed, ``seed<k>/``.

A run writes only into a folder that is new, empty, or a run folder, checked before anything in it is made or removed,
and removes only its own files, through folders opened without following links (:mod:`~sb3_difffp.store.folder_guard`).
"""

import contextlib
import datetime
import functools
import os
import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import filelock

from sb3_difffp.common.io import (
    DamagedFileError,
    make_folders,
    quote,
    read_bounded,
    read_json,
    write_atomically,
    write_json_atomically,
)
from sb3_difffp.store import folder_guard
from sb3_difffp.store.folder_guard import ForeignFolderError as ForeignFolderError
from sb3_difffp.store.folder_guard import RunFolderLinkError as RunFolderLinkError
from sb3_difffp.store.layout import (
    HISTORY_FILE,
    LOCK_FILE,
    MANIFEST_FILE,
    OWNER_FILE,
    PAYOFFS_FILE,
    PROGRESS_FILE,
    RUN_FILE,
    RUN_FORMAT,
)


class RunFolderInUseError(RuntimeError):
    """Another process holds the lock of a run folder (it writes there): the message names the folder and the holder."""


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
        make_folders(self.staging)
        self.remove_temporaries()
        return self

    def refuse_foreign(self) -> None:
        """Refuse a folder that a run must not write (:func:`~sb3_difffp.store.folder_guard.refuse_foreign`)."""
        folder_guard.refuse_foreign(self.path)

    def remove_temporaries(self) -> list[Path]:
        """Remove the temporaries in the run's own folders (:func:`~sb3_difffp.store.folder_guard.remove_temporaries`)."""
        return folder_guard.remove_temporaries(self.path)

    def remove_staged(self, iteration: int) -> list[Path]:
        """Remove the staged files of iteration ``iteration`` (:func:`~sb3_difffp.store.folder_guard.remove_staged`)."""
        return folder_guard.remove_staged(self.path, iteration)

    def refuse_links(self) -> None:
        """Refuse a run folder that holds a symbolic link, or is one (:func:`~sb3_difffp.store.folder_guard.refuse_links`)."""
        folder_guard.refuse_links(self.path)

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
        if not self.run_file.exists():
            return None
        settings = read_json(self.run_file, dict, "a JSON object (the run's settings)")
        if settings.get("format") != RUN_FORMAT:
            # No reader of older layouts: a folder of another version is refused before anything else is read of it.
            raise DamagedFileError(
                f"{self.run_file} is a run folder of format {quote(settings.get('format', 1))}, and this version of "
                f"sb3-difffp reads format {RUN_FORMAT}: open it with the sb3-difffp version that made it, or run it "
                "again in another folder."
            )
        return settings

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
