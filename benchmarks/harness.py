"""
The steps that the benchmark scripts share: the command line (the description, ``--seeds``, ``--workers``), one
torch thread per process, the record of the machine, the commit and the settings, results written whole, the checks
that let a stopped study resume (skip the jobs whose result is there; ``training_state`` beside it continues a job to
the bit from its last checkpoint), a pool of worker processes, and the summaries' tables.

The scripts run as ``python benchmarks/<script>.py``: their folder is first on ``sys.path``, so ``import harness``
finds this module, and a spawned worker, which is given the parent's ``sys.path``, finds it the same way. Nothing
here imports torch or the package when it is imported: ``--help`` stays quick, and workers import what they need.
"""

import argparse
import contextlib
import hashlib
import json
import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from datetime import date, datetime
from pathlib import Path
from typing import Any, NamedTuple

REPOSITORY = Path(__file__).resolve().parent.parent
LOGS = Path(__file__).parent / "logs"
"""Where the scripts write by default: ignored by git (the small summaries worth keeping go to ``results/``)."""

VERSIONS = ("sb3-difffp", "torch", "numpy", "gymnasium", "stable_baselines3")
"""The distributions whose versions :func:`machine` records."""


# -- the command line ------------------------------------------------------------------------------------------------


def parser(doc: str | None) -> argparse.ArgumentParser:
    """A script's parser: its docstring as the description, laid out as written (the usage lines stay lines)."""
    return argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)


def seeds_argument(
    parser: argparse.ArgumentParser, default: Sequence[int] | None = (0, 1, 2), nargs: str = "*", help: str | None = None
) -> None:
    """``--seeds K [K ...]``: whole numbers, the list of ``default`` when not given (None: the script chooses)."""
    parser.add_argument("--seeds", nargs=nargs, type=int, default=None if default is None else list(default), help=help)


def workers_argument(parser: argparse.ArgumentParser, default: int = 2) -> None:
    """``--workers N``: the processes of :func:`run_jobs`."""
    parser.add_argument("--workers", type=int, default=default)


# -- the process and the machine -------------------------------------------------------------------------------------


def one_thread(threads: int = 1) -> None:
    """
    Pin torch to ``threads`` CPU threads in this process (one by default). A reduction split over another number of
    threads rounds differently, so a seed repeats to the bit only with the same count; and torch's default of a
    thread per core makes these small networks slower on a shared machine, and worker processes fight over the cores.
    """
    import torch

    torch.set_num_threads(threads)


def today() -> str:
    """The date, ``YYYY-MM-DD``, as the records give it."""
    return date.today().isoformat()


def cpu_model() -> str:
    """The CPU's model name (Linux's ``/proc/cpuinfo``); elsewhere what ``platform`` knows of it."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def versions(names: Iterable[str] = VERSIONS) -> dict[str, str]:
    """Python's version and each distribution's, ``"absent"`` for one not installed (read without importing it)."""
    from importlib.metadata import PackageNotFoundError, version

    found = {"python": platform.python_version()}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "absent"
    return found


def checkout_commit(paths: Sequence[str] = ("sb3_difffp", "benchmarks/configs.py")) -> str:
    """
    The commit of the checkout that holds these scripts, with ``+dirty`` when ``paths`` (the package and the
    benchmarks' configurations, by default) differ from it; ``unknown`` outside a git checkout.
    """

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPOSITORY, capture_output=True, text=True, check=False).stdout.strip()

    commit = git("rev-parse", "--short=12", "HEAD") or "unknown"
    return commit + ("+dirty" if git("status", "--porcelain", "--", *paths) else "")


def checkout_warnings(commit: str, command: str, package: Path | None = None) -> list[str]:
    """
    Why the jobs of a study would train code other than ``commit`` (its :func:`checkout_commit`), none if they would
    not: a ``+dirty`` checkout (each job of :func:`run_jobs` imports the working tree when it starts, edits made while
    the study runs included), or the package's folder ``package`` (by default where an import finds it) outside this
    checkout. ``command`` is the study's, for the advice.
    """
    if package is None:
        import importlib.util

        spec = importlib.util.find_spec("sb3_difffp")  # where the jobs' import finds the package, without importing it
        package = Path(spec.origin).parent if spec is not None and spec.origin else REPOSITORY / "sb3_difffp"
    warnings = []
    if commit.endswith("+dirty"):
        warnings.append(
            f"this checkout's package or benchmarks/configs.py differ from its commit ({commit}), and each job (a spawned "
            "process, one job each) imports the working tree as it is when the job starts. Run from a worktree pinned to "
            'the commit: git worktree add --detach ../suite HEAD; ln -s "$PWD/benchmarks/logs" ../suite/benchmarks/logs; '
            f"cd ../suite && PYTHONPATH=$PWD python {command}"
        )
    if Path(package).resolve().parent != REPOSITORY:
        warnings.append(
            f"the jobs would import sb3_difffp from {package}, not from the checkout whose commit they record "
            f"({REPOSITORY}): set PYTHONPATH={REPOSITORY}"
        )
    return warnings


def settings_hash(settings: dict[str, Any]) -> str:
    """The first 12 hex digits of the SHA-256 of ``settings`` as JSON with sorted keys: a record's name for its settings."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]


def now() -> str:
    """The local time to the second, ``YYYY-MM-DD HH:MM:SS``, as a record's ``"finished"`` gives it."""
    return datetime.now().strftime("%Y-%m-%d %H:%M:%S")


def machine() -> dict[str, Any]:
    """
    Where and when a timing was made: the time, the cores, the CPU, the load (a timing on a shared machine is read
    beside it), torch's threads (where torch is imported) and the versions of :func:`versions`.
    """
    record: dict[str, Any] = {
        "date": datetime.now().isoformat(timespec="seconds"),
        "cores": os.cpu_count(),
        "cpu": cpu_model(),
        "processor": platform.processor(),
        "architecture": platform.machine(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        **versions(),
    }
    if "torch" in sys.modules:  # importing torch only to count its threads would slow every --help
        record["torch_threads"] = sys.modules["torch"].get_num_threads()
    return record


# -- results written whole, and read back to resume -----------------------------------------------------------------


def write_record(path: str | Path, record: Any, indent: int | None = 2, newline: bool = False) -> Path:
    """
    ``record`` as JSON in ``path`` through :func:`write_atomically`, so that a killed job leaves the previous record or
    the new one, never half of one. ``indent`` and ``newline`` (a final line break) keep each script's files as they were.
    """
    return write_atomically(path, (json.dumps(record, indent=indent) + ("\n" if newline else "")).encode())


def write_atomically(path: str | Path, data: bytes) -> Path:
    """
    ``data`` in ``path`` (its folder made): written to a temporary file beside it, flushed to disk and renamed onto it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # sb3_difffp.common.io.write_atomically's steps, its temporaries' names, without importing the package: that takes
    # seconds, and some scripts need numpy alone.
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as file:
            os.fchmod(file.fileno(), 0o644)  # mkstemp's 0600 would hide the results from the machine's other users
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    return path


def append_line(path: str | Path, row: dict[str, Any]) -> None:
    """
    ``row`` as one JSON line at the end of ``path`` (its folder made), flushed to disk before returning: a killed
    study loses at most the row it was writing, and :func:`read_lines` reads the others.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        handle.write(json.dumps(row) + "\n")
        handle.flush()
        os.fsync(handle.fileno())


def read_lines(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a JSON-lines file of :func:`append_line` (blank lines skipped); none for a missing file."""
    path = Path(path)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def read_record(path: str | Path, what: str = "a job record") -> dict[str, Any] | None:
    """
    The JSON object that a job wrote in ``path``, or None before it wrote one: read through the package's bounded
    reader (imported here, not with this module), which refuses in one line naming the file one too large, too deep or
    not an object (``what`` says what it should have held).
    """
    path = Path(path)
    if not path.exists():
        return None
    from sb3_difffp.common.io import read_json

    return read_json(path, dict, what)


def done(path: str | Path, key: str | None = None) -> bool:
    """
    Whether the job whose result is ``path`` need not run again: the file exists and, given ``key``, its JSON record
    (:func:`read_record`) holds that key (a job that rewrites its record at every checkpoint adds ``"finished"`` at
    the end only).
    """
    path = Path(path)
    if not path.is_file():
        return False
    return key is None or key in (read_record(path) or {})


def job_path(out: str | Path, name: str, seed: int) -> Path:
    """``<out>/<name>__seed<seed>.json``, the name's spaces as ``_``, its ``=`` dropped and its ``/`` as ``-``."""
    return Path(out) / f"{name.replace(' ', '_').replace('=', '').replace('/', '-')}__seed{seed}.json"


def key_of(row: dict[str, Any], fields: Sequence[str]) -> tuple:
    """The values of ``fields`` in ``row``, lists as tuples (JSON gives lists back): a key for :func:`done_keys`."""
    return tuple(tuple(row[field]) if isinstance(row[field], list) else row[field] for field in fields)


def done_keys(rows: Iterable[dict[str, Any]], fields: Sequence[str]) -> set[tuple]:
    """The keys (:func:`key_of`) of the rows already written: the jobs a resumed study skips."""
    return {key_of(row, fields) for row in rows}


def seed_histories(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """Each ``seed*`` folder's ``history.json`` of a fictitious-play run folder, by the seed folder's name."""
    return {
        seed_dir.name: json.loads((seed_dir / "history.json").read_text())
        for seed_dir in sorted(folder.glob("seed*"))
        if (seed_dir / "history.json").is_file()
    }


# -- worker processes -----------------------------------------------------------------------------------------------


class JobFailed(NamedTuple):
    """A job of :func:`run_jobs` that raised, with its traceback (``keep_going``)."""

    job: tuple
    traceback: str


def _call(task: tuple[Callable[..., Any], tuple, bool]) -> Any:
    function, job, keep_going = task
    try:
        return function(*job)
    except Exception:
        if not keep_going:
            raise
        return JobFailed(job, traceback.format_exc())


def run_jobs(function: Callable[..., Any], jobs: Iterable[tuple], workers: int, keep_going: bool = False) -> Iterator[Any]:
    """
    ``function(*job)`` for every job in a pool of ``workers`` processes, started in order, each result as it finishes.

    The processes are spawned (a fork would copy torch's threads and the parent's generators) and each runs one job
    (a job starts from a fresh process, as a resumed one would). ``function`` must be a module-level function of
    the script. While the pool runs, a SIGTERM (kill, a session's end) leaves through the pool's ``with`` block,
    which terminates the workers: the default handler would end this process alone and leave them training on. A job
    that raises ends the pool, or with ``keep_going`` has its traceback printed while the others run on, and a
    ``RuntimeError`` naming the failed jobs ends the iteration (a study left overnight loses one job, not the rest).
    """
    previous, failed = None, []
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    try:
        with multiprocessing.get_context("spawn").Pool(workers, maxtasksperchild=1) as pool:
            for result in pool.imap_unordered(_call, [(function, tuple(job), keep_going) for job in jobs]):
                if isinstance(result, JobFailed):
                    print(f"job {result.job} failed:\n{result.traceback}", file=sys.stderr, flush=True)
                    failed.append(result.job)
                else:
                    yield result
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if failed:
        raise RuntimeError(f"{len(failed)} jobs failed (their tracebacks above): {failed}")


# -- summaries -------------------------------------------------------------------------------------------------------


def markdown_row(cells: Iterable[object]) -> str:
    """``| a | b |``."""
    return "| " + " | ".join(str(cell) for cell in cells) + " |"


def markdown_rule(columns: int) -> str:
    """``|---|---|``: the line under a header of ``columns`` cells."""
    return "|" + "---|" * columns


def print_table(header: Sequence[object], rows: Iterable[Iterable[object]]) -> None:
    """A markdown table: the header, its rule, a line per row."""
    print(markdown_row(header))
    print(markdown_rule(len(header)))
    for row in rows:
        print(markdown_row(row))


def mean_and_se(values: Any, axis: int = 0) -> tuple[Any, Any]:
    """The mean over seeds (``axis``) and its standard error, zero for a single seed (which draws no error bar)."""
    import numpy as np

    values = np.asarray(values, dtype=float)
    mean = values.mean(axis=axis)
    if values.shape[axis] < 2:
        return mean, np.zeros_like(mean)
    return mean, values.std(axis=axis, ddof=1) / np.sqrt(values.shape[axis])
