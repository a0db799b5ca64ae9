"""Experiments: fictitious-play configs in YAML, results folders, tournaments, exploitability on one scale, plots."""

from sb3_difffp.experiments.config import (
    ALGOS,
    GAMES,
    ConfigError,
    ExperimentConfig,
    fictitious_play,
    load_config,
    run_experiment,
)
from sb3_difffp.experiments.plots import plot_exploitability, plot_normalised_returns
from sb3_difffp.experiments.runs import Run, load_run, load_runs
from sb3_difffp.experiments.scoring import score_runs, scores_markdown
from sb3_difffp.experiments.tournament import tournament, tournament_csv, tournament_markdown

# `sb3-difffp fp` with no config: DiffusionQL best responses on hide-and-seek, a few minutes on 2 CPU cores.
DEFAULT_EXPERIMENT = {
    "game": "hide_and_seek",
    "algo": "diffusion_ql",
    "hyperparams": {"learning_starts": 100, "policy_kwargs": "dict(net_arch=[64, 64])"},
    "n_iterations": 5,
    "br_timesteps": 600,
    "weighting": "fictitious",
    "eval_episodes": 50,
    "seeds": [0],
}

__all__ = [
    "ALGOS",
    "DEFAULT_EXPERIMENT",
    "GAMES",
    "ConfigError",
    "ExperimentConfig",
    "Run",
    "fictitious_play",
    "load_config",
    "load_run",
    "load_runs",
    "plot_exploitability",
    "plot_normalised_returns",
    "run_experiment",
    "score_runs",
    "scores_markdown",
    "tournament",
    "tournament_csv",
    "tournament_markdown",
]
