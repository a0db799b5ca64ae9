"""
A checked config at work: the learners and keyword arguments it gives :class:`~sb3_difffp.fictitious_play.FictitiousPlay`,
and :func:`run_experiment`, which runs (or resumes) every seed of it into a results folder (``config.yml`` and one run
folder per seed).
"""

import copy
import math
import os
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_difffp.common.io import write_atomically
from sb3_difffp.experiments.config import ExperimentConfig, load_config
from sb3_difffp.experiments.hyperparams import ActionNoiseSpec, ConfigError, preprocess_hyperparams, resolve_algo
from sb3_difffp.fictitious_play.preflight import LearnerArgumentError
from sb3_difffp.fictitious_play.settings import FPSettings
from sb3_difffp.fictitious_play.sharing import policy_spaces
from sb3_difffp.store.experiment_directory import ExperimentDirectory


def learner_kwargs(config: ExperimentConfig) -> tuple[dict[str, type[BaseAlgorithm]] | type[BaseAlgorithm], dict[str, Any]]:
    """The ``algo`` and ``algo_kwargs`` arguments of FictitiousPlay for this config."""
    env = config.env_fn()()
    players = list(env.possible_agents)

    def kwargs_for(player: str) -> dict[str, Any]:
        algo_name = config.algo[player] if isinstance(config.algo, dict) else config.algo
        raw = config.hyperparams.get(player, {}) if set(config.hyperparams) == set(players) else config.hyperparams
        kwargs = preprocess_hyperparams(raw, algo_name, config.source, config.trust_code)
        if isinstance(kwargs.get("action_noise"), ActionNoiseSpec):
            kwargs["action_noise"] = kwargs["action_noise"].build(int(math.prod(policy_spaces(env, player)[1].shape)))
        return kwargs

    names = {player: config.algo[player] if isinstance(config.algo, dict) else config.algo for player in players}
    algos = {player: resolve_algo(name, config.source, config.trust_code) for player, name in names.items()}
    env.close()
    return algos, {player: kwargs_for(player) for player in players}


def run_experiment(
    config: ExperimentConfig | str | os.PathLike | dict[str, Any],
    out: str | os.PathLike,
    seeds: list[int] | None = None,
    progress_bar: bool = False,
    verbose: int = 0,
) -> list[Path]:
    """
    Run (or resume) fictitious play for every seed of ``config`` into ``out/seed<k>``.

    The first start writes ``out/config.yml``; a later start on the same folder must give the same config, except
    for a larger ``n_iterations`` (the run goes on) or more seeds.

    :return: the seed folders
    :raises ForeignFolderError: for an ``out`` that is neither new, nor empty, nor an experiment's folder
        (:meth:`~sb3_difffp.store.run_directory.ExperimentDirectory.refuse_foreign`), before anything is written there
    """
    if not isinstance(config, ExperimentConfig):
        config = load_config(config)
    if seeds is not None and not set(seeds) <= set(config.seeds):
        raise ConfigError(f"seeds {sorted(set(seeds) - set(config.seeds))} are not among the config's seeds {config.seeds}.")
    experiment = ExperimentDirectory(out)
    current = config.as_dict()
    chosen = config.seeds if seeds is None else seeds
    # Every check first, the learners built once on the game's spaces, writing nothing: a refused config leaves
    # nothing behind, and a corrected one starts where it would have. Someone's own folder is refused first.
    experiment.refuse_foreign()
    check_stored_config(experiment, config, current)
    fictitious_play(config, experiment.run(chosen[0]).path, chosen[0], _init_run_folder=False)
    with experiment.config_lock():  # compared and written by one start at a time
        check_stored_config(experiment, config, current)
        write_atomically(experiment.config_file, yaml.safe_dump(current, sort_keys=False).encode())
    folders = []
    for seed in chosen:
        save_dir = experiment.run(seed).path
        fictitious_play(config, save_dir, seed, progress_bar=progress_bar, verbose=verbose).learn()
        folders.append(save_dir)
    return folders


def check_stored_config(experiment: ExperimentDirectory, config: ExperimentConfig, current: dict[str, Any]) -> None:
    """Refuse a config other than the one the results folder was started with (n_iterations and seeds may grow)."""
    if experiment.config_file.exists():
        stored = load_config(experiment.config_file, config.trust_code).as_dict()
        changed = [key for key in current if key not in ("n_iterations", "seeds") and current[key] != stored[key]]
        if changed:
            raise ConfigError(
                f"{experiment.config_file} was written by a config with other {changed}: resume with the same config "
                "(n_iterations and seeds may grow), or choose another results folder."
            )


def fictitious_play(config: ExperimentConfig, save_dir: str | os.PathLike, seed: int, **kwargs: Any) -> Any:
    """
    The :class:`~sb3_difffp.fictitious_play.FictitiousPlay` of one seed of ``config`` in ``save_dir``; on a seed
    folder of a results folder, it opens that run where it stands.

    :param kwargs: further FictitiousPlay arguments (progress_bar, verbose, executor, ...)
    """
    from sb3_difffp.fictitious_play import FictitiousPlay

    algos, algo_kwargs = learner_kwargs(config)
    try:
        return FictitiousPlay(
            config.env_fn(),
            algos,
            algo_kwargs,
            save_dir=save_dir,
            seed=seed,
            **{name: copy.deepcopy(getattr(config, name)) for name in FPSettings.names()},
            **kwargs,
        )
    except LearnerArgumentError as error:  # said of the config's hyperparams, where the user fixes them
        raise ConfigError(
            f"{config.source}: hyperparams of {error.agent!r} are refused by {error.learner.__name__}: {error.reason}"
        ) from error
