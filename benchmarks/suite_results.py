"""
The learning suite's results: its tracked CSV (one row per algorithm, task, seed, step and evaluation mode), the
normalised scores, rliable's IQM and optimality gap with stratified-bootstrap intervals, the report (its figures in
``suite_figures``), and the comparison that guards a default (``benchmarks/learning.py csv | report | compare``).

The score of a return on a task is ``(return - random) / (SAC's final IQM - random)``: ``random`` is the uniform
policy's mean return over the same evaluation episodes, SAC's final IQM its interquartile mean over seeds at the
task's last checkpoint, in the same evaluation mode. SAC scores about 1 on every task, a random policy 0.
"""

import csv
import io
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import harness
import numpy as np
from scipy.stats import trim_mean

COLUMNS = ("algorithm", "env", "seed", "step", "mode", "return", "commit", "config")
MODES = ("deterministic", "stochastic")
RANDOM = "random"  # the rows of the uniform policy: step 0, mode stochastic, config "uniform"
REFERENCE = "SAC"  # the algorithm whose final IQM is each task's score of 1
# Two-sided 95% Student t quantiles by degrees of freedom (confidence intervals of a mean over a few seeds).
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def iqm(values: Any) -> float:
    """The interquartile mean (rliable's ``aggregate_iqm``): the mean of the middle half of the values."""
    return float(trim_mean(np.asarray(values, dtype=float).reshape(-1), proportiontocut=0.25))


def optimality_gap(values: Any, gamma: float = 1.0) -> float:
    """rliable's optimality gap: the mean shortfall of the scores below ``gamma``."""
    return float(np.mean(gamma - np.minimum(np.asarray(values, dtype=float), gamma)))


# -- the CSV ---------------------------------------------------------------------------------------------------------


def record_rows(record: dict[str, Any]) -> list[dict[str, Any]]:
    """A job record's rows: one per evaluated checkpoint and mode, each with the commit that trained to it."""
    rows = []
    for mode, key in zip(MODES, ("evals", "evals_stochastic")):
        for step, value in record.get(key, {}).items():
            commit = record.get("commits", {}).get(step, record["commit"])
            cells = (record["config"], record["env"], int(record["seed"]), int(step), mode, float(value), commit)
            rows.append(dict(zip(COLUMNS, (*cells, record["config_hash"]), strict=True)))
    return rows


def random_rows(returns: dict[str, float], commit: str) -> list[dict[str, Any]]:
    """The uniform policy's rows from ``{"<env> <seed>": mean return}``."""
    rows = []
    for key, value in returns.items():
        env, seed = key.rsplit(" ", 1)
        cells = (RANDOM, env, int(seed), 0, "stochastic", float(value), commit, "uniform")
        rows.append(dict(zip(COLUMNS, cells, strict=True)))
    return rows


def _key(row: dict[str, Any]) -> tuple:
    return (row["algorithm"], row["env"], int(row["seed"]), int(row["step"]), row["mode"], row["config"])


def write_suite_csv(records: Iterable[dict[str, Any]], random: dict[str, Any] | None, path: Path) -> Path:
    """
    Write the suite's CSV at ``path``: the rows already there, with those of ``records`` (and of the uniform policy's
    ``random`` record) added or put in their place. A row is one (algorithm, env, seed, step, mode, config): rows of
    other configurations and commits stay, so that a release's numbers remain to compare the next change with.
    """
    rows = {_key(row): row for row in read_suite_csv(path)} if path.exists() else {}
    new = [row for record in records for row in record_rows(record)]
    if random:
        new += random_rows(random["returns"], random["commit"])
    rows.update({_key(row): row for row in new})
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for key in sorted(rows):
        row = rows[key]
        writer.writerow({**row, "return": f"{float(row['return']):.6g}"})
    return harness.write_atomically(path, text.getvalue().encode())


def read_suite_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of a suite CSV, typed; an error names the file and what its header must be."""
    with open(path, newline="") as file:
        reader = csv.DictReader(file)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise ValueError(f"{path} has the columns {reader.fieldnames}, not the suite's {list(COLUMNS)}.")
        return [{**row, "seed": int(row["seed"]), "step": int(row["step"]), "return": float(row["return"])} for row in reader]


# -- selecting a configuration's rows ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Selection:
    """The rows of one algorithm at one configuration hash, by task and mode: ``{(env, mode): {seed: {step: return}}}``."""

    label: str
    config: str
    curves: dict[tuple[str, str], dict[int, dict[int, float]]]

    def final(self, env: str, mode: str, step: int) -> dict[int, float]:
        """Each seed's return at ``step`` (the seeds that reached it)."""
        return {seed: steps[step] for seed, steps in self.curves.get((env, mode), {}).items() if step in steps}


def select(rows: list[dict[str, Any]], selector: str) -> Selection:
    """
    The rows of ``selector``: ``ALGORITHM`` (its configuration with the most rows, the last of a tie) or
    ``ALGORITHM@PREFIX``, where PREFIX begins the configuration hash or the commit.

    :raises ValueError: naming the algorithms or configurations there are
    """
    name, _, prefix = selector.partition("@")
    own = [row for row in rows if row["algorithm"] == name]
    if not own:
        raise ValueError(f"no rows of {name!r}: there are {sorted({row['algorithm'] for row in rows})}.")
    if prefix:
        chosen = [row for row in own if row["config"].startswith(prefix) or row["commit"].startswith(prefix)]
        if not chosen:
            known = sorted({(row["config"], row["commit"]) for row in own})
            raise ValueError(f"no rows of {name!r} at {prefix!r}: its (config, commit) pairs are {known}.")
        configs = {row["config"] for row in chosen}
        if len(configs) > 1:
            raise ValueError(f"{selector!r} matches the configurations {sorted(configs)} of {name!r}: give more of one.")
        config = configs.pop()
    else:
        counts: dict[str, int] = {}
        for row in own:
            counts[row["config"]] = counts.get(row["config"], 0) + 1
        config = max(reversed(list(counts)), key=counts.get)  # type: ignore[arg-type]
    curves: dict[tuple[str, str], dict[int, dict[int, float]]] = {}
    for row in own:
        if row["config"] == config and (not prefix or row["config"].startswith(prefix) or row["commit"].startswith(prefix)):
            curves.setdefault((row["env"], row["mode"]), {}).setdefault(row["seed"], {})[row["step"]] = row["return"]
    return Selection(selector, config, curves)


def random_means(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The uniform policy's mean return on each task, over its seeds."""
    found: dict[str, list[float]] = {}
    for row in rows:
        if row["algorithm"] == RANDOM:
            found.setdefault(row["env"], []).append(row["return"])
    return {env: float(np.mean(values)) for env, values in found.items()}


class Scale:
    """Each task's score of a return in each mode: 0 at the uniform policy's mean, 1 at SAC's final IQM."""

    def __init__(self, rows: list[dict[str, Any]], budgets: dict[str, int], reference: str = REFERENCE) -> None:
        self.random = random_means(rows)
        self.reference = select(rows, reference)
        self.budgets = budgets
        self.top: dict[tuple[str, str], float] = {}
        for env, budget in budgets.items():
            for mode in MODES:
                finals = self.reference.final(env, mode, budget)
                if finals and env in self.random:
                    self.top[(env, mode)] = iqm(list(finals.values()))

    def tasks(self, mode: str) -> list[str]:
        """The tasks that have a scale in ``mode`` (SAC finished on some seed, the uniform policy measured)."""
        return [env for env in self.budgets if (env, mode) in self.top]

    def score(self, value: Any, env: str, mode: str) -> Any:
        return (np.asarray(value, dtype=float) - self.random[env]) / (self.top[(env, mode)] - self.random[env])


def score_matrix(selection: Selection, scale: Scale, mode: str, tasks: list[str], fraction: float = 1.0) -> np.ndarray | None:
    """
    The scores of ``selection`` at ``fraction`` of each task's budget, ``(seeds, tasks)``: the seeds that reached that
    step on every task (rliable's layout). None when a task has no such seed.
    """
    by_task = []
    for env in tasks:
        step = round(scale.budgets[env] * fraction)
        by_task.append(selection.final(env, mode, step))
    seeds = set.intersection(*(set(found) for found in by_task)) if by_task else set()
    if not seeds:
        return None
    seeds_sorted = sorted(seeds)
    return np.array([[scale.score(found[seed], env, mode) for env, found in zip(tasks, by_task)] for seed in seeds_sorted])


def stratified_bootstrap(matrix: np.ndarray, statistic: Any, reps: int, rng: np.random.Generator) -> np.ndarray:
    """``statistic`` of ``reps`` resamples of ``matrix``, each task's seeds (a column) drawn with replacement."""
    n = matrix.shape[0]
    indices = rng.integers(0, n, size=(reps, n, matrix.shape[1]))
    columns = np.arange(matrix.shape[1])
    return np.array([statistic(matrix[index, columns]) for index in indices])


def aggregate_intervals(matrix: np.ndarray, reps: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """rliable's IQM and optimality gap of a ``(seeds, tasks)`` score matrix, each with its 95 % stratified bootstrap."""
    from rliable import library as rly
    from rliable import metrics

    def aggregates(scores: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(scores), metrics.aggregate_optimality_gap(scores)])

    with warnings.catch_warnings():  # arch asks for a Generator; rliable 1.x hands it a RandomState
        warnings.simplefilter("ignore", FutureWarning)
        points, intervals = rly.get_interval_estimates(
            {"run": matrix}, aggregates, reps=reps, random_state=np.random.RandomState(0)
        )
    (point_iqm, point_gap), bounds = points["run"], intervals["run"]
    return (float(point_iqm), *map(float, bounds[:, 0])), (float(point_gap), *map(float, bounds[:, 1]))  # type: ignore[return-value]


def interval(point: float, samples: np.ndarray) -> tuple[float, float, float]:
    low, high = np.percentile(samples, [2.5, 97.5])
    return point, float(low), float(high)


# -- the report -------------------------------------------------------------------------------------------------------


def algorithms_of(rows: list[dict[str, Any]]) -> list[str]:
    order = ["SAC", "TD3", "TQC", "CrossQ"]
    names = {row["algorithm"] for row in rows} - {RANDOM}
    return [name for name in order if name in names] + sorted(names - set(order))


def suite_report(rows: list[dict[str, Any]], suite: Any, figures: str | None = None, reps: int = 5000) -> str:
    """
    Markdown: per task the final return's median and IQM by algorithm and mode with the normalised IQM; across the
    tasks rliable's IQM and optimality gap of the scores with stratified-bootstrap 95 % intervals, deterministic and
    stochastic side by side. With ``figures``, the performance profiles and the IQM-vs-steps curves as PNG files.
    """
    scale = Scale(rows, suite.tasks)
    names = algorithms_of(rows)
    selections = {name: select(rows, name) for name in names}
    lines = []
    for mode in MODES:
        tasks = scale.tasks(mode)
        lines += [f"\n{mode} evaluation, final checkpoint: median / IQM of the return over seeds (seeds), score IQM\n"]
        lines += [harness.markdown_row(["algorithm", *tasks]), harness.markdown_rule(len(tasks) + 1)]
        for name, selection in selections.items():
            cells = []
            for env in tasks:
                finals = list(selection.final(env, mode, suite.tasks[env]).values())
                if finals:
                    score = iqm(scale.score(finals, env, mode))
                    cells.append(f"{np.median(finals):.0f} / {iqm(finals):.0f} ({len(finals)}), {score:.2f}")
                else:
                    cells.append("")
            lines.append(harness.markdown_row([name, *cells]))
    lines += [
        "\nacross tasks (the tasks every seed of the row finished): IQM and optimality gap, [95 % stratified bootstrap]\n"
    ]
    header = ["algorithm", "mode", "tasks", "seeds", "IQM", "optimality gap"]
    lines += [harness.markdown_row(header), harness.markdown_rule(len(header))]
    for mode in MODES:
        for name, selection in selections.items():
            tasks = [env for env in scale.tasks(mode) if selection.final(env, mode, suite.tasks[env])]
            matrix = score_matrix(selection, scale, mode, tasks)
            if matrix is None:
                continue
            (point, low, high), (gap, gap_low, gap_high) = aggregate_intervals(matrix, reps)
            iqm_cell, gap_cell = f"{point:.2f} [{low:.2f}, {high:.2f}]", f"{gap:.2f} [{gap_low:.2f}, {gap_high:.2f}]"
            lines.append(harness.markdown_row([name, mode, len(tasks), matrix.shape[0], iqm_cell, gap_cell]))
    if figures:
        from suite_figures import draw_figures

        lines.append("\n" + "\n".join(f"figure: {path}" for path in draw_figures(selections, scale, Path(figures), reps)))
    return "\n".join(lines)


# -- the rule for changing a default ----------------------------------------------------------------------------------

MEDIAN_TOLERANCE = 0.10  # no task's median return above random more than this below the baseline's


def compare_configurations(
    rows: list[dict[str, Any]], candidate: str, baseline: str, suite: Any, mode: str = "both", reps: int = 5000
) -> str:
    """
    The rule for changing a default, in markdown: per task the final medians and the candidate's change of the median
    return above random; across tasks the IQM of the scores of each, their difference and ratio with 95 %
    stratified-bootstrap intervals (each side's seeds resampled within each task), and the verdict: the candidate
    passes when the difference's interval lies above 0 and no task's median is more than 10 % below the baseline's.
    The rule decides on the whole suite: with fewer tasks or seeds than the suite's (a screen) the verdict is withheld,
    whatever the screen says.
    """
    scale = Scale(rows, suite.tasks)
    first, second = select(rows, candidate), select(rows, baseline)
    lines = [f"candidate {candidate} (config {first.config}) against baseline {baseline} (config {second.config})"]
    verdicts, shortfalls = [], set()
    for current in MODES if mode == "both" else (mode,):
        tasks = [
            env
            for env in scale.tasks(current)
            if first.final(env, current, suite.tasks[env]) and second.final(env, current, suite.tasks[env])
        ]
        if not tasks:
            lines.append(f"\n{current}: no task that both finished.")
            verdicts.append(False)
            continue
        header = ["task", "candidate median", "baseline median", "change"]
        lines += [f"\n{current} evaluation, final checkpoint\n", harness.markdown_row(header), harness.markdown_rule(4)]
        worst = np.inf
        for env in tasks:
            a = np.median(list(first.final(env, current, suite.tasks[env]).values()))
            b = np.median(list(second.final(env, current, suite.tasks[env]).values()))
            floor = scale.random[env]
            change = (a - floor) / (b - floor) - 1 if b > floor else np.inf if a > b else -np.inf if a < b else 0.0
            worst = min(worst, change)
            lines.append(harness.markdown_row([env, f"{a:.1f}", f"{b:.1f}", f"{change:+.1%}"]))
        a_matrix, b_matrix = score_matrix(first, scale, current, tasks), score_matrix(second, scale, current, tasks)
        assert a_matrix is not None and b_matrix is not None  # every task has a final seed of both
        rng = np.random.default_rng(0)
        a_samples = stratified_bootstrap(a_matrix, iqm, reps, rng)
        b_samples = stratified_bootstrap(b_matrix, iqm, reps, rng)
        a_iqm, b_iqm = iqm(a_matrix), iqm(b_matrix)
        difference = interval(a_iqm - b_iqm, a_samples - b_samples)
        ratio = interval(a_iqm / b_iqm, a_samples / b_samples) if b_iqm > 0 and np.all(b_samples > 0) else None
        passed = difference[1] > 0 and worst >= -MEDIAN_TOLERANCE
        verdicts.append(passed)
        if len(tasks) < len(suite.tasks):
            shortfalls.add(f"{len(tasks)} of the suite's {len(suite.tasks)} tasks")
        for side, matrix in (("candidate", a_matrix), ("baseline", b_matrix)):
            if matrix.shape[0] < len(suite.seeds):
                shortfalls.add(f"the {side} on {matrix.shape[0]} of the suite's {len(suite.seeds)} seeds")
        lines.append(
            f"\nIQM of the scores over {len(tasks)} tasks: candidate {a_iqm:.3f} ({a_matrix.shape[0]} seeds), baseline "
            f"{b_iqm:.3f} ({b_matrix.shape[0]} seeds); difference {difference[0]:+.3f} [{difference[1]:+.3f}, "
            f"{difference[2]:+.3f}]"
            + (f"; ratio {ratio[0]:.3f} [{ratio[1]:.3f}, {ratio[2]:.3f}]" if ratio else "")
            + f"\nworst task's change of the median: {worst:+.1%}\n{current}: "
            + ("passes" if passed else "does not pass")
            + " (the difference's interval above 0, no task's median more than 10 % below)"
        )
    if shortfalls:
        screen = "passes" if all(verdicts) else "does not pass"
        lines.append(f"\nverdict: none, a screen ({', '.join(sorted(shortfalls))}); the screen {screen}")
    else:
        lines.append("\nverdict: " + ("the candidate may become the default" if all(verdicts) else "keep the baseline"))
    return "\n".join(lines)


# -- a run folder's tables (screening runs) ---------------------------------------------------------------------------


def mean_ci(values: list[float]) -> str:
    """The mean over seeds ± the half-width of its 95 % Student t interval (``(n=1)`` for a single seed)."""
    mean, se = harness.mean_and_se(values)
    if len(values) < 2:
        return f"{mean:.0f} (n=1)"
    return f"{mean:.0f} ± {T_975.get(len(values) - 1, 1.96) * se:.0f}"


def iqm_interval(values: list[float], reps: int = 2000) -> str:
    """The interquartile mean over seeds with a 95% bootstrap interval (one task: a plain bootstrap over seeds)."""
    matrix = np.asarray(values, dtype=float).reshape(-1, 1)
    point, low, high = interval(iqm(matrix), stratified_bootstrap(matrix, iqm, reps, np.random.default_rng(0)))
    return f"{point:.0f} [{low:.0f}, {high:.0f}]"


def markdown_summary(records: list[dict[str, Any]], only: list[int] | None = None) -> str:
    """A run folder's records as markdown: mean ± 95 % t-interval and IQM per checkpoint, and every seed's returns."""
    lines = []
    unfinished = [f"{r['config']} seed {r['seed']}" for r in records if "finished" not in r]
    if unfinished:
        lines.append("still running (checkpoints so far included): " + ", ".join(unfinished))
    by_config: dict[str, list[dict]] = {}
    for record in records:
        by_config.setdefault(record["config"], []).append(record)
    checkpoints = sorted({int(c) for r in records for c in r["evals"]})
    if only:
        checkpoints = [c for c in checkpoints if c in only]
    tables = [("deterministic", "evals"), ("stochastic", "evals_stochastic")]
    if any("evals_one_sample" in r for r in records):
        tables.append(("deterministic, one sample (best-of-N configurations)", "evals_one_sample"))
    for title, key in tables:
        lines.append(f"\n{title} evaluation: mean ± 95% t-interval over seeds; IQM [95% bootstrap interval]\n")
        cells = [f"{c // 1000}k {kind}" for c in checkpoints for kind in ("mean", "IQM")]
        lines += [harness.markdown_row(["configuration", "seeds", *cells]), harness.markdown_rule(len(cells) + 2)]
        for config, rows in by_config.items():
            cells = []
            for c in checkpoints:
                values = [r[key][str(c)] for r in rows if str(c) in r.get(key, {})]
                cells += [mean_ci(values), iqm_interval(values)] if values else ["", ""]
            lines.append(harness.markdown_row([config, len(rows), *cells]))
    lines.append("\nper seed, deterministic evaluation at " + " / ".join(f"{c // 1000}k" for c in checkpoints) + "\n")
    seeds = sorted({r["seed"] for r in records})
    lines += [harness.markdown_row(["configuration", *(f"seed {s}" for s in seeds)]), harness.markdown_rule(len(seeds) + 1)]
    for config, rows in by_config.items():
        by_seed = {r["seed"]: r for r in rows}
        cells = [
            " / ".join(f"{by_seed[s]['evals'][str(c)]:.0f}" if str(c) in by_seed[s]["evals"] else "-" for c in checkpoints)
            if s in by_seed
            else ""
            for s in seeds
        ]
        lines.append(harness.markdown_row([config, *cells]))
    return "\n".join(lines)
