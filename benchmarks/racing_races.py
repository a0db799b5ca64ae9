"""
What the racing runs' average policies do on the track, iteration by iteration: the length of a race, how it ends,
the distance each car covers, its mean speed, and how many of its races complete a lap and in how many steps (the
paper's Fig. 1 reads "completion time" off such races: 80 steps at the first iteration, 45 at the last).

    python benchmarks/racing_races.py benchmarks/logs/racing_study/racing_* --iterations 1 3 6 --races 10 \\
        --out benchmarks/logs/racing_study/races.json

Each (run, seed, iteration) plays the same seeded starts; both players' average strategies draw one member per race,
and the members play as they did in the run (its ``deterministic_members``). A seed that has not reached an iteration
yet is skipped, and rows already in ``--out`` are kept, not played again: the script can run while the runs go on, and
again once they are done, to fill in the rest.
"""

import json
from collections import Counter
from pathlib import Path

import harness
import numpy as np

KEY = ("run", "seed_dir", "iteration")


def races(run, seed_dir: Path, n_best_responses: int, n_races: int, seed: int) -> dict:
    """``n_races`` races of the two average strategies after ``n_best_responses`` iterations, summarised."""
    from sb3_difffp.experiments.plots import episode_infos

    env = run.config.env_fn()()
    agents = list(env.possible_agents)
    policies = {agent: run.average_policy(seed_dir, agent, seed + i, n_best_responses) for i, agent in enumerate(agents)}
    lengths, endings, outcomes = [], Counter(), Counter()
    distance = {agent: [] for agent in agents}
    speed = {agent: [] for agent in agents}
    lap_steps = {agent: [] for agent in agents}  # the step at which the car has covered one lap, where it did
    for race in range(n_races):
        steps = episode_infos(env, policies, seed + race, run.config.deterministic_members)
        first, last = steps[0], steps[-1]
        lengths.append(len(steps) - 1)
        endings[last[agents[0]].get("ended_by", "?")] += 1
        outcomes[last[agents[0]].get("outcome", "?")] += 1
        for agent in agents:
            covered = np.array([infos[agent]["arclength"] - first[agent]["arclength"] for infos in steps])
            distance[agent].append(covered[-1])
            speed[agent].append(float(np.mean([infos[agent]["speed"] for infos in steps[1:]])))
            if covered[-1] >= env.lap_length:
                lap_steps[agent].append(int(np.argmax(covered >= env.lap_length)))
    env.close()
    return {
        "mean_steps": float(np.mean(lengths)),
        "ended_by": dict(endings),
        f"{agents[0]}_outcomes": dict(outcomes),
        **{f"{agent}_distance_m": float(np.mean(distance[agent])) for agent in agents},
        **{f"{agent}_speed_ms": float(np.mean(speed[agent])) for agent in agents},
        **{f"{agent}_laps_completed": len(lap_steps[agent]) for agent in agents},
        # Steps to a lap, over the races that completed one (None if none did).
        **{f"{agent}_lap_steps": float(np.mean(lap_steps[agent])) if lap_steps[agent] else None for agent in agents},
    }


def main() -> None:
    from sb3_difffp.experiments import load_run
    from sb3_difffp.store.run_directory import RunDirectory

    parser = harness.parser(__doc__)
    parser.add_argument("runs", nargs="+", help="racing results folders of `sb3-difffp fp`")
    parser.add_argument("--iterations", type=int, nargs="+", default=[1, 6])
    parser.add_argument("--races", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    harness.one_thread()
    results = json.loads(args.out.read_text()) if args.out is not None and args.out.exists() else []
    # A row is reused only if it was played with the same number of races.
    done = harness.done_keys((row for row in results if row.get("races") == args.races), KEY)
    results = [row for row in results if harness.key_of(row, KEY) in done]
    for path in args.runs:
        run = load_run(path)
        for seed_dir in run.seed_dirs:
            completed = len(RunDirectory(seed_dir).read_history())
            for k in args.iterations:
                if (run.name, seed_dir.name, k) in done or k > completed:
                    continue
                row = {"run": run.name, "seed_dir": seed_dir.name, "iteration": k, "races": args.races}
                row.update(races(run, seed_dir, k, args.races, args.seed))
                results.append(row)
                print(json.dumps(row), flush=True)
                if args.out is not None:
                    harness.write_record(args.out, results, indent=1, newline=True)


if __name__ == "__main__":
    main()
