"""
How the commands of ``sb3-difffp`` show that they are progressing: a progress bar on a terminal, and where stderr is
a file or a pipe (whose copy of a bar would be one line of every redraw) lines of training progress and a heartbeat,
on which :class:`~sb3_difffp.fictitious_play.progress.BestResponseSteps` counts the training steps of a command's best
responses.
"""

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

# The heartbeat is the Python API's too (FictitiousPlay(verbose=1)): it lives in common and the commands use it.
from sb3_difffp.common.progress import HEARTBEAT_SECONDS as HEARTBEAT_SECONDS
from sb3_difffp.common.progress import Heartbeat as Heartbeat
from sb3_difffp.common.progress import time_left
from sb3_difffp.fictitious_play.progress import BestResponseSteps as BestResponseSteps

# `sb3-difffp train` without rich: a line this often.
PROGRESS_SECONDS = 5.0


class ProgressLines(BaseCallback):
    """
    A line on stdout every ``interval`` seconds of training (steps done, the fraction, steps per second and the time
    left at that pace), the progress of ``sb3-difffp train`` where SB3's progress bar is not available (it needs tqdm
    and rich) or would not be seen as one (:func:`bar_shows`).
    """

    def __init__(self, total_timesteps: int, interval: float | None = None, file: Any = None):
        super().__init__()
        self.total_timesteps = total_timesteps
        self.interval = PROGRESS_SECONDS if interval is None else interval
        self.file = file
        self._start = self._last = 0.0

    def _on_training_start(self) -> None:
        self._start = self._last = time.perf_counter()

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if now - self._last >= self.interval:
            self._last = now
            print(self.line(self.model.num_timesteps, now - self._start), file=self.file or sys.stdout, flush=True)
        return True

    def line(self, steps: int, seconds: float) -> str:
        """``"1200/3000 steps, 40 %, 120 steps/s, about 15 s left"``: ``steps`` done in ``seconds``."""
        total, rate = self.total_timesteps, steps / seconds if seconds > 0 else 0.0
        left = f", {time_left(1 / rate, max(total - steps, 0), 0.0)}" if rate > 0 and steps < total else ""
        return f"{steps}/{total} steps, {100 * steps / total:.0f} %, {rate:.0f} steps/s{left}"


@contextmanager
def step_progress(label: str, total: int, progress_bar: bool = True) -> Iterator[BestResponseSteps]:
    """
    The progress of a command that trains best responses of ``total`` steps in all, as the callback to give their
    training (:class:`BestResponseSteps`): on a terminal a bar of the steps, elsewhere (:func:`bar_shows`) or without
    ``progress_bar`` the heartbeat's lines on stderr, each with the fraction done and the time left.
    """
    bar = None
    if progress_bar and bar_shows():
        from tqdm.auto import tqdm

        bar = tqdm(total=total, desc=label, unit="step", file=sys.stderr)
    try:
        steps = BestResponseSteps(Heartbeat(label, bar=bar), total)  # counted from the first line on
        with steps.heartbeat:
            yield steps
    finally:
        if bar is not None:
            bar.close()


def bar_shows(stream: Any = None) -> bool:
    """
    Whether a progress bar on ``stream`` (default: stderr, where bars go) is seen as one: on a terminal. Into a file
    or a pipe every redraw is kept, one line of them all, so the commands write plain lines there instead.
    """
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def progress_bar_available() -> bool:
    """Whether SB3's ``progress_bar=True`` works here: it needs tqdm and rich."""
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True
