"""
The safety of a run folder's writes and removals. A run writes only into a folder that is new, empty, or a run folder
(:func:`refuse_foreign`), checked before anything in it is made or removed, so a mistyped ``save_dir`` never has a run
write or clean up among someone else's files; it refuses a run folder that holds links (:func:`refuse_links`), whose
writes would happen elsewhere; and it removes only its own temporaries and staged files, and writes only into its own
folders, through folders opened without following links, so a link put in a folder's place later is refused, never
followed (:func:`~sb3_difffp.common.io.write_atomically` writes through :func:`opened_for_writing`).
"""

import contextlib
import errno
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path

from sb3_difffp.common.io import is_temporary, open_folders_with, read_json
from sb3_difffp.common.io import remove_temporaries as remove_temporaries_in
from sb3_difffp.store.layout import RUN_ENTRIES, RUN_FILE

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


class RunFolderLinkError(ValueError):
    """A run folder that holds a symbolic link: the message names the links."""


class ForeignFolderError(ValueError):
    """A folder that is neither new, nor empty, nor a run folder: a run writes nothing there (the message names it)."""


def refuse_foreign(path: Path) -> None:
    """
    Refuse a folder that a run must not write: one that exists and is not a folder, or whose entries are not all what a
    run folder holds (:data:`~sb3_difffp.store.layout.RUN_ENTRIES` and their temporaries, as a new run or one killed at
    its first start leaves them) unless it holds the ``run.json`` of a run (a JSON object with a fingerprint), beside
    which other files may lie. A new or empty folder passes. It reads, and writes nothing: whatever is not a run folder
    is left as it was.

    :raises ForeignFolderError: naming the folder and the entries that are not a run folder's (the first few)
    :raises RunFolderLinkError: if the folder is a symbolic link
    """
    if path.is_symlink():
        refuse_links(path)
    try:
        entries = sorted(os.listdir(path))
    except FileNotFoundError:
        return
    except NotADirectoryError:
        raise ForeignFolderError(
            f"{path} is a file, not a folder: a run writes its files in a folder of its own. Choose another."
        ) from None
    foreign = [name for name in entries if name not in RUN_ENTRIES and not is_temporary(name, _OWN_FILES[()])]
    if not foreign or _holds_run_file(path):
        return
    shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
    raise ForeignFolderError(
        f"{path} is not a run folder: it holds {shown}, and no {RUN_FILE} of a run. A run starts only in a "
        "new or empty folder, or resumes in its own; nothing was written or removed there. Choose another folder."
    )


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` holds the ``run.json`` of a run (a plain file, a JSON object with a fingerprint): reads only it."""
    return _holds_run_file(path)


def _holds_run_file(path: Path) -> bool:
    """Whether the ``run.json`` of the folder ``path`` is a plain file that holds a run's settings (with a fingerprint)."""
    run_file = path / RUN_FILE
    with contextlib.suppress(OSError, ValueError):
        if stat.S_ISREG(os.lstat(run_file).st_mode):  # a link is no run's file
            settings = read_json(run_file)
            return isinstance(settings, dict) and isinstance(settings.get("fingerprint"), dict)
    return False


def remove_temporaries(path: Path) -> list[Path]:
    """
    Remove the temporary files that writes interrupted by a crash left in the run folder ``path``'s own folders: the
    folder itself, ``staging/``, and each subfolder of ``pools/``, ``learners/``, ``distilled/`` and ``scores/``, and
    only the temporaries of the files the package writes there (:func:`~sb3_difffp.common.io.remove_temporaries`).
    Every folder is opened from the one above it without following a link, so a link put in place of a folder is never
    followed. Call it only with the lock held.

    :return: the files removed
    :raises RunFolderLinkError: if one of those folders has become a link
    """
    removed: list[Path] = []
    for parts, names in _OWN_FILES.items():
        each = parts[-1:] == ("*",)
        parent = parts[:-1] if each else parts
        with _opened(path, *parent) as fd:
            if fd is None:
                continue
            for folder in _subfolders(fd) if each else ["."]:
                found = remove_temporaries_in(folder, names, dir_fd=fd)
                removed += [path.joinpath(*parent, folder, name) for name in found]
    return sorted(removed)


def remove_staged(path: Path, iteration: int) -> list[Path]:
    """
    Remove the staged files of iteration ``iteration`` (0-based) of the run folder ``path``, through ``staging/``
    opened without following a link: a link put in its place since the folder was opened is refused, not followed,
    and a link among the staged files is removed itself, never what it points to.

    :return: the files removed
    :raises RunFolderLinkError: if the run folder or ``staging/`` has become a link
    """
    prefix = f"iteration_{iteration + 1:04d}_"
    removed = []
    with _opened(path, "staging") as fd:
        if fd is None:
            return []
        with os.scandir(fd) as entries:
            names = sorted(entry.name for entry in entries if entry.name.startswith(prefix))
        for name in names:
            with contextlib.suppress(FileNotFoundError):
                if not stat.S_ISDIR(os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode):
                    os.unlink(name, dir_fd=fd)
                    removed.append(path / "staging" / name)
    return removed


def _run_folder_of(folder: Path) -> tuple[Path, tuple[str, ...]] | None:
    """
    The run folder that ``folder`` is one of the own folders of (``staging/``, ``pools/<player>/``, ...: the keys of
    :data:`_OWN_FILES`), and the names that lead from it to ``folder``; None for any other folder. Told by the names of
    the path as it is written (a link among them is not followed to find the run folder), and by the ``run.json`` that
    the run folder holds as a plain file (a folder named ``staging`` elsewhere is not a run's).
    """
    for pattern in _OWN_FILES:
        names = folder.parts[len(folder.parts) - len(pattern) :] if pattern else ()
        if not pattern or len(names) != len(pattern) or ".." in names:
            continue
        if all(wanted in ("*", name) for wanted, name in zip(pattern, names, strict=True)):
            root = Path(*folder.parts[: len(folder.parts) - len(pattern)])
            with contextlib.suppress(OSError, ValueError):
                if stat.S_ISREG(os.lstat(root / RUN_FILE).st_mode):
                    return root, names
    return None


def opened_for_writing(folder: Path, target: Path) -> contextlib.AbstractContextManager[int | None]:
    """
    For :func:`~sb3_difffp.common.io.write_atomically` and :func:`~sb3_difffp.common.io.make_folders`: a descriptor of
    ``folder``, if it is one of a run folder's own folders (:func:`_run_folder_of`), each folder opened from the run
    folder without following a link and made if it is missing, so that writing ``target`` through it stays inside the
    run folder; None for another folder (written by its path).

    :raises RunFolderLinkError: naming the link and ``target``, if the run folder or a folder on the way is a link
    """
    found = _run_folder_of(folder)
    if found is None:
        return contextlib.nullcontext(None)
    return _opened(found[0], *found[1], target=target)


@contextlib.contextmanager
def _opened(path: Path, *parts: str, target: Path | None = None) -> Iterator[int | None]:
    """
    A descriptor of the folder ``parts`` of the run folder ``path`` (None if it is missing), each folder opened from the
    one above it without following a link: what is done through it stays inside the run folder.

    :param target: for a write, the file (or folder) it makes: the folders ``parts`` are made where missing, and a
        refusal names it as not written
    :raises RunFolderLinkError: if the run folder or one of ``parts`` is a link (or not a folder)
    """
    fd: int | None = None
    try:
        for depth, part in enumerate((str(path), *parts)):
            try:
                if target is not None and depth:
                    with contextlib.suppress(FileExistsError):  # made here, or already there (then checked by the open)
                        os.mkdir(part, dir_fd=fd)
                opened = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
            except FileNotFoundError:
                if target is not None:  # the run folder itself is gone: nothing is made in its place
                    raise
                yield None
                return
            except OSError as error:
                if error.errno not in (errno.ELOOP, errno.ENOTDIR):
                    raise
                where = path.joinpath(*parts[:depth])
                undone = "" if target is None else f", and nothing was written to {target}"
                raise RunFolderLinkError(
                    f"{where} is a symbolic link (or not a folder): a run folder is read and written only inside "
                    f"itself{undone}. Replace the link by the folder it points to, or start the run in another folder."
                ) from None
            if fd is not None:
                os.close(fd)
            fd = opened
        yield fd
    finally:
        if fd is not None:
            os.close(fd)


# Every write of the package into a run's own folders goes through them (whichever process writes: the hook is set
# wherever the run folder's modules are imported).
open_folders_with(opened_for_writing)


def _subfolders(fd: int) -> list[str]:
    """The names of the folders in the open folder ``fd``, links left out."""
    with os.scandir(fd) as entries:
        return sorted(entry.name for entry in entries if entry.is_dir(follow_symlinks=False))


def refuse_links(path: Path) -> None:
    """
    Refuse a run folder that holds a symbolic link (to a file or a folder), or is one: a run folder is read and written
    only inside itself, and a link (say ``staging/`` to another folder, in a folder shared as an archive) would have its
    writes, and the removal of its staged files, happen elsewhere. Links are not followed.

    :raises RunFolderLinkError: naming the links (the first few)
    """
    links = [path] if path.is_symlink() else []
    if not links and path.is_dir():
        for directory, folders, files in os.walk(path):
            links += [Path(directory) / name for name in (*folders, *files) if (Path(directory) / name).is_symlink()]
    if links:
        shown = ", ".join(str(link) for link in links[:3]) + (f" and {len(links) - 3} more" if len(links) > 3 else "")
        raise RunFolderLinkError(
            f"{path} holds symbolic links ({shown}): a run folder is read and written only inside itself. "
            "Replace each link by the file or folder it points to, or start the run in another folder."
        )
