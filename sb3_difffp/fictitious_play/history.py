"""A run's history as it is reported: tensorboard scalars, a progress bar, a line per iteration (``history.json``
and ``progress.csv`` are written by the run folder, :mod:`sb3_difffp.store`).

A record holds the iteration, its best responses' budget, Eq. 3 of the profile the best responses were trained
against (:meth:`~sb3_difffp.fictitious_play.exploitability.Exploitability.record`, and ``reference/...`` for a
reference learner), the exact NashConv on games that compute one, and the iteration's seconds. Under a rule whose
answer is a joint distribution over the members' profiles (``"cce"``) it holds that joint's CCE gap too, learned
(``cce/...``) and, on games that compute one, exact (``cce_gap``): :mod:`~sb3_difffp.fictitious_play.cce_scores`.
Eq. 3 is the NashConv of general-sum games as well, each player's term from its own returns.

How a record is said (:func:`headline`): the exact NashConv first where the game gives one (then the exact CCE gap);
Eq. 3 with learned best responses is a lower bound, and is said to be one, and so is the learned CCE gap. A learned
best response gains at most what an exact one would, so each player's term, and their sum, is at most the profile's
exploitability (up to the noise of the games that measure it); with alternating updates the second player's best
response is trained against the first player's next average, not the one it is scored against, which loosens its term
further. When the players' terms have opposite signs, their sum hides them: both are shown.
"""

import sys
from types import TracebackType
from typing import Any

from sb3_difffp.common.progress import Heartbeat
from sb3_difffp.fictitious_play.exploitability import NEGATIVE_OWN_EXPLOITABILITY_NOTE, negative_note

DIGITS = 4
"""The decimals a record's numbers are printed with; a term that rounds to 0 has no sign."""

LOWER_BOUND_NOTE = (
    "learned lower bound: Eq. 3 with the iteration's own learned best responses, which gain at most what exact ones "
    "would, so at most the exploitability of the average they were trained against, the one before the iteration (an "
    "exact NashConv is of the one after it); with alternating updates the second player's is trained against the first "
    "player's next average, a looser bound still"
)
"""What the first line of a run's report adds: what kind of number its exploitability is."""


def player_terms(record: dict[str, Any], prefix: str = "", term: str = "exploitability") -> dict[str, float]:
    """Each player's term of Eq. 3 in a record (``{prefix}{agent}/{term}``), in player order."""
    terms = {}
    for key, value in record.items():
        agent = key.removeprefix(prefix).removesuffix(f"/{term}")
        if key == f"{prefix}{agent}/{term}" and f"{prefix}{agent}/best_response_return" in record:
            terms[agent] = value
    return terms


def cancel(terms: dict[str, float]) -> bool:
    """Whether the players' terms have opposite signs (each as printed: one that rounds to 0 has none)."""
    signs = {value > 0 for value in terms.values() if round(value, DIGITS) != 0}
    return len(signs) == 2


def bound(record: dict[str, Any], prefix: str = "", label: str = "exploitability", term: str = "exploitability") -> str:
    """
    ``exploitability 0.0023 (learned lower bound; player_0 +0.5143, player_1 -0.5120)``: Eq. 3 of a record (or
    another sum of players' terms: ``{prefix}{term}`` and ``{prefix}{agent}/{term}``) said as the lower bound it is,
    with the players' terms where they cancel.
    """
    terms = player_terms(record, prefix, term)
    shown = "; " + ", ".join(f"{agent} {value:+.{DIGITS}f}" for agent, value in terms.items()) if cancel(terms) else ""
    return f"{label} {record[prefix + term]:.{DIGITS}f} (learned lower bound{shown})"


def headline(record: dict[str, Any]) -> str:
    """
    What a record says, most certain number first: the exact NashConv where the game gives one and the exact CCE gap
    where the record has one, then Eq. 3 as a learned lower bound (:func:`bound`) and the learned CCE gap, then a
    reference learner's Eq. 3 where the run has one.
    """
    parts = [f"exact NashConv {record['nash_conv']:.{DIGITS}f}"] if "nash_conv" in record else []
    parts += [f"exact CCE gap {record['cce_gap']:.{DIGITS}f}"] if "cce_gap" in record else []
    parts.append(bound(record))
    if "cce/gap" in record:
        parts.append(bound(record, "cce/", "CCE gap", "gap"))
    if "reference/exploitability" in record:
        parts.append(bound(record, "reference/", "by the reference learner"))
    return "; ".join(parts)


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
        self.target, self.start = target, done
        self._explained = self._bounded = False
        self._bar: Any = None
        if progress_bar:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=target, initial=min(done, target), desc="fictitious play", unit="iteration")
        self.heartbeat = Heartbeat("fictitious play", enabled=bool(verbose) or progress_bar, file=sys.stdout, bar=self._bar)
        self.heartbeat.count(min(done, target), target, "iterations")

    def at(self, stage: str) -> None:
        """What the run does from now on (``iteration 2 of 5, best response of player_1``)."""
        self.heartbeat.at(stage)

    def done(self, record: dict[str, Any]) -> None:
        """One iteration complete, with its record."""
        self.heartbeat.count(record["iteration"], self.target, "iterations")
        if self._bar is not None:
            self._bar.update(1)
            shown = {"nash_conv": f"{record['nash_conv']:.3g}"} if "nash_conv" in record else {}
            self._bar.set_postfix(**shown, exploitability_bound=f"{record['exploitability']:.3g}")
        if self.verbose:
            print(f"iteration {record['iteration']}: {headline(record)}")
            if not self._bounded:  # once per call: what kind of number the exploitability is
                print(f"({LOWER_BOUND_NOTE})")
                self._bounded = True
            # once per call: the first negative value printed is explained, the next ones are not
            note = None if self._explained else negative_note(record["exploitability"], NEGATIVE_OWN_EXPLOITABILITY_NOTE)
            if note is not None:
                print(note)
                self._explained = True

    def __enter__(self) -> "IterationReport":
        if self.verbose and self.start >= self.target:
            print(
                f"fictitious play: already complete: the run folder holds {self.start} iterations, {self.target} asked; "
                "nothing to run (ask for more iterations to go on)"
            )
        elif self.verbose and self.start > 0:
            print(f"fictitious play: resuming: the run folder holds {self.start} of the {self.target} iterations")
        self.heartbeat.__enter__()
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        self.heartbeat.__exit__(kind, error, trace)
        if self._bar is not None:
            self._bar.close()
