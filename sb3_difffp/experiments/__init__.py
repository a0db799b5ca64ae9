"""Experiments: fictitious-play configs in YAML, results folders, tournaments, exploitability on one scale, plots."""

from sb3_difffp.experiments.config import ALGOS, GAMES, ConfigError, ExperimentConfig, load_config
from sb3_difffp.experiments.plots import plot_exploitability, plot_normalised_returns
from sb3_difffp.experiments.running import fictitious_play, run_experiment
from sb3_difffp.experiments.runs import Run, load_run, load_runs
from sb3_difffp.experiments.scoring import score_runs, scores_markdown
from sb3_difffp.experiments.tournament import tournament, tournament_csv, tournament_markdown

# `sb3-difffp fp` with no config: DiffusionQL best responses on hide-and-seek, a few minutes on 2 CPU cores, with the
# rule the benchmarks recommend (docs/guide/fictitious_play.md, "The averaging rules and the Nash meta-solver").
DEFAULT_EXPERIMENT = {
    "game": "hide_and_seek",
    "algo": "diffusion_ql",
    "hyperparams": {"learning_starts": 100, "policy_kwargs": "dict(net_arch=[64, 64])"},
    "n_iterations": 5,
    "br_timesteps": 600,
    "weighting": "nash",
    "update": "alternating",
    "deterministic_members": True,
    "eval_episodes": 50,
    "seeds": [0],
}
DEFAULT_RULE = (
    "rule: weighting nash, pure members, alternating updates, the one the benchmarks recommend: it converges in the "
    "fewest iterations on the one-shot games (docs/guide/fictitious_play.md, 'The averaging rules')"
)
"""The line ``sb3-difffp fp`` prints before the default experiment: which rule it runs, and why."""

__all__ = [
    "ALGOS",
    "DEFAULT_EXPERIMENT",
    "DEFAULT_RULE",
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
