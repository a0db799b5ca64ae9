"""
The geometry of a race track: where a car is along the lap, measured on one reference line, and the arclength it
has covered across laps.

The tracks are highway-env road networks, but nothing here imports highway-env: the functions read the lane objects
they are given (``local_coordinates``, ``position``, ``heading_at``, ``width_at``, ...).
"""

from bisect import bisect_right
from typing import Any

import numpy as np

# Both cars start on the first segment, "a" -> "b", the start-finish straight of every track, and arclength is
# measured from its start.
START_SEGMENT = ("a", "b")
CAR_LENGTH = 5.0  # [m], highway-env's Vehicle.LENGTH


def unwrap_arclength(previous: float, track_position: float, lap_length: float) -> float:
    """
    The lap-aware arclength of a car now at ``track_position`` (in ``[0, lap_length)``) whose arclength was
    ``previous``: the previous value plus the shortest signed move around the lap that reaches the new position,
    so crossing the start line adds to the count instead of jumping back by a lap. Exact as long as a car moves
    less than half a lap between two calls (at most a few metres per step here).

    :param previous: the arclength at the last call [m], any real (``floor(previous / lap_length)`` laps done)
    :param track_position: the position along the lap now [m]
    :param lap_length: the length of one lap [m]
    """
    move = (track_position - previous) % lap_length
    if move >= lap_length / 2:
        move -= lap_length
    return previous + move


class Track:
    """
    The reference line of a track, along which arclength is measured: lane 0 of each segment, in driving order
    from the start of ``START_SEGMENT``. Measuring every car along this one line (not along its own lane) makes
    progress comparable across lanes: on a turn the inside lane gains on the outside one, as on a real track.

    :param network: the track's highway-env ``RoadNetwork``, a single loop of segments through ``START_SEGMENT``
    """

    def __init__(self, network: Any):
        graph = network.graph
        self.segments: list[tuple[str, str]] = []
        node = START_SEGMENT[0]
        while True:
            successors = list(graph.get(node, {}))
            if len(successors) != 1:
                raise ValueError(f"The track must be a single loop of segments, but node {node!r} leads to {successors}.")
            self.segments.append((node, successors[0]))
            node = successors[0]
            if node == START_SEGMENT[0]:
                break
        if self.segments[0] != START_SEGMENT:
            raise ValueError(f"The track must start with segment {START_SEGMENT}, got {self.segments[0]}.")
        self.index = {segment: k for k, segment in enumerate(self.segments)}
        self.lanes = [graph[a][b] for a, b in self.segments]
        self.reference = [lanes[0] for lanes in self.lanes]
        # highway-env's segments overlap by up to 1.3 m (a lane ends past the start of the next one): each segment
        # counts up to where the next one starts, so that the lap is as long as the line and progress does not jump
        # forward at a junction.
        following = self.reference[1:] + self.reference[:1]
        self.lengths = np.array(
            [float(lane.local_coordinates(after.position(0.0, 0.0))[0]) for lane, after in zip(self.reference, following)]
        )
        self.starts = np.concatenate([[0.0], np.cumsum(self.lengths)[:-1]])
        self._starts = self.starts.tolist()  # for bisect, which is slow on an array
        self.lap_length = float(self.lengths.sum())
        self.lane_width = float(self.reference[0].width_at(0.0))
        # Each lane's centre as a lateral offset from the reference lane (0, 5, 10, ... m on highway-env's tracks),
        # taken halfway along the segment, where parallel lanes are at their nominal spacing.
        self.centres = [
            np.array([ref.local_coordinates(lane.position(lane.length / 2, 0.0))[1] for lane in lanes])
            for ref, lanes in zip(self.reference, self.lanes)
        ]
        self.curvatures = np.array([curvature(lane) for lane in self.reference])

    def locate(self, car: Any) -> tuple[float, float, float, int]:
        """``(track_position, lateral, heading_error, segment)`` of a car, on the reference line of its segment."""
        segment = self.index.get(tuple(car.lane_index[:2]), 0)
        ref = self.reference[segment]
        longitudinal, lateral = ref.local_coordinates(car.position)
        # Not clipped to the segment: a car in the overlap at a junction, still on the last segment for highway-env,
        # counts on past the next one's start, as it will once on the next segment. Only a guard, at highway-env's
        # own tolerance for being on a lane (a car length past either end).
        longitudinal = min(max(float(longitudinal), -CAR_LENGTH), float(ref.length) + CAR_LENGTH)
        heading_error = float(ref.local_angle(car.heading, longitudinal))
        return (float(self.starts[segment]) + longitudinal) % self.lap_length, float(lateral), heading_error, segment

    def curvature_at(self, track_position: float) -> float:
        """The reference line's curvature at a position along the lap [1/m]."""
        segment = bisect_right(self._starts, track_position % self.lap_length) - 1
        return float(self.curvatures[segment])


def curvature(lane: Any) -> float:
    """
    The curvature ``d heading / d s`` of a lane [1/m], in highway-env's sign convention: positive where the
    lane bends towards positive lateral offsets (the side positive steering turns to).
    """
    radius = getattr(lane, "radius", None)
    if radius is not None:  # CircularLane: heading = phase + direction * pi / 2, phase = direction * s / radius
        return float(lane.direction) / float(radius)
    if lane.heading_at(0.0) == lane.heading_at(lane.length):  # StraightLane, or any lane of constant heading
        return 0.0
    # Any other lane: the mean curvature over the lane.
    return float((lane.heading_at(lane.length) - lane.heading_at(0.0)) / lane.length)
