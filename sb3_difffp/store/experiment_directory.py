"""
An experiment's folder (the ``--out`` of ``sb3-difffp fp``): ``config.yml`` (the config it was started with) and one
run folder per seed, ``seed<k>/`` (:class:`~sb3_difffp.store.run_directory.RunDirectory`); ``config.lock`` is held
while ``config.yml`` is compared and written. Like a run, an experiment writes only into a folder that is new, empty
or its own.
"""

import contextlib
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path

import filelock

from sb3_difffp.common.io import is_temporary
from sb3_difffp.store import folder_guard
from sb3_difffp.store.folder_guard import ForeignFolderError
from sb3_difffp.store.layout import CONFIG_FILE, CONFIG_LOCK_FILE
from sb3_difffp.store.run_directory import RunDirectory, RunFolderInUseError

CONFIG_LOCK_TIMEOUT = 30.0
"""Seconds a start waits for another start's comparison and write of ``config.yml`` (which take milliseconds)."""
_SEED_FOLDER = re.compile(r"seed\d+")
_CONFIG_NAME = re.compile(re.escape(CONFIG_FILE))


def _is_plain_file(path: Path) -> bool:
    """Whether ``path`` is a regular file, not followed if it is a link."""
    with contextlib.suppress(OSError):
        return stat.S_ISREG(os.lstat(path).st_mode)
    return False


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

        :raises ForeignFolderError: for a folder that is not an experiment's (:meth:`refuse_foreign`), or a ``seed<k>``
            entry that is neither, before anything is written
        :raises RunFolderInUseError: if another process has held it for :data:`CONFIG_LOCK_TIMEOUT` seconds
        """
        self.refuse_foreign()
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

    def refuse_foreign(self) -> None:
        """
        Refuse a folder that an experiment must not write: one that exists and is not a folder; one whose ``seed<k>``
        entries are not all new, empty or run folders (:meth:`RunDirectory.refuse_foreign`); or one that holds entries
        other than an experiment's (``config.yml``, ``config.lock``, ``seed<k>`` and the temporaries of ``config.yml``)
        unless it holds a ``config.yml`` or the seed folder of a run, beside which other files may lie (the plots). A
        new or empty folder passes. It reads, and writes nothing: someone's own folder gets no ``config.yml`` and no
        lock.

        :raises ForeignFolderError: naming the folder and the entries that are not an experiment's (the first few)
        """
        try:
            entries = sorted(os.listdir(self.path))
        except FileNotFoundError:
            return
        except NotADirectoryError:
            raise ForeignFolderError(
                f"{self.path} is a file, not a folder: an experiment writes {CONFIG_FILE} and its seed folders in a "
                "folder of its own. Choose another results folder."
            ) from None
        seeds = [name for name in entries if _SEED_FOLDER.fullmatch(name)]
        for name in seeds:
            RunDirectory(self.path / name).refuse_foreign()
        own = {CONFIG_FILE, CONFIG_LOCK_FILE, *seeds}
        foreign = [name for name in entries if name not in own and not is_temporary(name, _CONFIG_NAME)]
        if not foreign or _is_plain_file(self.config_file) or any(folder_guard.is_run_folder(self.path / s) for s in seeds):
            return
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ForeignFolderError(
            f"{self.path} is not an experiment folder: it holds {shown}, and no {CONFIG_FILE} or seed folder of a run. "
            "An experiment starts only in a new or empty folder, or resumes in its own; nothing was written there. "
            "Choose another results folder."
        )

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
