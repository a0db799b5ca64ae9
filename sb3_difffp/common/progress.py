"""
Saying that a long call is still at work: a line every few seconds, with what it is doing now, for the command line
and for the Python API alike (``FictitiousPlay(..., verbose=1)``, ``progress_bar=True``).
"""

import sys
import threading
import time
from typing import Any

HEARTBEAT_SECONDS = 10.0
"""How often a long call (fictitious play, a tournament, a scoring) says that it is still running."""


def elapsed(seconds: float) -> str:
    """``"1 min 20 s"``, or ``"20 s"`` under a minute."""
    minutes, rest = divmod(int(seconds), 60)
    return f"{minutes} min {rest} s" if minutes else f"{rest} s"


class Heartbeat:
    """
    While the block runs, a line every ``interval`` seconds (``fictitious play: iteration 2, best response of player_1,
    running for 1 min 20 s``): a call whose own lines come once per iteration or per finished run says meanwhile
    that it is alive, and what it is doing (:meth:`at`). Lines are written with tqdm's ``write``, which keeps a
    progress bar of this process intact; with ``bar`` (a tqdm bar) the stage and the time go into the bar's postfix
    instead, so that the bar moves within seconds of the start.

    :param label: what runs (``sb3-difffp fp``, ``fictitious play``)
    :param interval: seconds between lines (default: :data:`HEARTBEAT_SECONDS`)
    :param enabled: False: silent (``verbose=0``)
    :param file: where the lines go (default: stderr)
    :param bar: a tqdm progress bar to update in place of lines
    """

    def __init__(self, label: str, interval: float | None = None, enabled: bool = True, file: Any = None, bar: Any = None):
        self.label = label
        self.enabled = enabled
        self.interval = HEARTBEAT_SECONDS if interval is None else interval
        self.file = file
        self.bar = bar
        self.stage = ""
        self._start = time.perf_counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def at(self, stage: str) -> None:
        """What the call does from now on (``iteration 2, best response of player_1``); a bar shows it at once."""
        self.stage = stage
        if self.enabled and self.bar is not None:
            self.bar.set_postfix_str(stage)

    def line(self) -> str:
        """The line the heartbeat writes now."""
        stage = f"{self.stage}, " if self.stage else ""
        return f"{self.label}: {stage}running for {elapsed(time.perf_counter() - self._start)}"

    def _beat(self) -> None:
        from tqdm import tqdm

        while not self._stop.wait(self.interval):
            if self.bar is not None:
                self.bar.set_postfix_str(f"{self.stage}, {elapsed(time.perf_counter() - self._start)}".lstrip(", "))
            else:
                tqdm.write(self.line(), file=self.file or sys.stderr)

    def __enter__(self) -> "Heartbeat":
        self._start = time.perf_counter()
        if self.enabled:
            self._thread.start()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
