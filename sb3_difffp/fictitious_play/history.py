"""A run's history: one record per fictitious-play iteration, in ``history.json``, ``progress.csv`` and tensorboard.

A record holds the iteration, its best responses' budget, Eq. 3 of the profile the best responses were trained
against (:meth:`~sb3_difffp.fictitious_play.exploitability.Exploitability.record`, and ``reference/...`` for a
reference learner), the exact NashConv on games that compute one, and the iteration's seconds.
"""

import json
from pathlib import Path
from typing import Any

from sb3_difffp.fictitious_play.manifest import write_atomically

HISTORY_FILE = "history.json"
PROGRESS_FILE = "progress.csv"


def write_json(path: Path, data: Any) -> None:
    """``data`` as indented JSON, written atomically."""
    write_atomically(path, json.dumps(data, indent=2).encode("utf-8"))


def read_history(save_dir: Path) -> list[dict[str, Any]]:
    """The records in ``save_dir``, oldest first (none for a new run)."""
    path = save_dir / HISTORY_FILE
    return json.loads(path.read_text()) if path.exists() else []


def write_history(save_dir: Path, history: list[dict[str, Any]]) -> None:
    """The records as ``history.json`` and as the table ``progress.csv`` (one column per key, ``iteration`` first)."""
    write_json(save_dir / HISTORY_FILE, history)
    keys = sorted({key for record in history for key in record}, key=lambda key: (key != "iteration", key))
    lines = [",".join(keys)]
    lines += [",".join(str(record.get(key, "")) for key in keys) for record in history]
    write_atomically(save_dir / PROGRESS_FILE, ("\n".join(lines) + "\n").encode("utf-8"))


class TensorboardHistory:
    """
    The records as tensorboard scalars ``fp/<key>``, at the iteration's step; nothing without a folder.

    :param folder: the tensorboard log folder, or None
    """

    def __init__(self, folder: Any = None):
        self.folder = folder
        self._logger: Any = None

    def write(self, record: dict[str, Any]) -> None:
        if self.folder is None:
            return
        if self._logger is None:
            from stable_baselines3.common.logger import configure

            self._logger = configure(str(self.folder), ["tensorboard"])
        for key, value in record.items():
            if key != "iteration" and isinstance(value, (int, float)):
                self._logger.record(f"fp/{key}", value)
        self._logger.dump(step=record["iteration"])
