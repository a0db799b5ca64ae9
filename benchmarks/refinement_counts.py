"""How often the replay target's ``a'`` has been refined: a count over SB3's uniform batch draws, no learner needed.

With ``target_action_source="replay"`` the critic target takes, for a row, the refined action stored for the next row
of its env; that action has been refined (and written back) once for every earlier batch that sampled it after
``persistence_starts``. The draws are uniform over the rows stored, one batch per environment step after
``learning_starts`` (one env, one gradient step per step), so the counts follow from the run's sizes alone:

    python benchmarks/refinement_counts.py --learning-starts 10000 --timesteps 30000   # MuJoCo's 30k runs
    python benchmarks/refinement_counts.py --learning-starts 100 --timesteps 20000     # Pendulum's 20k runs
"""

import json
from pathlib import Path

import harness
import numpy as np


def refinement_counts(
    learning_starts: int, timesteps: int, batch_size: int, persistence_starts: int, below: list[int], seed: int
) -> dict:
    """Per threshold k: the share of batch rows whose ``a'`` had been refined fewer than k times (over the run, and over
    its last 1,000 updates); and the rows' counts at the end."""
    rng = np.random.default_rng(seed)
    counts = np.zeros(timesteps, dtype=np.int64)
    shares: dict[int, list[float]] = {k: [] for k in below}
    # SB3's persistence start is capped at a third of the run's updates (DiffusionQL.persistence_start).
    persist = min(persistence_starts, (timesteps - learning_starts) // 3)
    for step in range(learning_starts, timesteps):
        rows = rng.integers(0, step, size=batch_size)
        # The newest row has no next row (the learner gives it the chain's a'): it is counted with its own count, near 0.
        # Episode ends are left out: their rows use no stored a' (a terminal row needs none, a truncated one takes the chain).
        next_rows = np.minimum(rows + 1, step - 1)
        if step - learning_starts >= persist:
            for k in below:
                shares[k].append(float(np.mean(counts[next_rows] < k)))
            counts[rows] += 1
    return {
        "learning_starts": learning_starts,
        "timesteps": timesteps,
        "batch_size": batch_size,
        "persistence_starts": persist,
        "share_of_batch_rows_refined_fewer_than": {
            str(k): {"whole_run": float(np.mean(v)), "last_1000_updates": float(np.mean(v[-1000:]))} for k, v in shares.items()
        },
        "median_refinements_per_row_at_the_end": float(np.median(counts)),
    }


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--learning-starts", type=int, default=10_000)
    parser.add_argument("--timesteps", type=int, default=30_000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--persistence-starts", type=int, default=1000)
    parser.add_argument("--below", type=int, nargs="+", default=[1, 5, 20])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="a JSON file for the counts")
    args = parser.parse_args()
    result = refinement_counts(
        args.learning_starts, args.timesteps, args.batch_size, args.persistence_starts, args.below, args.seed
    )
    print(json.dumps(result, indent=2))
    if args.out is not None:
        harness.write_record(args.out, result, newline=True)


if __name__ == "__main__":
    main()
