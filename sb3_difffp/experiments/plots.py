"""
Plots of runs: exploitability and normalised returns per iteration, and races of the average policies (Fig. 1).
Figures are made without pyplot, so that no backend is switched and nothing needs a display.
"""

import io
import os
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.common.io import DamagedFileError, quote, write_atomically
from sb3_difffp.common.validation import is_finite_number
from sb3_difffp.experiments.runs import Run
from sb3_difffp.experiments.scoring import mean_and_standard_error
from sb3_difffp.fictitious_play.history import cancel, player_terms
from sb3_difffp.store.run_directory import RunDirectory


def _figure(n_panels: int, panel_size: tuple[float, float]) -> tuple[Any, Any]:
    """
    A matplotlib Figure with ``n_panels`` axes side by side, made without pyplot, so that no backend is switched
    (a notebook keeps its inline plots) and nothing needs a display.
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise ImportError("Plots need matplotlib (a dependency of sb3-difffp): pip install matplotlib") from error
    figure = Figure(figsize=(panel_size[0] * n_panels, panel_size[1]))
    return figure, figure.subplots(1, n_panels, squeeze=False)


def _iteration_axis(axis: Any) -> None:
    """Iterations are whole numbers: no ticks at 1.5."""
    from matplotlib.ticker import MaxNLocator

    axis.set_xlabel("fictitious-play iteration")
    axis.xaxis.set_major_locator(MaxNLocator(integer=True))


# The values a plot draws: these keys, and each player's returns.
DRAWN_KEYS = ("exploitability", "nash_conv")
DRAWN_PLAYER_KEYS = ("/average_return", "/best_response_return")


def check_drawable(history: list[dict[str, Any]], where: str) -> None:
    """
    Refuse a history that a plot cannot draw as it stands: the k-th record must be iteration k (an integer: the x
    axis), and every value drawn (:data:`DRAWN_KEYS`, each player's returns) that the first record holds, every record
    must hold as a finite number (NaN or an infinity would be drawn as a gap, or stretch the axis and the normalisation
    to nothing). A run writes its history with finite numbers only: anything else is a damaged or edited file.

    :param history: the records of one seed
    :param where: its file, for the message
    :raises DamagedFileError: naming the file, the record and the entry
    """
    drawn = [key for key in history[0] if key in DRAWN_KEYS or key.endswith(DRAWN_PLAYER_KEYS)] if history else []
    for position, record in enumerate(history, start=1):
        iteration = record.get("iteration")
        if type(iteration) is not int or iteration != position:  # JSON's integers are ints; 1.0, true or "1" are not
            raise DamagedFileError(
                f"{where}: record {position} has iteration {quote(iteration)}: the records are iterations 1, 2, ... in "
                "order, one integer each."
            )
        for key in drawn:
            value = record.get(key)
            if not is_finite_number(value):
                what = "no entry" if key not in record else f"the entry {quote(value)}"
                raise DamagedFileError(
                    f"{where}: record {position} (iteration {iteration}) has {what} for {key!r}: a finite number is drawn."
                )


def _histories(run: Run) -> list[tuple[str, list[dict[str, Any]]]]:
    """Every seed's history with the file it was read from (a run given by its histories alone: its name and seed)."""
    seed_dirs = getattr(run, "seed_dirs", None)
    if seed_dirs is None:
        return [(f"{run.name} (seed {i})", history) for i, history in enumerate(run.histories())]
    return [(str(RunDirectory(seed_dir).history_file), RunDirectory(seed_dir).read_history()) for seed_dir in seed_dirs]


def curves(run: Run, key: str) -> np.ndarray:
    """``key`` per iteration for every seed, shape (seeds, iterations), cut to the shortest history."""
    histories = [h for h in run.histories() if key in h[0]]
    if not histories:
        return np.zeros((0, 0))
    n = min(len(h) for h in histories)
    return np.array([[record[key] for record in h[:n]] for h in histories], dtype=np.float64)


def check_finished(runs: list[Run]) -> None:
    """
    Refuse runs of which none has finished an iteration (there is nothing to plot), and a history a plot cannot draw
    (:func:`check_drawable`), before anything is drawn.

    :raises ValueError: naming the runs, or the file
    """
    finished, read = False, []
    for run in runs:
        for where, history in _histories(run):
            check_drawable(history, where)
            finished, read = finished or bool(history), [*read, str(where)]
    if not finished:
        names = ", ".join(run.name for run in runs)
        files = ", ".join(read[:3]) + (f" and {len(read) - 3} more" if len(read) > 3 else "")
        raise ValueError(
            f"{names}: no finished iteration yet in {files or 'its history'}, nothing to plot (an iteration is recorded "
            "in history.json once it completes: run `sb3-difffp fp` on it, or wait for its first iteration)."
        )


def seeds_label(n_seeds: int) -> str:
    """``"1 seed"``, ``"3 seeds, mean ± s.e."``: what a run's curve is, in its legend entry."""
    return "1 seed" if n_seeds == 1 else f"{n_seeds} seeds, mean ± s.e."


def _curve(axis: Any, run: Run, values: np.ndarray, what: str = "") -> None:
    """
    A run's curve across seeds: the mean, and a band of one standard error where there are several seeds.

    :param what: what of the run it is, after its name in the legend (a player's)
    """
    mean, se = mean_and_standard_error(values)
    iterations = np.arange(1, len(mean) + 1)
    axis.plot(iterations, mean, marker="o", label=f"{run.name}{' ' + what if what else ''} ({seeds_label(len(values))})")
    if len(values) > 1:
        axis.fill_between(iterations, mean - se, mean + se, alpha=0.25, color=axis.lines[-1].get_color())


EXACT_TITLE = "exact NashConv of the average after each iteration (grid)"
BOUND_TITLE = "exploitability: a learned lower bound\n(Eq. 3 by each iteration's own best responses)"
TERMS_TITLE = "each player's term of Eq. 3 (learned)\nof opposite signs, which cancel in the sum"
ALTERNATING_NOTE = (
    "With alternating updates ({runs}) the second player's best response is trained against the first player's next "
    "average, not the one it is scored against: its term is a looser lower bound still."
)


def cancelling_terms(run: Run) -> dict[str, np.ndarray]:
    """
    Each player's term of Eq. 3 per iteration (across seeds, as :func:`curves`), if at some iteration their means have
    opposite signs (their sum then hides both); else nothing.
    """
    histories = run.histories()
    agents = list(player_terms(histories[0][0])) if histories and histories[0] else []
    terms = {agent: curves(run, f"{agent}/exploitability") for agent in agents}
    means = {agent: mean_and_standard_error(values)[0] for agent, values in terms.items() if values.size}
    if len(means) < 2 or not any(cancel({a: m[i] for a, m in means.items()}) for i in range(min(map(len, means.values())))):
        return {}
    return terms


def exploitability_figure(runs: list[Run]) -> Any:
    """
    Per iteration, the mean across seeds with one standard error (no band for one seed): the exact NashConv first
    where the game has one, then Eq. 3 by the run's own best responses, a learned lower bound, and, where the players'
    terms cancel in it, each player's term.
    """
    check_finished(runs)
    panels: list[tuple[str, str, list[tuple[Run, np.ndarray, str]]]] = []
    if any(curves(run, "nash_conv").size for run in runs):
        panels.append((EXACT_TITLE, "NashConv", [(run, curves(run, "nash_conv"), "") for run in runs]))
    panels.append((BOUND_TITLE, "exploitability (lower bound)", [(run, curves(run, "exploitability"), "") for run in runs]))
    terms = [(run, values, agent) for run in runs for agent, values in cancelling_terms(run).items()]
    if terms:
        panels.append((TERMS_TITLE, "a player's exploitability (lower bound)", terms))
    figure, axes = _figure(len(panels), (6, 4))
    for axis, (title, label, drawn) in zip(axes[0], panels):
        for run, values, what in drawn:
            if values.size:
                _curve(axis, run, values, what)
        _iteration_axis(axis)
        axis.set_title(title)
        axis.set_ylabel(label)
        axis.legend()
    alternating = [run.name for run in runs if getattr(run.config, "update", None) == "alternating"]
    if alternating:
        figure.suptitle(ALTERNATING_NOTE.format(runs=", ".join(alternating)), fontsize=9)
    return figure


def plot_exploitability(runs: list[Run], path: str | os.PathLike) -> Path:
    """:func:`exploitability_figure` as a PNG at ``path``."""
    return _save(exploitability_figure(runs), path)


def normalised_returns_figure(runs: list[Run]) -> Any:
    """
    Each player's return of its average policy against the other's, per iteration, normalised per game to [0, 1]
    by the lowest and highest episodic return seen across all methods and iterations (average policies and best
    responses alike); the mean across seeds with one standard error (no band for one seed).
    """
    check_finished(runs)
    agents = list(runs[0].config.env_fn()().possible_agents)
    figure, axes = _figure(len(agents), (6, 4))
    for axis, agent in zip(axes[0], agents):
        seen = [curves(run, f"{agent}/{kind}") for run in runs for kind in ("average_return", "best_response_return")]
        seen = [values for values in seen if values.size]
        low, high = min(v.min() for v in seen), max(v.max() for v in seen)
        scale = high - low if high > low else 1.0
        for run in runs:
            values = curves(run, f"{agent}/average_return")
            if values.size:
                _curve(axis, run, (values - low) / scale)
        axis.set_title(f"{agent}: return of the average policy")
        _iteration_axis(axis)
        axis.set_ylabel(f"normalised return\n(0 = lowest seen, {low:.3g}; 1 = highest, {high:.3g})")
        axis.legend()
    figure.suptitle(
        "Normalised per player by the lowest and highest episodic return seen across all methods and iterations", fontsize=9
    )
    return figure


def plot_normalised_returns(runs: list[Run], path: str | os.PathLike) -> Path:
    """:func:`normalised_returns_figure` as a PNG at ``path``."""
    return _save(normalised_returns_figure(runs), path)


def episode_infos(
    env: ParallelEnv, policies: dict[str, Any], seed: int, deterministic: bool = False
) -> list[dict[str, dict[str, Any]]]:
    """
    One episode of ``policies`` (SB3's ``predict``; a MixturePolicy draws its member as the episode starts), one
    observation at a time.

    :param deterministic: passed to every ``predict`` (a run's ``deterministic_members``: its members' own play)
    :return: the infos of the reset and of every step
    """
    observations, infos = env.reset(seed=seed)
    steps = [infos]
    states = dict.fromkeys(env.possible_agents)
    start = True
    while env.agents:
        actions = {}
        for agent in env.agents:
            action, states[agent] = policies[agent].predict(
                observations[agent][None], state=states[agent], episode_start=np.array([start]), deterministic=deterministic
            )
            actions[agent] = action[0]
        start = False
        observations, _, _, _, infos = env.step(actions)
        steps.append(infos)
    return steps


def trajectory(run: Run, n_best_responses: int, seed: int = 0, seed_dir: Path | None = None) -> dict[str, np.ndarray]:
    """
    One episode of both players' average policies as they were after ``n_best_responses`` iterations, with the
    positions the game reports in ``info[agent]["position"]`` (the racing cars' x, y). The members play as they did
    in the run (its ``deterministic_members``).

    :return: agent name -> positions, shape (steps + 1, 2)
    """
    env = run.config.env_fn()()
    agents = list(env.possible_agents)
    _, infos = env.reset(seed=seed)
    if not all("position" in infos.get(agent, {}) for agent in agents):
        raise ValueError(f"Game {run.config.game!r} reports no positions in its infos: trajectories are for racing.")
    seed_dir = run.seed_dirs[0] if seed_dir is None else seed_dir
    policies = {agent: run.average_policy(seed_dir, agent, seed + i, n_best_responses) for i, agent in enumerate(agents)}
    steps = episode_infos(env, policies, seed, run.config.deterministic_members)
    env.close()
    return {agent: np.array([infos[agent]["position"] for infos in steps], dtype=np.float64) for agent in agents}


def plot_trajectories(run: Run, iterations: list[int], path: str | os.PathLike, seed: int = 0) -> Path:
    """
    Fig. 1's view: one race of the average policies of each chosen iteration, drawn over the track's reference lane,
    with each car's start (dot) and end (cross).
    """
    env = run.config.env_fn()()
    track = getattr(env, "track", None)
    # The reference lane, sampled every metre; the panels take the track's proportions.
    centres = (
        [
            np.array([lane.position(s, 0.0) for s in np.linspace(0.0, length, max(2, int(length)))])
            for lane, length in zip(track.reference, track.lengths)
        ]
        if track is not None
        else []
    )
    aspect = 1.0
    if centres:
        extent = np.ptp(np.concatenate(centres), axis=0)
        aspect = float(np.clip(extent[1] / max(extent[0], 1e-6), 0.3, 2.0))
    figure, axes = _figure(len(iterations), (6, 6 * aspect + 1))
    for axis, k in zip(axes[0], iterations):
        for centre in centres:
            axis.plot(centre[:, 0], centre[:, 1], color="0.8", linewidth=6, zorder=0)
        paths = trajectory(run, k, seed)
        for agent, points in paths.items():
            axis.plot(points[:, 0], points[:, 1], label=agent)
            colour = axis.lines[-1].get_color()
            axis.plot(points[0, 0], points[0, 1], "o", color=colour)  # start
            axis.plot(points[-1, 0], points[-1, 1], "x", color=colour, markersize=9)  # where the race ended
        steps = max(len(points) for points in paths.values()) - 1
        axis.set_title(f"{run.name}: iteration {k}, {steps} steps")
        axis.set_aspect("equal")
        axis.legend()
    env.close()
    return _save(figure, path)


def _save(figure: Any, path: str | os.PathLike) -> Path:
    """The figure as a PNG at ``path``, written atomically (the format comes from the name, so it is given here)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=100, format="png")
    write_atomically(path, buffer.getvalue())
    return path
