"""
How far a call that trains best responses is, in game steps of their budgets: the count that
``FictitiousPlay.score(verbose=1)`` and ``sb3-difffp exploitability`` put on their heartbeat (and bar), with the fraction
done and the time left at the pace so far.
"""

import sys

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import unwrap_vec_wrapper

from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.fictitious_play.sharing import SharedPolicyVecEnv


class BestResponseSteps(BaseCallback):
    """
    The training steps of best responses trained one after another (one ``learn`` each, this callback given to
    every one), counted on ``heartbeat`` as ``done of total best-response steps``: its lines, or its bar, show the
    fraction done and the time left at the pace so far, moving at every step. A step is a step of the budget a best
    response is given (``br_timesteps``, ``--timesteps``), a game step: a team of K agents sharing one policy takes K
    transitions in each.

    :param heartbeat: where the count goes (its ``bar`` too, if it has one)
    :param total: the steps of all the best responses planned
    """

    UNIT = "best-response steps"

    def __init__(self, heartbeat: Heartbeat, total: int):
        super().__init__()
        self.heartbeat, self.total = heartbeat, int(total)
        self.done = 0  # the steps of the best responses finished (or settled by reach())
        self._budget, self._per_step = 0, 1  # the current one's, and its transitions per step
        self._show(0)

    def reach(self, done: int) -> None:
        """
        At least ``done`` steps are done: where the planned work is settled (a seed folder scored), best responses
        that were read back, not trained, are counted too.
        """
        self.done = max(self.done, min(int(done), self.total))
        self._show(self.done)

    def _show(self, done: int) -> None:
        self.heartbeat.count(done, self.total, self.UNIT)
        bar = self.heartbeat.bar
        if bar is not None and done > bar.n:
            bar.update(done - bar.n)

    def _on_training_start(self) -> None:
        team = unwrap_vec_wrapper(self.training_env, SharedPolicyVecEnv)
        self._per_step = team.slots if isinstance(team, SharedPolicyVecEnv) else 1
        self._budget = int(self.locals["total_timesteps"]) // self._per_step

    def _on_step(self) -> bool:
        self._show(min(self.done + min(self.num_timesteps // self._per_step, self._budget), self.total))
        return True

    def _on_training_end(self) -> None:
        self.reach(self.done + self._budget)

    def say(self) -> None:
        """Write the heartbeat's line now (a stage finished), above a bar if there is one."""
        from tqdm import tqdm

        tqdm.write(self.heartbeat.line(), file=self.heartbeat.file or sys.stderr)
