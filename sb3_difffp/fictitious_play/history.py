"""A run's history as it is reported: tensorboard scalars, a progress bar, a line per iteration (``history.json``
and ``progress.csv`` are written by the run folder, :mod:`sb3_difffp.store`).

A record holds the iteration, its best responses' budget, Eq. 3 of the profile the best responses were trained
against (:meth:`~sb3_difffp.fictitious_play.exploitability.Exploitability.record`, and ``reference/...`` for a
reference learner), the exact NashConv on games that compute one, and the iteration's seconds.
"""

import sys
from types import TracebackType
from typing import Any

from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.fictitious_play.exploitability import NEGATIVE_OWN_EXPLOITABILITY_NOTE, negative_note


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


class IterationReport:
    """
    The iterations of :meth:`~sb3_difffp.fictitious_play.FictitiousPlay.learn` as they complete: a tqdm progress bar
    (``progress_bar``) and, with ``verbose``, one line each; meanwhile, what the run is doing (:meth:`at`) every
    :data:`~sb3_difffp.common.progress.HEARTBEAT_SECONDS`, as a line on stdout with ``verbose`` or in the bar's postfix
    (where it shows at once). A context manager: the bar is closed on exit.

    :param target: the iterations the call runs to
    :param done: the iterations complete when it starts
    """

    def __init__(self, target: int, done: int, progress_bar: bool, verbose: int):
        self.verbose = verbose
        self._explained = False
        self._bar: Any = None
        if progress_bar:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=target, initial=min(done, target), desc="fictitious play", unit="iteration")
        self.heartbeat = Heartbeat("fictitious play", enabled=bool(verbose) or progress_bar, file=sys.stdout, bar=self._bar)

    def at(self, stage: str) -> None:
        """What the run does from now on (``iteration 2 of 5, best response of player_1``)."""
        self.heartbeat.at(stage)

    def done(self, record: dict[str, Any]) -> None:
        """One iteration complete, with its record."""
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(exploitability=f"{record['exploitability']:.3g}")
        if self.verbose:
            exact = f", exact NashConv {record['nash_conv']:.4f}" if "nash_conv" in record else ""
            print(f"iteration {record['iteration']}: exploitability {record['exploitability']:.4f}{exact}")
            # once per call: the first negative value printed is explained, the next ones are not
            note = None if self._explained else negative_note(record["exploitability"], NEGATIVE_OWN_EXPLOITABILITY_NOTE)
            if note is not None:
                print(note)
                self._explained = True

    def __enter__(self) -> "IterationReport":
        self.heartbeat.__enter__()
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        self.heartbeat.__exit__(kind, error, trace)
        if self._bar is not None:
            self._bar.close()
