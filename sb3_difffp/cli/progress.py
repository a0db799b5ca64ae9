"""How the commands of ``sb3-difffp`` show that they are progressing: lines of training progress and a heartbeat."""

import sys
import threading
import time
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

# `sb3-difffp train` without rich: a line this often.
PROGRESS_SECONDS = 5.0


class ProgressLines(BaseCallback):
    """
    A line on stdout every ``interval`` seconds of training (steps done, steps per second), the progress of
    ``sb3-difffp train`` where SB3's progress bar is not available (it needs tqdm and rich).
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
            steps = self.model.num_timesteps
            print(
                f"{steps}/{self.total_timesteps} steps, {steps / (now - self._start):.0f} steps/s",
                file=self.file or sys.stdout,
                flush=True,
            )
        return True


# The long commands (fp, sweep, tournament, exploitability) say they are still running at least this often.
HEARTBEAT_SECONDS = 10.0


class Heartbeat:
    """
    While the block runs, a line on stderr every ``HEARTBEAT_SECONDS`` (``sb3-difffp fp: running for 1 min 20 s``):
    a command whose own lines come once per iteration or per finished run says meanwhile that it is alive. The line is
    written with tqdm's ``write``, which keeps a progress bar of this process intact.
    """

    def __init__(self, label: str, interval: float | None = None, enabled: bool = True):
        self.label = label
        self.enabled = enabled
        self.interval = HEARTBEAT_SECONDS if interval is None else interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def _beat(self) -> None:
        from tqdm import tqdm

        start = time.perf_counter()
        while not self._stop.wait(self.interval):
            minutes, seconds = divmod(int(time.perf_counter() - start), 60)
            elapsed = f"{minutes} min {seconds} s" if minutes else f"{seconds} s"
            tqdm.write(f"{self.label}: running for {elapsed}", file=sys.stderr)

    def __enter__(self) -> "Heartbeat":
        if self.enabled:
            self._thread.start()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()


def progress_bar_available() -> bool:
    """Whether SB3's ``progress_bar=True`` works here: it needs tqdm and rich."""
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True
