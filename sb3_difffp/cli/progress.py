"""How the commands of ``sb3-difffp`` show that they are progressing: lines of training progress and a heartbeat."""

import sys
import time
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

# The heartbeat is the Python API's too (FictitiousPlay(verbose=1)): it lives in common and the commands use it.
from sb3_difffp.common.progress import HEARTBEAT_SECONDS as HEARTBEAT_SECONDS
from sb3_difffp.common.progress import Heartbeat as Heartbeat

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


def progress_bar_available() -> bool:
    """Whether SB3's ``progress_bar=True`` works here: it needs tqdm and rich."""
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True
