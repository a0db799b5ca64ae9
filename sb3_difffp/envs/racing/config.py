"""
The settings of a race: the players, the tracks, the timing, the scales of the reward and of the observation, and
the highway-env configuration they make.
"""

import math
from typing import Any

from sb3_difffp.common.validation import is_finite_number
from sb3_difffp.envs.racing.track import CAR_LENGTH

AGENTS = ("attacker", "defender")

TRACKS = ("racetrack", "oval", "large")
"""
The tracks, all highway-env's, with lanes 5 m wide:

- ``"racetrack"``: ``racetrack-v0``, 2 lanes, a 345 m lap (along its lane 0) of nine segments, with a chicane
  and turns of 15 to 25 m radius; the training track;
- ``"oval"``: ``racetrack-oval-v0`` with its straight fixed at 100 m and 3 lanes, a 380 m lap of two long
  straights and four 90-degree turns; unseen, for evaluation;
- ``"large"``: ``racetrack-large-v0``, 3 lanes, a 549 m lap, the racetrack's layout with longer straights and
  one more lane; unseen, for evaluation.
"""

# The attacker's start along the start straight [m]: clear of the last turn, and leaving room for the gap.
ATTACKER_START = (5.0, 15.0)

SIMULATION_FREQUENCY = 15  # [Hz], highway-env's integration rate
POLICY_FREQUENCY = 5  # [Hz], one env step = 3 integration steps = 0.2 s
DT = 1.0 / POLICY_FREQUENCY

# The reward's unit of progress: gaining one car length on the other car is worth 1.
PROGRESS_UNIT = CAR_LENGTH
# A crash between cars level within this distance, or a race level within it at max_steps, is a draw [m].
DRAW_TOLERANCE = 0.5

# Observation scales: the distances and curvatures that map to about 1.
LOOKAHEAD = (0.0, 10.0, 30.0)  # [m] ahead along the track, where the curvature is observed
CURVATURE_SCALE = 15.0  # [m]: the tightest reference-lane turn (15 m radius) observes as +-1
POSITION_SCALE = 25.0  # [m]: the other car's offset, through tanh
ARCLENGTH_SCALE = 50.0  # [m]: the relative arclength, through tanh
OBSERVATION_LAYOUT = (
    "own speed / max_speed",
    "sin(heading error)",
    "cos(heading error)",
    "lateral offset to the nearest lane centre / half a lane width",
    "lateral position across the road / half the road width",
    *(f"curvature {ahead:g} m ahead * {CURVATURE_SCALE:g} m" for ahead in LOOKAHEAD),
    f"other car's forward offset, tanh(dx / {POSITION_SCALE:g} m)",
    f"other car's lateral offset, tanh(dy / {POSITION_SCALE:g} m)",
    "other car's forward relative velocity / max_speed",
    "other car's lateral relative velocity / max_speed",
    f"relative arclength (own - other's), tanh(ds / {ARCLENGTH_SCALE:g} m)",
)
OBSERVATION_SIZE = len(OBSERVATION_LAYOUT)


def highway_config(track: str, max_steps: int, max_speed: float) -> dict[str, Any]:
    """
    The highway-env configuration of a race: every key given here is one that highway-env reads (it silently
    ignores unknown ones; the tests check that each of these has its effect).

    :param track: one of :data:`TRACKS`
    :param max_steps: the race's length in env steps, so that highway-env's own time limit never comes first
    :param max_speed: the cars' top speed [m/s]
    """
    config: dict[str, Any] = {
        # The stock observation is computed at every step and thrown away: an empty one costs nothing.
        "observation": {"type": "AttributesObservation", "attributes": []},
        "action": {
            "type": "MultiAgentAction",
            "action_config": {
                "type": "ContinuousAction",
                # The stock racetrack action is steering only, at a fixed speed: give each car its throttle too.
                "longitudinal": True,
                "lateral": True,
                # The stock speed range (-40, 40) m/s lets a braking car reverse.
                "speed_range": [0.0, float(max_speed)],
            },
        },
        "simulation_frequency": SIMULATION_FREQUENCY,
        "policy_frequency": POLICY_FREQUENCY,
        # highway-env truncates at time >= duration [s]: one step past the race, so that it never does.
        "duration": (int(max_steps) + 1) / POLICY_FREQUENCY,
    }
    if track == "oval":
        # length 0 would draw the straight's length from an unseeded RNG (no_lanes 0 likewise, and it crashes).
        config.update({"length": 100, "no_lanes": 3})
    return config


def check_gap_range(gap_range: Any, max_gap: float) -> tuple[float, float]:
    """
    The range of the defender's start ahead of the attacker, checked: at least a car length and a metre, and at most
    ``max_gap`` [m], so that both cars start on the start straight (``math.inf`` before the road is built).
    """
    try:
        low, high = gap_range
    except (TypeError, ValueError):
        raise ValueError(f"gap_range must be a pair (low, high) [m], got {gap_range!r}.") from None
    min_gap = CAR_LENGTH + 1.0
    if not (is_finite_number(low) and is_finite_number(high)) or not min_gap <= low <= high <= max_gap:
        allowed = f"[{min_gap:g}, {max_gap:g}]" if math.isfinite(max_gap) else f">= {min_gap:g}"
        raise ValueError(
            f"gap_range must be a pair low <= high of numbers in {allowed} m (at least a car length and a metre, and both "
            f"cars on the start straight), got {gap_range!r}."
        )
    return float(low), float(high)
