"""
Reading results folders: a *run* is a folder written by :func:`~sb3_difffp.experiments.running.run_experiment`
(``config.yml`` and ``seed<k>/``), or one of its seed folders, or the ``save_dir`` of a run made from Python, whose
``run.json`` describes it as a config (:mod:`~sb3_difffp.fictitious_play.description`); and tables of rows as CSV.
"""

import csv
import io
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pettingzoo import ParallelEnv

from sb3_difffp.experiments.config import ExperimentConfig, load_config
from sb3_difffp.fictitious_play.description import CONFIG_KEY, UNAVAILABLE_KEY
from sb3_difffp.fictitious_play.distillation import AVERAGES, DistilledAverage
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.store.distilled import distilled_record_path, load_distilled
from sb3_difffp.store.experiment_directory import ExperimentDirectory
from sb3_difffp.store.layout import CONFIG_FILE
from sb3_difffp.store.run_directory import RunDirectory


@dataclass
class Run:
    """
    One results folder: its name, config, and seed folders (each a FictitiousPlay save_dir); ``trusted``: its pools'
    files may name any class (``load_run(..., trust_code=True)``), else only the allowlisted ones.
    """

    name: str
    config: ExperimentConfig
    seed_dirs: list[Path]
    trusted: bool = False

    def histories(self) -> list[list[dict[str, Any]]]:
        """The history of every seed that has completed at least one iteration."""
        found = [RunDirectory(seed_dir).read_history() for seed_dir in self.seed_dirs]
        return [history for history in found if history]

    def average_policy(
        self, seed_dir: Path, agent: str, seed: int, n_best_responses: int | None = None, average: str = "mixture"
    ) -> MixturePolicy | DistilledAverage:
        """
        The average strategy of ``agent`` in one seed folder, after its last completed iteration (the history's: a
        run in progress may have updated a pool already) or after ``n_best_responses`` iterations. Reads the history,
        then the pool's manifest (both replaced atomically, so a run that goes on meanwhile changes neither), never
        ``staging/``, and takes no lock.

        :param average: ``"mixture"``, the pool's mixture, or ``"distilled"``, the policy it was distilled into by a
            run made with ``average: distilled`` (read from its verified files)
        """
        run = RunDirectory(seed_dir)
        if n_best_responses is None:
            n_best_responses = len(run.read_history())  # before the pool: the pool is never behind the history
        if average not in AVERAGES:
            raise ValueError(f"Unknown average {average!r}: choose one of {', '.join(map(repr, AVERAGES))}.")
        if average == "distilled" and n_best_responses > 0:
            if not distilled_record_path(run.distilled(agent), n_best_responses).is_file():
                raise ValueError(f"{seed_dir} holds no distilled average of {agent!r}: was it run with average: distilled?")
            stored = load_distilled(run.distilled(agent), n_best_responses, True if self.trusted else frozenset())
            return DistilledAverage(stored, n_best_responses, seed)
        # With the run's own rule, as the run itself reopens it: weights that are not the rule's are refused.
        pool = CheckpointPool.load(run.pool(agent), weighting=self.config.weighting, trusted=self.trusted)
        return pool.mixture(seed=seed, n_best_responses=n_best_responses)


def load_run(path: str | os.PathLike, name: str | None = None, trust_code: bool = False) -> Run:
    """
    A run from its results folder or one seed folder of it, or from the ``save_dir`` of a run made from Python. Its
    ``config.yml`` (or the config its ``run.json`` records) is read as :func:`~sb3_difffp.experiments.config.load_config`
    reads a config, before anything the folder names is imported or called: a ``game`` or ``algo`` that is not a
    registered game or learner is refused unless ``trust_code`` (a results folder from someone else must not choose
    what to import or call), and with ``trust_code`` its pools may name any class (:attr:`Run.trusted`).

    :raises FileNotFoundError: if neither the folder nor its parent holds a ``config.yml`` and it is no run folder, or
        no seed has a pool
    :raises ValueError: for a run made from Python whose ``run.json`` holds no config, saying why and what to do
    """
    path = Path(path)
    found = ExperimentDirectory.of(path)
    if found is None:
        return _load_python_run(path, name, trust_code)
    experiment, runs = found
    for run in runs:  # read only inside themselves, as a writer does
        run.refuse_links()
    root, seed_dirs = experiment.path, [run.path for run in runs]
    if not seed_dirs:
        raise FileNotFoundError(f"{path} has no seed folder with pools yet: has `sb3-difffp fp` run on it?")
    label = name or (root.name if root == path else f"{root.name}/{path.name}")
    return Run(label, load_config(root / CONFIG_FILE, trust_code), seed_dirs, trusted=trust_code)


def _load_python_run(path: Path, name: str | None, trust_code: bool) -> Run:
    """A run made by FictitiousPlay(save_dir=path): its config is the one its ``run.json`` records."""
    run = RunDirectory(path)
    settings = run.read_run() if run.run_file.is_file() else None
    if settings is None or not run.has_pools():
        raise FileNotFoundError(
            f"{path} is not a results folder: no {CONFIG_FILE} in it or above it, and no run.json and pools of a run made "
            "from Python (see `sb3-difffp fp`, or FictitiousPlay(save_dir=...))."
        )
    if not isinstance(settings.get(CONFIG_KEY), dict):
        why = settings.get(UNAVAILABLE_KEY)
        if isinstance(why, str):
            raise ValueError(f"{path} was made from Python with settings a config cannot describe: {why}")
        raise ValueError(
            f"{run.run_file} records no config (the run was made before runs recorded one): open it once with "
            "FictitiousPlay(...) and the same settings, which adds it, or run it again from a config."
        )
    run.refuse_links()
    config = load_config(settings[CONFIG_KEY], trust_code, where=f"{run.run_file} (its 'config')")
    return Run(name or path.name, config, [path], trusted=trust_code)


def load_runs(specs: list[str], trust_code: bool = False) -> list[Run]:
    """
    Runs from the command line: each a results folder (or seed folder), named after it, or ``NAME=PATH`` to name it
    (two studies' runs of one learner share a folder name). An existing path is always a path, even with a ``=``.

    :raises ValueError: if two runs would have the same name (:func:`check_distinct_names`)
    """
    runs = [load_run(path, name=name, trust_code=trust_code) for name, path in map(split_run_spec, specs)]
    check_distinct_names(runs)
    return runs


def split_run_spec(spec: str) -> tuple[str | None, str]:
    """``NAME=PATH`` as (NAME, PATH); a plain path, or one that exists though it holds a ``=``, as (None, PATH)."""
    name, separator, path = spec.partition("=")
    if not separator or not name or Path(spec).exists():
        return None, spec
    return name, path


def check_distinct_names(runs: list[Run]) -> None:
    """Results are keyed by run name, so two runs of one name would be merged: refuse them, naming both folders."""
    seen: dict[str, Run] = {}
    for run in runs:
        if run.name in seen:
            folders = sorted({str(run.seed_dirs[0].parent), str(seen[run.name].seed_dirs[0].parent)})
            raise ValueError(
                f"Two runs are named {run.name!r} ({' and '.join(folders)}): give each its own name, "
                f"e.g. {run.name}_a=PATH on the command line or load_run(path, name=...)."
            )
        seen[run.name] = run


# ------------------------------------------------------------------------------------------------------------------
# Tournaments


def game_variant(config: ExperimentConfig, env_kwargs: dict[str, Any]) -> Callable[[], ParallelEnv]:
    """
    A factory of the config's game with some of its env_kwargs replaced (another racing track, say), checked to
    give every player the observation and action shapes its saved policies were trained on.

    :raises ValueError: if the game refuses the kwargs, or they change a player's spaces
    """
    make = config.env_fn(**env_kwargs)
    try:
        variant = make()
    except TypeError as error:  # an unknown keyword
        raise ValueError(f"env_kwargs {env_kwargs} do not fit the {config.game!r} game: {error}") from error
    trained = config.env_fn()()
    for agent in trained.possible_agents:
        for kind in ("observation", "action"):
            before = getattr(trained, f"{kind}_space")(agent).shape
            after = getattr(variant, f"{kind}_space")(agent).shape
            if before != after:
                raise ValueError(
                    f"env_kwargs {env_kwargs} change {agent}'s {kind} shape from {before} to {after}: the saved "
                    f"policies cannot play that game. Change only what keeps the spaces (a racing track, a radius)."
                )
    trained.close()
    variant.close()
    return make


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """Rows of dicts with the same keys, as CSV."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()
