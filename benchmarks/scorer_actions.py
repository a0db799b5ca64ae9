"""
The scoring best responses of a study (``fp_study.py score``), deterministic against sampled: each saved best response
of one player plays the same seeded games against its run's final average strategy of the other player, with its
deterministic action, with a diffusion policy's deterministic action of one chain (no pick by the critics among
several), and sampling; the average's members act as in the run.

It tells how much of a learner's best-response return its deterministic action leaves (or gains) beside what the
policy itself learned: the scores of a study with ``deterministic_members`` evaluate the best responses
deterministically.

    OMP_NUM_THREADS=1 python benchmarks/scorer_actions.py benchmarks/logs/table1 --agent adversary --iteration 8 \\
        --games 200 --out benchmarks/logs/table1/scorer_actions.json
"""

import json
from pathlib import Path

import harness
import numpy as np

from sb3_difffp.experiments import load_run
from sb3_difffp.fictitious_play.evaluation import play_games
from sb3_difffp.store.inert import CheckpointIntegrityError
from sb3_difffp.store.manifest import parameter_hash
from sb3_difffp.store.policy_files import StoredPolicy

FILES = ("weights", "weights_sha256", "arguments", "arguments_sha256")
# The deterministic action; a diffusion policy's deterministic action of one chain, without the critics' pick among
# several; a sampled action.
MODES = ("deterministic", "one_chain", "sampled")


def load_reference(record_path: Path) -> StoredPolicy:
    """A saved scoring best response, its files' digests and its parameters checked against its record."""
    record = json.loads(record_path.read_text(encoding="utf-8"))
    policy = StoredPolicy.load(record_path.parent, {key: record[key] for key in FILES}, str(record_path))
    if parameter_hash(policy) != record["param_hash"]:
        raise CheckpointIntegrityError(f"{record_path}: the policy does not hold the recorded parameters.")
    return policy


def mean_se(values: np.ndarray) -> str:
    if not len(values):
        return "-"
    se = values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
    return f"{values.mean():.2f} ± {se:.2f}"


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("study", type=Path, help="the study's folder (fp_study.py --out)")
    parser.add_argument("--agent", required=True, help="the player whose scoring best responses play")
    parser.add_argument("--iteration", type=int, required=True, help="the scored iteration (the averages after it)")
    parser.add_argument("--games", type=int, default=200)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    harness.one_thread()

    rows = []
    for run_dir in sorted(path for path in args.study.iterdir() if (path / "config.yml").exists()):
        run = load_run(run_dir)
        env_fn = run.config.env_fn()
        other = next(agent for agent in env_fn().possible_agents if agent != args.agent)
        for seed_dir in run.seed_dirs:
            average = run.average_policy(seed_dir, other, args.seed, n_best_responses=args.iteration)
            name = f"iteration_{args.iteration + 1:04d}_{args.agent}_reference.record.json"
            for record_path in sorted(seed_dir.glob(f"scores/*/{name}")):
                policy = load_reference(record_path)
                row = {"run": run.name, "seed": seed_dir.name, "scorer": record_path.parent.name}
                for mode in MODES:
                    candidates = getattr(policy.policy, "deterministic_candidates", None)
                    if mode == "one_chain":
                        if candidates is None:  # not a diffusion policy: its deterministic action has no chains
                            continue
                        policy.policy.deterministic_candidates = 1
                    modes = {other: run.config.deterministic_members, args.agent: mode != "sampled"}
                    returns, outcomes = play_games(env_fn, {other: average, args.agent: policy}, args.games, args.seed, modes)
                    if mode == "one_chain":
                        policy.policy.deterministic_candidates = candidates
                    row[f"{mode}_return"] = float(returns[args.agent].mean())
                    row[f"{mode}_win_rate"] = float(np.mean(outcomes[args.agent] == "win"))
                print(row, flush=True)
                rows.append(row)

    print(f"\n| scorer | {args.agent}'s return: " + " | ".join(MODES) + " | sampled minus deterministic (more in) |")
    print("|---|---|---|---|---|")
    for scorer in sorted({row["scorer"] for row in rows}):
        own = [row for row in rows if row["scorer"] == scorer]
        cells = [mean_se(np.array([row[f"{mode}_return"] for row in own if f"{mode}_return" in row])) for mode in MODES]
        gain = np.array([row["sampled_return"] - row["deterministic_return"] for row in own])
        print(f"| {scorer} | " + " | ".join(cells) + f" | {mean_se(gain)} ({int((gain > 0).sum())} of {len(gain)}) |")
    if args.out:
        harness.write_record(args.out, rows, indent=1, newline=True)


if __name__ == "__main__":
    main()
