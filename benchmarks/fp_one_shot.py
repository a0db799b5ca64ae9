"""Fictitious play on the one-shot games with known answers: exact NashConv per iteration for each best-response learner.

For every (game, learner, weighting, update order, seed) one ``FictitiousPlay`` run writes its history under
``<out>/<game>/<learner>_<weighting>[_alternating][_warm]/seed<k>/`` (resumable: a run started again continues where
it stopped); ``summary`` prints, per game, the mean exact NashConv per iteration across seeds beside FP with exact best
responses on the grid (the ideal curve), and the environment steps until the NashConv first falls under a
threshold.

    python benchmarks/fp_one_shot.py run --games hide_and_seek saddle sum_game_2d --algos DiffusionQL QSM SAC TD3 \
        --seeds 0 1 2 --iterations 10 --br-timesteps 800 --workers 2
    python benchmarks/fp_one_shot.py run --games hide_and_seek --algos DiffusionQL --weightings self_play --seeds 0 1 2
    python benchmarks/fp_one_shot.py run --games hide_and_seek --algos DiffusionQL --updates simultaneous alternating
    python benchmarks/fp_one_shot.py run --games hide_and_seek --algos DiffusionQL --warm-start   # buffer kept too
    python benchmarks/fp_one_shot.py run --algos DiffusionQL SAC TD3 --weightings nash          # PSRO's Nash meta-solver
    python benchmarks/fp_one_shot.py run --algos DiffusionQL --weightings nash --nash-uniform-mix 0.05  # softened Nash
    python benchmarks/fp_one_shot.py summary --game-threshold hide_and_seek=0.5 saddle=0.05 sum_game_2d=0.6
"""

import argparse
from pathlib import Path

import harness
import numpy as np

DEFAULT_OUT = harness.LOGS / "fp_one_shot"
GAMES = ("hide_and_seek", "saddle", "sum_game_2d")
ALGOS = ("DiffusionQL", "QSM", "SAC", "TD3")


def game_fn(name: str):
    from sb3_difffp import envs

    return {"hide_and_seek": envs.hide_and_seek, "saddle": envs.saddle_game, "sum_game_2d": envs.sum_game_2d}[name]


def run_job(
    game: str,
    algo: str,
    weighting: str,
    update: str,
    seed: int,
    iterations: int,
    br_timesteps: int,
    out: str,
    warm_start: bool = False,
    deterministic_members: bool = False,
    nash_uniform_mix: float = 0.0,
) -> str:
    from stable_baselines3 import SAC, TD3

    from sb3_difffp import QSM, DiffusionQL, FictitiousPlay
    from sb3_difffp.fictitious_play.meta_solvers import NashSolver

    harness.one_thread()
    classes = {"DiffusionQL": DiffusionQL, "QSM": QSM, "SAC": SAC, "TD3": TD3}
    suffix = ("" if update == "simultaneous" else f"_{update}") + ("_warm" if warm_start else "")
    suffix += "_deterministic" if deterministic_members else ""
    suffix += f"_mix{nash_uniform_mix:g}" if nash_uniform_mix else ""
    save_dir = Path(out) / game / f"{algo}_{weighting}{suffix}" / f"seed{seed}"
    # One-shot games: every step is an episode, gamma is irrelevant; the same small networks for every learner.
    kwargs = {"learning_starts": 100, "policy_kwargs": {"net_arch": [64, 64]}}
    fp = FictitiousPlay(
        game_fn(game),
        classes[algo],
        kwargs,
        n_iterations=iterations,
        br_timesteps=br_timesteps,
        # The softened Nash meta-solver: (1 - mix) x + mix / n over the n members, x the meta-game's equilibrium.
        weighting=NashSolver(uniform_mix=nash_uniform_mix) if weighting == "nash" and nash_uniform_mix else weighting,
        update=update,
        warm_start=warm_start,
        keep_replay_buffer=warm_start,
        deterministic_members=deterministic_members,
        save_dir=save_dir,
        seed=seed,
        eval_episodes=100,
    )
    fp.learn()
    return str(save_dir)


def run(args: argparse.Namespace) -> None:
    jobs = [
        (
            game,
            algo,
            weighting,
            update,
            seed,
            args.iterations,
            args.br_timesteps,
            args.out,
            args.warm_start,
            args.deterministic_members,
            args.nash_uniform_mix,
        )
        for seed in args.seeds
        for game in args.games
        for weighting in args.weightings
        for update in args.updates
        for algo in args.algos
    ]
    for result in harness.run_jobs(run_job, jobs, args.workers):
        print("finished", result, flush=True)


def summary(args: argparse.Namespace) -> None:
    from sb3_difffp.fictitious_play.matrix_games import matrix_fictitious_play

    out = Path(args.out)
    thresholds = dict(item.split("=") for item in args.game_threshold)
    thresholds = {game: float(value) for game, value in thresholds.items()}
    all_curves: dict[str, dict[str, dict[str, list[float]]]] = {}
    for game_dir in sorted(p for p in out.iterdir() if p.is_dir()):
        game = game_fn(game_dir.name)()
        runs = {}
        for config_dir in sorted(p for p in game_dir.iterdir() if p.is_dir()):
            histories = harness.seed_histories(config_dir)
            curves = [[record["nash_conv"] for record in history] for history in histories.values()]
            steps = [[record["br_timesteps"] for record in history] for history in histories.values()]
            if curves:
                all_curves.setdefault(game_dir.name, {})[config_dir.name] = dict(zip(histories, curves))
                n = min(len(c) for c in curves)
                runs[config_dir.name] = (np.array([c[:n] for c in curves]), np.array([s[:n] for s in steps]))
        if not runs:
            continue
        n_iterations = max(curve.shape[1] for curve, _ in runs.values())
        ideal = matrix_fictitious_play(game.payoff_matrix(), n_iterations)
        exact_rows = {
            "exact, alternating": matrix_fictitious_play(game.payoff_matrix(), n_iterations, update="alternating"),
            "exact, nash": matrix_fictitious_play(game.payoff_matrix(), n_iterations, weighting="nash"),
            "exact, nash, alternating": matrix_fictitious_play(
                game.payoff_matrix(), n_iterations, weighting="nash", update="alternating"
            ),
        }
        print(f"\n### {game_dir.name}: exact NashConv per iteration (mean ± standard error over seeds)\n")
        levels = [thresholds.get(game_dir.name, args.threshold), *args.also_below]
        header = ["learner", "seeds", *(k + 1 for k in range(n_iterations)), *(f"env steps to < {v}" for v in levels)]
        print(harness.markdown_row(header))
        print(harness.markdown_rule(len(header)))
        # Exact best responses take no environment steps: their cells give the iteration instead.
        for label, curve in {"exact best responses (grid)": ideal, **exact_rows}.items():
            cells = [iteration_cell(curve, level) for level in levels]
            print(harness.markdown_row([label, "-", *(f"{v:.3f}" for v in curve), *cells]))
        for name, (curves, steps) in runs.items():
            mean, se = harness.mean_and_se(curves)
            # Runs still going have fewer iterations: their missing cells are dashes.
            cells = [f"{m:.3f} ± {s:.3f}" for m, s in zip(mean, se)] + ["-"] * (n_iterations - len(mean))
            steps_cells = [steps_cell(curves, steps, level) for level in levels]
            print(harness.markdown_row([name, len(curves), *cells, *steps_cells]))

    if args.curves_out:
        note = "exact NashConv after each iteration, per game, run and seed; benchmarks/fp_one_shot.py summary"
        harness.write_record(args.curves_out, {"note": note, "curves": all_curves}, indent=1, newline=True)


def iteration_cell(curve: np.ndarray, level: float) -> str:
    below = np.flatnonzero(curve < level)
    return f"iteration {below[0] + 1}" if len(below) else "not reached"


def steps_cell(curves: np.ndarray, steps: np.ndarray, level: float) -> str:
    """The mean environment steps until the NashConv first falls under ``level``, over the seeds that reach it."""
    # Both players train a best response per iteration: the environment steps of k iterations are 2 sum(br).
    crossing = []
    for curve, budget in zip(curves, steps):
        below = np.flatnonzero(curve < level)
        crossing.append(2 * budget[: below[0] + 1].sum() if len(below) else np.nan)
    reached = [c for c in crossing if not np.isnan(c)]
    return f"{np.mean(reached):.0f} ({len(reached)}/{len(crossing)} seeds)" if reached else f"not reached (0/{len(crossing)})"


def main() -> None:
    parser = harness.parser(__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run")
    run_parser.add_argument("--games", nargs="*", default=list(GAMES), choices=GAMES)
    run_parser.add_argument("--algos", nargs="*", default=list(ALGOS), choices=ALGOS)
    run_parser.add_argument("--weightings", nargs="*", default=["fictitious"])
    run_parser.add_argument("--updates", nargs="*", default=["simultaneous"], choices=["simultaneous", "alternating"])
    run_parser.add_argument(
        "--warm-start", action="store_true", help="warm starts that keep the optimizers and the replay buffer"
    )
    run_parser.add_argument(
        "--deterministic-members", action="store_true", help="the pools' members play their deterministic actions"
    )
    run_parser.add_argument(
        "--nash-uniform-mix",
        type=float,
        default=0.0,
        help="the softened Nash variant: the share of uniform weight over the members mixed into every nash weight vector",
    )
    harness.seeds_argument(run_parser)
    run_parser.add_argument("--iterations", type=int, default=10)
    run_parser.add_argument("--br-timesteps", type=int, default=800)
    harness.workers_argument(run_parser)
    run_parser.add_argument("--out", default=str(DEFAULT_OUT))
    run_parser.set_defaults(handler=run)
    summary_parser = commands.add_parser("summary")
    summary_parser.add_argument("--out", default=str(DEFAULT_OUT))
    summary_parser.add_argument("--threshold", type=float, default=0.3)
    summary_parser.add_argument("--curves-out", default=None, help="also write every run's curve to this JSON file")
    summary_parser.add_argument("--also-below", nargs="*", type=float, default=[], help="further thresholds, every game")
    summary_parser.add_argument(
        "--game-threshold", nargs="*", default=[], help="per-game thresholds, e.g. hide_and_seek=0.5 saddle=0.05"
    )
    summary_parser.set_defaults(handler=summary)
    args = parser.parse_args()
    args.handler(args)


if __name__ == "__main__":
    main()
