"""
The experiments' readers in one import, as before they were split by job: :mod:`~sb3_difffp.experiments.runs`
(results folders), :mod:`~sb3_difffp.experiments.tournament` (Table 1), :mod:`~sb3_difffp.experiments.scoring`
(Eq. 3 on one scale) and :mod:`~sb3_difffp.experiments.plots`.
"""

from sb3_difffp.experiments.plots import (
    curves,
    episode_infos,
    plot_exploitability,
    plot_normalised_returns,
    plot_trajectories,
    trajectory,
)
from sb3_difffp.experiments.runs import Run, game_variant, load_run, rows_csv
from sb3_difffp.experiments.scoring import mean_and_standard_error, score_runs, scores_markdown
from sb3_difffp.experiments.tournament import tournament, tournament_csv, tournament_markdown
from sb3_difffp.store.layout import HISTORY_FILE

__all__ = [
    "HISTORY_FILE",
    "Run",
    "curves",
    "episode_infos",
    "game_variant",
    "load_run",
    "mean_and_standard_error",
    "plot_exploitability",
    "plot_normalised_returns",
    "plot_trajectories",
    "rows_csv",
    "score_runs",
    "scores_markdown",
    "tournament",
    "tournament_csv",
    "tournament_markdown",
    "trajectory",
]
