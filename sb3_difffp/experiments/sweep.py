"""
Sweeps: seeds x algorithms x games of one fictitious-play config, each (config, seed) a Ray task.

A sweep config is a fictitious-play config whose ``game`` and ``algo`` may be lists::

    game: [hide_and_seek, saddle]
    algo: [diffusion_ql, sac, td3]
    n_iterations: 10
    br_timesteps: 800
    seeds: [0, 1, 2]

It expands into one config per (game, algo), whose results folder is ``<out>/<game>_<algo>`` (``<out>/<game>`` or
``<out>/<algo>`` when only one of them varies), the same folders ``sb3-difffp fp`` writes, so ``tournament`` and
``plot`` read them. Every task resumes its seed where it stopped, so a sweep started again finishes what is left.
"""

import os
from pathlib import Path
from typing import Any

from sb3_difffp.experiments.config import ConfigError, ExperimentConfig, load_config, read_mapping
from sb3_difffp.experiments.running import run_experiment
from sb3_difffp.fictitious_play.executors import check_executor, connect_ray


def expand_sweep(source: str | os.PathLike | dict[str, Any], trust_code: bool = False) -> dict[str, ExperimentConfig]:
    """
    The configs of a sweep, by results-folder name, each checked as a fictitious-play config (``trust_code`` as
    :func:`~sb3_difffp.experiments.config.load_config` takes it).

    :raises ConfigError: on a bad entry (named with the expanded game and algo) or an empty list
    """
    data, where = read_mapping(source, "sweep config")
    axes = {key: data.get(key) for key in ("game", "algo")}
    for key, value in axes.items():
        if isinstance(value, list) and not value:
            raise ConfigError(f"{where}: {key!r} is an empty list: give one value or a list of values.")
    games = axes["game"] if isinstance(axes["game"], list) else [axes["game"]]
    algos = axes["algo"] if isinstance(axes["algo"], list) else [axes["algo"]]
    configs = {}
    for game in games:
        for algo in algos:
            parts = [str(game)] * isinstance(axes["game"], list) + [str(algo)] * isinstance(axes["algo"], list)
            name = "_".join(parts) or str(game)
            entry = dict(data, game=game, algo=algo)
            configs[name] = load_config(entry, trust_code, where=f"{where} ({name})")
    return configs


def _run_one(config: dict[str, Any], folder: str, seed: int, torch_threads: int, trust_code: bool = False) -> str:
    import torch as th

    th.set_num_threads(torch_threads)
    run_experiment(load_config(config, trust_code), folder, seeds=[seed])
    return f"{folder} seed {seed}"


def run_sweep(
    source: str | os.PathLike | dict[str, Any],
    out: str | os.PathLike,
    executor: str = "ray",
    ray_address: str | None = None,
    torch_threads: int = 1,
    trust_code: bool = False,
) -> list[str]:
    """
    Run every (config, seed) of a sweep: as Ray tasks of one CPU each (``executor="ray"``) on the cluster at
    ``ray_address`` (default ``RAY_ADDRESS``, else a local Ray), or one after the other here (``"local"``).
    ``out`` must be a path every Ray worker reads and writes.

    :param trust_code: import ``"module:Class"`` learners outside the installed ones (a sweep config you trust)
    :return: one line per finished task
    """
    check_executor(executor)
    configs = expand_sweep(source, trust_code)
    out = Path(out).resolve()
    tasks = [
        (config.as_dict(), str(out / name), seed, torch_threads, trust_code)
        for seed in max((c.seeds for c in configs.values()), key=len)
        for name, config in configs.items()
        if seed in config.seeds
    ]
    if executor == "local":
        return [_run_one(*task) for task in tasks]
    ray = connect_ray(ray_address)
    remote = ray.remote(num_cpus=1)(_run_one)
    return ray.get([remote.remote(*task) for task in tasks])
