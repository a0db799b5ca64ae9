"""
Reading results folders, head-to-head tournaments of their average policies (the paper's Table 1), and plots.
Their exploitability on one scale (Eq. 3 with one scoring learner) is computed in
:mod:`~sb3_difffp.experiments.scoring`.

A *run* is a results folder written by :func:`~sb3_difffp.experiments.config.run_experiment` (``config.yml`` and
``seed<k>/``), or one of its seed folders.
"""

import csv
import io
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from sb3_difffp.common.validation import is_int
from sb3_difffp.experiments.config import ExperimentConfig, load_config
from sb3_difffp.experiments.scoring import mean_and_standard_error, score_runs, scores_markdown
from sb3_difffp.fictitious_play.evaluation import play_games
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.run_directory import CONFIG_FILE, HISTORY_FILE, ExperimentDirectory, RunDirectory

# Scoring saved runs by Eq. 3 lives in scoring.py; its functions are part of this module's interface too.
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


@dataclass
class Run:
    """One results folder: its name, config, and seed folders (each a FictitiousPlay save_dir)."""

    name: str
    config: ExperimentConfig
    seed_dirs: list[Path]

    def histories(self) -> list[list[dict[str, Any]]]:
        """The history of every seed that has completed at least one iteration."""
        found = [RunDirectory(seed_dir).read_history() for seed_dir in self.seed_dirs]
        return [history for history in found if history]

    def average_policy(self, seed_dir: Path, agent: str, seed: int, n_best_responses: int | None = None) -> MixturePolicy:
        """The average strategy of ``agent`` in one seed folder, now or after ``n_best_responses`` iterations."""
        pool = CheckpointPool.load(RunDirectory(seed_dir).pool(agent))
        return pool.mixture(seed=seed, n_best_responses=n_best_responses)


def load_run(path: str | os.PathLike, name: str | None = None) -> Run:
    """
    A run from its results folder or one seed folder of it.

    :raises FileNotFoundError: if neither the folder nor its parent holds a ``config.yml``, or no seed has a pool
    """
    path = Path(path)
    found = ExperimentDirectory.of(path)
    if found is None:
        raise FileNotFoundError(f"{path} is not a results folder: no {CONFIG_FILE} in it or above it (see `sb3-difffp fp`).")
    experiment, runs = found
    root, seed_dirs = experiment.path, [run.path for run in runs]
    if not seed_dirs:
        raise FileNotFoundError(f"{path} has no seed folder with pools yet: has `sb3-difffp fp` run on it?")
    label = name or (root.name if root == path else f"{root.name}/{path.name}")
    return Run(label, load_config(root / CONFIG_FILE), seed_dirs)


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


def tournament(
    runs: list[Run],
    n_games: int = 100,
    seed: int = 0,
    deterministic: bool = False,
    env_kwargs: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """
    Head-to-head games of the runs' final average policies, every ordered pair of distinct runs, so each run plays
    both roles. Games are spread over the runs' seeds in turn (game g pairs seed ``g mod m`` of one run with seed
    ``g mod n`` of the other). The outcome is the game's own (``info["outcome"]``), or by the higher return for a
    game without outcomes.

    :param env_kwargs: play a variant of the runs' game: these env_kwargs replace theirs (e.g. ``{"track": "oval"}``
        for racing on a track none of them trained on), see :func:`game_variant`
    :return: one row per pairing: first, second (run names), games, first_wins, second_wins, draws
    """
    if len(runs) < 2:
        raise ValueError(f"A tournament needs at least two runs, got {len(runs)}.")
    games = {(run.config.game, json.dumps(run.config.env_kwargs, sort_keys=True)) for run in runs}
    if len(games) != 1:
        raise ValueError(f"All runs of a tournament must play the same game with the same env_kwargs, got {sorted(games)}.")
    if not is_int(n_games, 1):
        raise ValueError(f"n_games must be an integer >= 1, got {n_games!r}.")
    env_fn = game_variant(runs[0].config, env_kwargs) if env_kwargs else runs[0].config.env_fn()
    first_agent, second_agent = env_fn().possible_agents
    rows = []
    for i, first in enumerate(runs):
        for j, second in enumerate(runs):
            if i == j:
                continue
            counts = {"win": 0, "loss": 0, "draw": 0}
            pairs: dict[tuple[int, int], int] = {}
            for g in range(n_games):
                key = (g % len(first.seed_dirs), g % len(second.seed_dirs))
                pairs[key] = pairs.get(key, 0) + 1
            for (a, b), n in sorted(pairs.items()):
                # Each pairing plays its own episodes: the same seeds for both orders of the same two runs.
                game_seed = seed + 1000 * (a * len(second.seed_dirs) + b)
                policies = {
                    first_agent: first.average_policy(first.seed_dirs[a], first_agent, game_seed),
                    second_agent: second.average_policy(second.seed_dirs[b], second_agent, game_seed + 1),
                }
                returns, outcomes = play_games(env_fn, policies, n, seed=game_seed, deterministic=deterministic)
                for e in range(n):
                    outcome = outcomes[first_agent][e]
                    if outcome not in counts:
                        difference = returns[first_agent][e] - returns[second_agent][e]
                        outcome = "win" if difference > 0 else "loss" if difference < 0 else "draw"
                    counts[outcome] += 1
            rows.append(
                {
                    "first": first.name,
                    "second": second.name,
                    "first_agent": first_agent,
                    "second_agent": second_agent,
                    "games": n_games,
                    "first_wins": counts["win"],
                    "second_wins": counts["loss"],
                    "draws": counts["draw"],
                }
            )
    return rows


def tournament_markdown(rows: list[dict[str, Any]]) -> str:
    """Table 1's layout: one line per pairing, the first player's and second player's wins, and draws."""
    first, second = rows[0]["first_agent"], rows[0]["second_agent"]
    lines = [
        f"| {first} | {second} | {first} wins | {second} wins | draws |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(f"| {row['first']} | {row['second']} | {row['first_wins']} | {row['second_wins']} | {row['draws']} |")
    return "\n".join(lines) + "\n"


def tournament_csv(rows: list[dict[str, Any]]) -> str:
    """The tournament's rows as CSV."""
    return rows_csv(rows)


def rows_csv(rows: list[dict[str, Any]]) -> str:
    """Rows of dicts with the same keys, as CSV."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


# ------------------------------------------------------------------------------------------------------------------
# Plots


def _figure(n_panels: int, panel_size: tuple[float, float]) -> tuple[Any, Any]:
    """
    A matplotlib Figure with ``n_panels`` axes side by side, made without pyplot, so that no backend is switched
    (a notebook keeps its inline plots) and nothing needs a display.
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise ImportError("Plots need matplotlib: pip install matplotlib (it comes with 'sb3-difffp[games]').") from error
    figure = Figure(figsize=(panel_size[0] * n_panels, panel_size[1]))
    return figure, figure.subplots(1, n_panels, squeeze=False)


def _iteration_axis(axis: Any) -> None:
    """Iterations are whole numbers: no ticks at 1.5."""
    from matplotlib.ticker import MaxNLocator

    axis.set_xlabel("fictitious-play iteration")
    axis.xaxis.set_major_locator(MaxNLocator(integer=True))


def curves(run: Run, key: str) -> np.ndarray:
    """``key`` per iteration for every seed, shape (seeds, iterations), cut to the shortest history."""
    histories = [h for h in run.histories() if key in h[0]]
    if not histories:
        return np.zeros((0, 0))
    n = min(len(h) for h in histories)
    return np.array([[record[key] for record in h[:n]] for h in histories], dtype=np.float64)


def plot_exploitability(runs: list[Run], path: str | os.PathLike) -> Path:
    """Exploitability (Eq. 3) per iteration, mean and standard error across seeds; exact NashConv beside it if known."""
    keys = [("exploitability", "exploitability (Eq. 3, own best responses)")]
    if any(curves(run, "nash_conv").size for run in runs):
        keys.append(("nash_conv", "exact NashConv (grid)"))
    figure, axes = _figure(len(keys), (6, 4))
    for axis, (key, title) in zip(axes[0], keys):
        for run in runs:
            values = curves(run, key)
            if not values.size:
                continue
            mean, se = mean_and_standard_error(values)
            iterations = np.arange(1, len(mean) + 1)
            axis.plot(iterations, mean, marker="o", label=f"{run.name} ({len(values)} seeds)")
            axis.fill_between(iterations, mean - se, mean + se, alpha=0.25)
        _iteration_axis(axis)
        axis.set_title(title + ", mean ± s.e.")
        axis.legend()
    return _save(figure, path)


def plot_normalised_returns(runs: list[Run], path: str | os.PathLike) -> Path:
    """
    Each player's return of its average policy against the other's, per iteration, normalised per game to [0, 1]
    by the lowest and highest episodic return seen across all methods and iterations (average policies and best
    responses alike).
    """
    agents = list(runs[0].config.env_fn()().possible_agents)
    figure, axes = _figure(len(agents), (6, 4))
    for axis, agent in zip(axes[0], agents):
        seen = [curves(run, f"{agent}/{kind}") for run in runs for kind in ("average_return", "best_response_return")]
        seen = [values for values in seen if values.size]
        low, high = min(v.min() for v in seen), max(v.max() for v in seen)
        scale = high - low if high > low else 1.0
        for run in runs:
            values = curves(run, f"{agent}/average_return")
            if not values.size:
                continue
            mean, se = mean_and_standard_error((values - low) / scale)
            iterations = np.arange(1, len(mean) + 1)
            axis.plot(iterations, mean, marker="o", label=run.name)
            axis.fill_between(iterations, mean - se, mean + se, alpha=0.25)
        axis.set_title(f"{agent}: normalised return of the average policy")
        _iteration_axis(axis)
        axis.set_ylabel(f"(return - {low:.3g}) / {scale:.3g}")
        axis.legend()
    figure.suptitle("Normalised by the lowest and highest episodic return seen across all methods and iterations", fontsize=9)
    return _save(figure, path)


def episode_infos(env: ParallelEnv, policies: dict[str, Any], seed: int) -> list[dict[str, dict[str, Any]]]:
    """
    One episode of ``policies`` (SB3's ``predict``; a MixturePolicy draws its member as the episode starts), one
    observation at a time.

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
                observations[agent][None], state=states[agent], episode_start=np.array([start])
            )
            actions[agent] = action[0]
        start = False
        observations, _, _, _, infos = env.step(actions)
        steps.append(infos)
    return steps


def trajectory(run: Run, n_best_responses: int, seed: int = 0, seed_dir: Path | None = None) -> dict[str, np.ndarray]:
    """
    One episode of both players' average policies as they were after ``n_best_responses`` iterations, with the
    positions the game reports in ``info[agent]["position"]`` (the racing cars' x, y).

    :return: agent name -> positions, shape (steps + 1, 2)
    """
    env = run.config.env_fn()()
    agents = list(env.possible_agents)
    _, infos = env.reset(seed=seed)
    if not all("position" in infos.get(agent, {}) for agent in agents):
        raise ValueError(f"Game {run.config.game!r} reports no positions in its infos: trajectories are for racing.")
    seed_dir = run.seed_dirs[0] if seed_dir is None else seed_dir
    policies = {agent: run.average_policy(seed_dir, agent, seed + i, n_best_responses) for i, agent in enumerate(agents)}
    steps = episode_infos(env, policies, seed)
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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    figure.savefig(tmp, dpi=100)
    os.replace(tmp, path)
    return path
