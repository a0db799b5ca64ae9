"""
The learning suite's figures (``benchmarks/learning.py report --figures FOLDER``): each evaluation mode's performance
profile of the final normalised scores and the IQM of the scores against the fraction of each task's budget, with
rliable's stratified-bootstrap 95 % intervals. Kept apart from ``suite_results`` for matplotlib, which only they need.
"""

from pathlib import Path
from typing import Any

import numpy as np
from suite_results import MODES, Scale, Selection, aggregate_intervals, score_matrix


def draw_figures(selections: dict[str, Selection], scale: Scale, folder: Path, reps: int) -> list[Path]:
    """Each mode's performance profile (final scores) and IQM of the scores against the fraction of the budget."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    fractions = np.linspace(0.1, 1.0, 10)
    for mode in MODES:
        tasks = scale.tasks(mode)
        matrices = {name: score_matrix(selection, scale, mode, tasks) for name, selection in selections.items()}
        matrices = {name: matrix for name, matrix in matrices.items() if matrix is not None}
        if not matrices:
            continue
        taus = np.linspace(0.0, 2.0, 81)
        profiles, profile_cis = rly.create_performance_profile(matrices, taus, reps=reps)
        fig, ax = plt.subplots(figsize=(6, 4))
        plot_utils.plot_performance_profiles(profiles, taus, performance_profile_cis=profile_cis, ax=ax)
        ax.set_title(f"performance profile, {mode} evaluation ({', '.join(tasks)})", fontsize=8)
        ax.legend(list(profiles), fontsize=8)
        written.append(_save(fig, folder / f"performance_profile_{mode}.png"))
        fig, ax = plt.subplots(figsize=(6, 4))
        for name, selection in selections.items():
            points = []
            for fraction in fractions:
                # Pendulum is evaluated at quarters of its budget: at the other fractions it sits out.
                present = [env for env in tasks if round(scale.budgets[env] * fraction) % 5_000 == 0]
                matrix = score_matrix(selection, scale, mode, present, fraction)
                if matrix is not None:
                    points.append((fraction, *aggregate_intervals(matrix, reps // 5)[0]))
            if points:
                x, y, low, high = (np.array(column) for column in zip(*points))
                ax.plot(x, y, marker="o", label=name)
                ax.fill_between(x, low, high, alpha=0.15)
        ax.set_xlabel("fraction of each task's budget (MuJoCo 50k steps, Pendulum 20k)")
        ax.set_ylabel("IQM of the normalised score")
        ax.set_title(f"IQM against steps, {mode} evaluation, 95 % stratified bootstrap", fontsize=8)
        ax.legend(fontsize=8)
        written.append(_save(fig, folder / f"iqm_steps_{mode}.png"))
    return written


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
