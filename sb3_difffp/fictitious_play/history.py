"""A run's history as tensorboard scalars (``history.json`` and ``progress.csv`` are written by the run folder).

A record holds the iteration, its best responses' budget, Eq. 3 of the profile the best responses were trained
against (:meth:`~sb3_difffp.fictitious_play.exploitability.Exploitability.record`, and ``reference/...`` for a
reference learner), the exact NashConv on games that compute one, and the iteration's seconds.
"""

from typing import Any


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
