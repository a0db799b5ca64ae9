"""
The names of the files and folders of a run folder and of an experiment folder, which
:mod:`~sb3_difffp.store.run_directory` lays out and :mod:`~sb3_difffp.store.folder_guard` checks, and the paths
found from a pool's or a scoring's folder alone (its run's payoff table, a scoring's results).
"""

from pathlib import Path

RUN_FILE = "run.json"
RUN_FORMAT = 3
"""The version of a run folder's layout, which ``run.json`` records under ``"format"``: a folder of another is refused.
3: the game (its factory and keyword arguments) is part of the run's identity."""
LOCK_FILE = "run.lock"
OWNER_FILE = "run.lock.owner"
HISTORY_FILE = "history.json"
PROGRESS_FILE = "progress.csv"
CONFIG_FILE = "config.yml"
CONFIG_LOCK_FILE = "config.lock"
MANIFEST_FILE = "manifest.json"
PAYOFFS_FILE = "payoffs.json"
RECORD_SUFFIX = ".record.json"
"""The suffix of a staged best response's record of its files and digests, beside them in ``staging/``."""
RUN_ENTRIES = frozenset(
    {RUN_FILE, LOCK_FILE, OWNER_FILE, HISTORY_FILE, PROGRESS_FILE, PAYOFFS_FILE}
    | {"pools", "learners", "distilled", "staging", "scores"}
)
"""What a run folder holds at its top (besides the temporaries of its files): what a new run may find there."""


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
