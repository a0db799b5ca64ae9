"""The distilled average strategy on the one-shot games: its exact NashConv beside the mixture's, per iteration.

For every (game, distilled policy, seed) one ``FictitiousPlay`` run with DiffusionQL best responses, the rule
DiffusionQL converges with (``nash``, pure members, alternating updates) and ``average="distilled"`` writes its
history under ``<out>/<game>/<policy>[_opponent]/seed<k>/`` (resumable); each record holds the mixture's exact NashConv
(``nash_conv``) and the distilled profile's (``distilled/nash_conv``). ``summary`` writes, per game and policy, both
at the last iteration and their difference with a 95 % t-interval over the seeds.

    python benchmarks/distilled_average.py run --games hide_and_seek saddle sum_game_2d --seeds 0 1 2
    python benchmarks/distilled_average.py run --games hide_and_seek --policies gaussian --seeds 0 1 2
    python benchmarks/distilled_average.py run --games hide_and_seek --opponent distilled --seeds 0 1 2
    python benchmarks/distilled_average.py summary --json benchmarks/results/distilled_average/summary.json
"""

import argparse
import math
from pathlib import Path

import harness
import numpy as np
from fp_one_shot import GAMES, game_fn

DEFAULT_OUT = harness.LOGS / "distilled_average"


def run_one(args: argparse.Namespace, game: str, policy: str, seed: int) -> Path:
    from sb3_difffp import DiffusionQL, FictitiousPlay

    harness.one_thread()
    name = policy + ("_opponent" if args.opponent == "distilled" else "")
    save_dir = Path(args.out) / game / name / f"seed{seed}"
    distill_kwargs = {
        "policy": policy,
        "episodes": args.distill_episodes,
        "gradient_steps": args.distill_steps,
        "policy_kwargs": {"net_arch": {"pi": [64, 64], "qf": [4]} if policy == "diffusion" else [64, 64]},
    }
    fp = FictitiousPlay(
        game_fn(game),
        DiffusionQL,
        {"learning_starts": 100, "policy_kwargs": {"net_arch": [64, 64]}},
        n_iterations=args.iterations,
        br_timesteps=args.br_timesteps,
        weighting="nash",
        update="alternating",
        deterministic_members=True,
        save_dir=save_dir,
        seed=seed,
        eval_episodes=100,
        average="distilled",
        opponent=args.opponent,
        distill_kwargs=distill_kwargs,
    )
    fp.learn()
    return save_dir


def run(args: argparse.Namespace) -> None:
    for game in args.games:
        for policy in args.policies:
            for seed in args.seeds:
                print("done", run_one(args, game, policy, seed), flush=True)


def t_interval(values: list[float]) -> tuple[float, float, float]:
    """Mean and 95 % t-interval (two-sided) of a few values."""
    from scipy import stats

    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1) / math.sqrt(len(values)))
    return mean, mean - half, mean + half


def summary(args: argparse.Namespace) -> None:
    rows = []
    for variant in sorted(Path(args.out).glob("*/*")):
        histories = harness.seed_histories(variant)
        finished = {seed: history for seed, history in histories.items() if len(history) >= args.iterations}
        if not finished:
            continue
        mixture = [history[args.iterations - 1]["nash_conv"] for history in finished.values()]
        distilled = [history[args.iterations - 1]["distilled/nash_conv"] for history in finished.values()]
        difference = t_interval([d - m for d, m in zip(distilled, mixture)])
        rows.append(
            {
                "game": variant.parent.name,
                "variant": variant.name,
                "seeds": sorted(finished),
                "iteration": args.iterations,
                "mixture_nash_conv": mixture,
                "distilled_nash_conv": distilled,
                "difference_mean": difference[0],
                "difference_95": None if math.isnan(difference[1]) else [difference[1], difference[2]],
                "curves": {
                    seed: {
                        "nash_conv": [record["nash_conv"] for record in history],
                        "distilled_nash_conv": [record["distilled/nash_conv"] for record in history],
                    }
                    for seed, history in finished.items()
                },
            }
        )
        low, high = difference[1], difference[2]
        print(
            f"{variant.parent.name:14s} {variant.name:20s} seeds {len(finished)}  mixture {np.mean(mixture):.3f}  "
            f"distilled {np.mean(distilled):.3f}  difference {difference[0]:+.3f} [{low:+.3f}, {high:+.3f}]"
        )
    if args.json:
        harness.write_record(args.json, rows, indent=1, newline=True)


def main() -> None:
    parser = harness.parser(__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "summary"):
        command = commands.add_parser(name)
        command.add_argument("--out", default=str(DEFAULT_OUT))
        command.add_argument("--iterations", type=int, default=10)
    run_parser = commands.choices["run"]
    run_parser.add_argument("--games", nargs="+", default=list(GAMES), choices=GAMES)
    run_parser.add_argument("--policies", nargs="+", default=["diffusion"], choices=["diffusion", "gaussian"])
    run_parser.add_argument("--opponent", default="mixture", choices=["mixture", "distilled"])
    harness.seeds_argument(run_parser, nargs="+")
    run_parser.add_argument("--br-timesteps", type=int, default=800)
    run_parser.add_argument("--distill-episodes", type=int, default=1000)
    run_parser.add_argument("--distill-steps", type=int, default=1000)
    commands.choices["summary"].add_argument("--json", default=None, help="write the rows (with every seed's curves) here")
    args = parser.parse_args()
    run(args) if args.command == "run" else summary(args)


if __name__ == "__main__":
    main()
