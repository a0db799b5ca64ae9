"""
The paper's claims measured again (benchmarks/studies/6_mpe_adversary.md-§7): convergence speed as ratios of environment steps
with bootstrap intervals, and the study's figures (exploitability curves by one common scorer, win rates with their
intervals, lap times per iteration).

    # env steps to NashConv 0.15 (one-shot games) and to a common-scorer exploitability of 1.0 (MPE-adversary)
    python benchmarks/paper_study.py speed --one-shot benchmarks/logs/fp_one_shot_defaults.json=800 \\
        benchmarks/logs/fp_one_shot_br400.json=400 --one-shot-level 0.15 \\
        --scores benchmarks/logs/table1/scores/exploitability.csv --scores-level 1.0 --br-timesteps 10000
    python benchmarks/paper_study.py curves benchmarks/logs/table1/scores/exploitability.csv \\
        --out benchmarks/figures/table1/exploitability_common_scorer.png
    python benchmarks/paper_study.py wins benchmarks/logs/table1/tournament/tournament.csv \\
        --paper diffusion_ql:sac=79/10 diffusion_ql:td3=75/11 diffusion_ql:qsm=75/12 \\
        sac:diffusion_ql=62/16 td3:diffusion_ql=50/18 qsm:diffusion_ql=63/27 \\
        --out benchmarks/figures/table1/win_rates.png
    python benchmarks/paper_study.py laps benchmarks/logs/racing/races.json --out benchmarks/figures/racing/laps.png
    python benchmarks/paper_study.py edge benchmarks/logs/racing/tournament/games.csv --run diffusion_ql

Speed: for each learner the rule (of those in the curves file) that reaches the level in the fewest mean steps is its
best rule; a seed that never reaches the level counts the steps of one more iteration (a lower bound, marked ">=").
The ratio is a baseline's mean steps over DiffusionQL's, and its interval a bootstrap over each learner's seeds
drawn independently (the runs share no seeds' randomness).
"""

import argparse
import csv
import gzip
import json
import zlib
from pathlib import Path

import harness
import numpy as np

from sb3_difffp.experiments.runs import split_run_spec

RESAMPLES = 10_000


def steps_to_level(curve: list[float], steps_per_iteration: float, level: float) -> tuple[float, bool]:
    """Environment steps until the curve first falls under ``level`` (both players' best responses), and whether it did."""
    below = np.flatnonzero(np.asarray(curve) < level)
    if len(below):
        return steps_per_iteration * (below[0] + 1), True
    return steps_per_iteration * (len(curve) + 1), False  # censored: at least one more iteration


def resampled_means(rng: np.random.Generator, values: np.ndarray) -> np.ndarray:
    """The means of ``RESAMPLES`` bootstrap draws of ``values`` (its seeds, with replacement)."""
    return rng.choice(values, size=(RESAMPLES, len(values))).mean(axis=1)


def ratio_interval(baseline: np.ndarray, learner: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """mean(baseline) / mean(learner), and the 95 % percentile interval of a bootstrap over each one's seeds."""
    rng = np.random.default_rng(seed)
    b = resampled_means(rng, baseline)
    a = resampled_means(rng, learner)
    low, high = np.percentile(b / a, [2.5, 97.5])
    return float(baseline.mean() / learner.mean()), float(low), float(high)


def difference_interval(learner: np.ndarray, baseline: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """mean(learner) - mean(baseline), and the 95 % percentile interval of a bootstrap over each one's seeds."""
    rng = np.random.default_rng(seed)
    a = resampled_means(rng, learner)
    b = resampled_means(rng, baseline)
    low, high = np.percentile(a - b, [2.5, 97.5])
    return float(learner.mean() - baseline.mean()), float(low), float(high)


def best_rules(curves: dict[str, dict[str, list[float]]], steps_per_iteration: float, level: float) -> dict[str, tuple]:
    """Per learner (the name's part before the first "_"), its rule with the fewest mean steps to ``level``."""
    best: dict[str, tuple] = {}
    for name, seeds in curves.items():
        learner = name.split("_")[0]
        found = [steps_to_level(curve, steps_per_iteration, level) for curve in seeds.values()]
        steps = np.array([s for s, _ in found])
        if learner not in best or steps.mean() < best[learner][1].mean():
            best[learner] = (name, steps, sum(reached for _, reached in found))
    return best


def speed_rows(best: dict[str, tuple], where: str, learner: str = "DiffusionQL") -> list[dict]:
    rows = []
    if learner not in best:
        raise SystemExit(f"{where}: no {learner} run among {sorted(best)}: the ratios are {learner}'s.")
    name, steps, reached = best[learner]
    for other, (other_name, other_steps, other_reached) in best.items():
        if other == learner:
            continue
        ratio, low, high = ratio_interval(other_steps, steps)
        rows.append(
            {
                "where": where,
                "baseline": other_name,
                "baseline_steps": float(other_steps.mean()),
                "baseline_reached": f"{other_reached}/{len(other_steps)}",
                "learner": name,
                "learner_steps": float(steps.mean()),
                "learner_reached": f"{reached}/{len(steps)}",
                "ratio": ratio,
                "low": low,
                "high": high,
                # A baseline seed that never reached the level makes the ratio a lower bound; a learner's, an upper one.
                "bound": ">=" if other_reached < len(other_steps) else "<=" if reached < len(steps) else "",
            }
        )
    return rows


def read_scores(path: Path) -> dict[str, dict[int, dict[int, float]]]:
    """run -> seed -> iterations done -> exploitability, from an ``exploitability.csv``."""
    scores: dict[str, dict[int, dict[int, float]]] = {}
    with open(path) as file:
        for row in csv.DictReader(file):
            scores.setdefault(row["run"], {}).setdefault(int(row["seed"]), {})[int(row["n_best_responses"])] = float(
                row["exploitability"]
            )
    return scores


def speed(args: argparse.Namespace) -> None:
    rows = []
    # Curves files of one budget are one study: each learner's best rule is chosen among all their rules.
    budgets: dict[int, dict[str, dict]] = {}
    for item in args.one_shot or []:
        path, br_timesteps = item.rsplit("=", 1)
        for game, curves in json.loads(Path(path).read_text())["curves"].items():
            budgets.setdefault(int(br_timesteps), {}).setdefault(game, {}).update(curves)
    for br_timesteps, games in budgets.items():
        for game, curves in games.items():
            rows += speed_rows(best_rules(curves, 2 * br_timesteps, args.one_shot_level), f"{game}, {br_timesteps} steps")
    for path in args.scores or []:
        scores = read_scores(Path(path))
        names = {"diffusion_ql": "DiffusionQL", "qsm": "QSM", "sac": "SAC", "td3": "TD3"}
        best = {}
        for run, seeds in scores.items():
            iterations = sorted(next(iter(seeds.values())))
            steps, reached = [], 0
            for by_iteration in seeds.values():
                below = [k for k in iterations if by_iteration[k] < args.scores_level]
                steps.append(2 * args.br_timesteps * (below[0] if below else iterations[-1] + 1))
                reached += bool(below)
            best[names.get(run, run)] = (run, np.array(steps, dtype=float), reached)
        rows += speed_rows(best, Path(path).parent.parent.name)
    print("| where | baseline (best rule) | its env steps | DiffusionQL (best rule) | its env steps | ratio [95 % interval] |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(
            f"| {row['where']} | {row['baseline']} | {row['baseline_steps']:.0f} ({row['baseline_reached']} seeds) | "
            f"{row['learner']} | {row['learner_steps']:.0f} ({row['learner_reached']} seeds) | "
            f"{row['bound']}{row['ratio']:.2f} [{row['low']:.2f}, {row['high']:.2f}] |"
        )
    if args.out:
        harness.write_record(args.out, rows, indent=1, newline=True)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(figure, out: str) -> None:
    figure.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=120, bbox_inches="tight")
    print("written to", out)


def curves(args: argparse.Namespace) -> None:
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(6, 4))
    scores, styles = {}, {}
    for index, spec in enumerate(args.scores):
        # TAG=FILE names that file's runs RUN_TAG: two studies' files name their runs alike. One colour per run of
        # the files, one line style per file.
        tag, path = split_run_spec(spec)
        for run, seeds in read_scores(Path(path)).items():
            name = f"{run}_{tag}" if tag else run
            scores[name], styles[name] = seeds, (run, ("-", "--", ":", "-.")[index % 4])
    colours = {run: f"C{i}" for i, run in enumerate(dict.fromkeys(run for run, _ in styles.values()))}
    for run, seeds in scores.items():
        iterations = sorted(set.intersection(*(set(s) for s in seeds.values())))
        values = np.array([[s[k] for k in iterations] for s in seeds.values()])
        mean, se = harness.mean_and_se(values)
        base, linestyle = styles[run]
        axis.errorbar(
            iterations,
            mean,
            yerr=se,
            marker="o",
            capsize=3,
            color=colours[base],
            linestyle=linestyle,
            label=f"{run} ({len(values)} seeds)",
        )
    axis.axhline(0.0, color="grey", linewidth=0.8)
    axis.set_xlabel("iteration")
    axis.set_ylabel("exploitability (Eq. 3), common SAC scorer")
    if len(scores) > 4:  # many curves: the legend beside the axes, not over them
        axis.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        axis.legend()
    _save(figure, args.out)
    if args.run:
        print_differences(scores, args.run)


def print_differences(scores: dict[str, dict[int, dict[int, float]]], learner: str) -> None:
    """Per scored iteration, every run's mean exploitability and the learner's minus each other run's, with the
    bootstrap interval of :func:`difference_interval` (the runs' seeds drawn independently)."""
    iterations = sorted(set.intersection(*(set(s) for seeds in scores.values() for s in seeds.values())))
    others = sorted(run for run in scores if run != learner)
    print("| iteration | " + " | ".join(sorted(scores)) + " | " + " | ".join(f"{learner} - {o} [95 %]" for o in others) + " |")
    print("|---|" + "---|" * (len(scores) + len(others)))
    for k in iterations:
        values = {run: np.array([s[k] for s in seeds.values()]) for run, seeds in scores.items()}
        means = ["{:.2f} ± {:.2f}".format(*harness.mean_and_se(v)) for _, v in sorted(values.items())]
        gaps = ["{:+.2f} [{:+.2f}, {:+.2f}]".format(*difference_interval(values[learner], values[o])) for o in others]
        print(f"| {k} | " + " | ".join(means + gaps) + " |")


def wins(args: argparse.Namespace) -> None:
    """Each pairing's win rates of both sides, with their intervals, and the paper's numbers where given."""
    plt = _pyplot()
    with open(args.tournament) as file:
        rows = list(csv.DictReader(file))
    paper = {}
    for item in args.paper or []:
        pair, numbers = item.split("=")
        paper[tuple(pair.split(":"))] = [float(x) / 100 for x in numbers.split("/")]
    figure, axis = plt.subplots(figsize=(max(6, 0.6 * len(rows)), 4))
    x = np.arange(len(rows))
    for offset, side, color in ((-0.2, "first", "tab:blue"), (0.2, "second", "tab:orange")):
        rate = np.array([int(row[f"{side}_wins"]) / int(row["games"]) for row in rows])
        low = np.array([float(row[f"{side}_win_rate_low"]) for row in rows])
        high = np.array([float(row[f"{side}_win_rate_high"]) for row in rows])
        agent = rows[0][f"{side}_agent"]
        axis.bar(x + offset, rate, 0.4, yerr=[rate - low, high - rate], capsize=3, color=color, label=f"{agent} wins")
    for i, row in enumerate(rows):
        for offset, value in zip((-0.2, 0.2), paper.get((row["first"], row["second"]), [])):
            axis.plot(i + offset, value, "k_", markersize=14, markeredgewidth=2)
    axis.set_xticks(x, [f"{row['first']} vs {row['second']}" for row in rows], fontsize=7, rotation=35, ha="right")
    axis.set_ylabel("win rate, 95 % bootstrap interval")
    axis.set_ylim(0, 1)
    axis.legend(title="black bars: the paper" if paper else None)
    _save(figure, args.out)


def top_speed_lap_steps(env) -> float:
    """The fewest steps a lap of a racing env can take: all of it at top speed (the cars start at half of it, so a
    little more in practice)."""
    from sb3_difffp.envs.racing.config import POLICY_FREQUENCY

    return env.lap_length / env.max_speed * POLICY_FREQUENCY


def laps(args: argparse.Namespace) -> None:
    """
    Steps to a lap and laps completed per iteration, from benchmarks/racing_races.py's output: a figure, and the same
    numbers as a markdown table with how the races ended, summed over each run's seeds.
    """
    plt = _pyplot()
    races = json.loads(Path(args.races).read_text())
    figure, (steps_axis, share_axis) = plt.subplots(1, 2, figsize=(10, 4))
    table = []
    for run in sorted({row["run"] for row in races}):
        iterations = sorted({row["iteration"] for row in races if row["run"] == run})
        groups = {k: [row for row in races if row["run"] == run and row["iteration"] == k] for k in iterations}
        summary = {
            k: {"seeds": len(group), "races": sum(sum(row["ended_by"].values()) for row in group)}
            for k, group in groups.items()
        }
        for agent, style in (("attacker", "-o"), ("defender", "--s")):
            lap_steps, share = [], []
            for k, group in groups.items():
                # Each seed's mean over its races with a lap, weighted by those races: the mean over all of them.
                done = [
                    (row[f"{agent}_lap_steps"], row[f"{agent}_laps_completed"]) for row in group if row[f"{agent}_lap_steps"]
                ]
                laps_done = sum(count for _, count in done)
                lap_steps.append(sum(steps * count for steps, count in done) / laps_done if laps_done else np.nan)
                share.append(sum(row[f"{agent}_laps_completed"] for row in group) / summary[k]["races"])
                summary[k][agent] = (share[-1], lap_steps[-1])
            steps_axis.plot(iterations, lap_steps, style, label=f"{run} {agent}")
            share_axis.plot(iterations, share, style, label=f"{run} {agent}")
        for k, group in groups.items():
            outcomes, endings = {}, {}
            for row in group:
                for key, count in row["attacker_outcomes"].items():
                    outcomes[key] = outcomes.get(key, 0) + count
                for key, count in row["ended_by"].items():
                    endings[key] = endings.get(key, 0) + count
            table.append((run, k, summary[k], outcomes, endings))
    from sb3_difffp.envs.racing import parallel_env

    env = parallel_env(track="racetrack")
    floor = top_speed_lap_steps(env)
    env.close()
    steps_axis.axhline(floor, color="grey", linestyle=":", label=f"a lap at top speed ({floor:.0f} steps)")
    steps_axis.legend(fontsize=7)
    steps_axis.set_xlabel("iteration")
    steps_axis.set_ylabel("steps to a lap (races that completed one)")
    share_axis.set_xlabel("iteration")
    share_axis.set_ylabel("share of races with a lap completed")
    share_axis.set_ylim(0, 1)
    share_axis.legend(fontsize=7)
    _save(figure, args.out)
    print(
        "| run | iteration | seeds | races | laps completed, attacker / defender | steps to a lap, attacker / defender "
        "| attacker won / lost / drew | how the races ended |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for run, k, summary, outcomes, endings in table:
        steps = " / ".join(
            "-" if np.isnan(summary[agent][1]) else f"{summary[agent][1]:.0f}" for agent in ("attacker", "defender")
        )
        shares = " / ".join(f"{summary[agent][0]:.0%}" for agent in ("attacker", "defender"))
        won = "/".join(str(outcomes.get(key, 0)) for key in ("win", "loss", "draw"))
        ended = ", ".join(
            f"{key.replace('_', ' ')} {count}" for key, count in sorted(endings.items(), key=lambda item: -item[1])
        )
        print(f"| {run} | {k} | {summary['seeds']} | {summary['races']} | {shares} | {steps} | {won} | {ended} |")


def _edge_difference(cells: dict, pairs: list[tuple[str, str]], rng: np.random.Generator | None) -> np.ndarray:
    """(win rate, mean return) of the run's first player minus the other's, over these pairs of seeds (a pair drawn
    twice counts twice); with ``rng``, each pair's games are drawn with replacement."""
    totals, counts = np.zeros((2, 2)), np.zeros(2)  # per order (run first, other first): sums of wins and returns
    for pair in pairs:
        for order, values in enumerate(cells[pair]):
            values = np.array(values, dtype=float)
            if rng is not None:
                values = values[rng.integers(len(values), size=len(values))]
            totals[order] += values.sum(axis=0)
            counts[order] += len(values)
    means = totals / counts[:, None]
    return means[0] - means[1]


def edge(args: argparse.Namespace) -> None:
    """
    One run's edge over each other run in both roles, from a tournament's games.csv: the difference between its
    first player's result against the other run and the other run's first player's result against it (its win rate,
    and its mean return). In a zero-sum game this one difference says both roles: the run's first player does
    better against the other's second than the other's first does against its second. The interval is a bootstrap
    that draws both runs' seeds with replacement (the same draw for both pairings, whose games pair the same seeds)
    and then each pair of seeds' games with replacement.
    """
    # benchmarks/results/ keeps the tournaments' games compressed (games.csv.gz); a fresh tournament writes games.csv.
    opener = gzip.open if str(args.games).endswith(".gz") else open
    with opener(args.games, "rt") as file:
        games = list(csv.DictReader(file))
    print("| run | other | first player's wins, run's - other's [95 %] | first player's return, run's - other's [95 %] |")
    print("|---|---|---|---|")
    for other in sorted({row["second"] for row in games if row["first"] == args.run}):
        own_seeds = sorted({row["first_seed"] for row in games if row["first"] == args.run and row["second"] == other})
        other_seeds = sorted({row["second_seed"] for row in games if row["first"] == args.run and row["second"] == other})
        # cells[(a, b)]: the games of own seed a against other seed b, in each order (run first, other first).
        cells = {}
        for row in games:
            if (row["first"], row["second"]) == (args.run, other):
                key, order = (row["first_seed"], row["second_seed"]), 0
            elif (row["first"], row["second"]) == (other, args.run):
                key, order = (row["second_seed"], row["first_seed"]), 1
            else:
                continue
            cells.setdefault(key, ([], []))[order].append((row["outcome"] == "win", float(row["first_return"])))

        observed = _edge_difference(cells, list(cells), None)
        # One stream per pairing, so that its interval does not depend on which other runs the tournament had.
        rng = np.random.default_rng([args.seed, zlib.crc32(f"{args.run}|{other}".encode())])
        resampled = []
        for _ in range(args.resamples):
            own = rng.choice(own_seeds, size=len(own_seeds))
            others = rng.choice(other_seeds, size=len(other_seeds))
            resampled.append(_edge_difference(cells, [(a, b) for a in own for b in others], rng))
        low, high = np.percentile(np.array(resampled), [2.5, 97.5], axis=0)
        print(
            f"| {args.run} | {other} | {100 * observed[0]:+.0f} points [{100 * low[0]:+.0f}, {100 * high[0]:+.0f}] "
            f"| {observed[1]:+.2f} [{low[1]:+.2f}, {high[1]:+.2f}] |"
        )


def main() -> None:
    parser = harness.parser(__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    speed_parser = commands.add_parser("speed")
    speed_parser.add_argument(
        "--one-shot",
        nargs="*",
        help="FILE=BR_TIMESTEPS: curves files of benchmarks/fp_one_shot.py and their budget (files of one budget merge)",
    )
    speed_parser.add_argument("--one-shot-level", type=float, default=0.15)
    speed_parser.add_argument("--scores", nargs="*", default=None, help="exploitability.csv files of the common scorer")
    speed_parser.add_argument("--scores-level", type=float, default=1.0)
    speed_parser.add_argument("--br-timesteps", type=int, default=10_000, help="the scored runs' steps per best response")
    speed_parser.add_argument("--out", default=None, help="also write the rows as JSON")
    speed_parser.set_defaults(handler=speed)
    curves_parser = commands.add_parser("curves")
    curves_parser.add_argument("scores", nargs="+", help="exploitability.csv files; TAG=FILE names its runs RUN_TAG")
    curves_parser.add_argument("--out", required=True)
    curves_parser.add_argument("--run", help="also print a table: each iteration's means, and this run's minus each other's")
    curves_parser.set_defaults(handler=curves)
    wins_parser = commands.add_parser("wins")
    wins_parser.add_argument("tournament", help="a tournament.csv of `sb3-difffp tournament`")
    wins_parser.add_argument("--paper", nargs="*", help="FIRST:SECOND=first%%/second%%, the paper's numbers")
    wins_parser.add_argument("--out", required=True)
    wins_parser.set_defaults(handler=wins)
    edge_parser = commands.add_parser("edge")
    edge_parser.add_argument("games", help="a games.csv of `sb3-difffp tournament` (or games.csv.gz)")
    edge_parser.add_argument("--run", required=True, help="the run whose edge over every other run is measured")
    edge_parser.add_argument("--resamples", type=int, default=2000)
    edge_parser.add_argument("--seed", type=int, default=0)
    edge_parser.set_defaults(handler=edge)
    laps_parser = commands.add_parser("laps")
    laps_parser.add_argument("races", help="the JSON of benchmarks/racing_races.py")
    laps_parser.add_argument("--out", required=True)
    laps_parser.set_defaults(handler=laps)
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
