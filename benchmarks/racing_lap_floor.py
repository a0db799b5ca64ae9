"""
The fewest steps a lap can take in the racing game: the test suite's lane-following driver (``tests/test_racing.py``)
at the top speed in both cars, one per lane, from the start, on the racetrack and the oval.

    python benchmarks/racing_lap_floor.py

Prints, per track and lane, the steps each car takes to cover one lap from its start (what ``racing_races.py``
counts), beside the lap at top speed all the way (lap length / top speed, in steps of 0.2 s).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from paper_study import top_speed_lap_steps
from test_racing import drive

from sb3_difffp.envs.racing import AGENTS, parallel_env


def main() -> None:
    print("| track | lap [m] | at top speed [steps] | inner lane (0) [steps] | lane 1 [steps] |")
    print("|---|---|---|---|---|")
    for track in ("racetrack", "oval"):
        env = parallel_env(track=track, zero_sum=True, max_steps=300)
        observations, infos = env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 1})
        start = {agent: infos[agent]["arclength"] for agent in AGENTS}
        steps, lap = 0, {}
        while env.agents and len(lap) < len(AGENTS):
            observations, _, _, _, infos = env.step({agent: drive(observations[agent], env.max_speed) for agent in AGENTS})
            steps += 1
            for agent in AGENTS:
                if agent not in lap and infos[agent]["arclength"] - start[agent] >= env.lap_length:
                    lap[agent] = steps
        floor = top_speed_lap_steps(env)
        print(f"| {track} | {env.lap_length:.0f} | {floor:.0f} | {lap.get('attacker', '-')} | {lap.get('defender', '-')} |")
        env.close()


if __name__ == "__main__":
    main()
