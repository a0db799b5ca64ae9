"""
What each driver of :class:`~sb3_difffp.envs.racing.env.RacingEnv` sees: :func:`observe`, each car's observation from
its own point of view (laid out as :data:`~sb3_difffp.envs.racing.config.OBSERVATION_LAYOUT` lists), and
:func:`car_infos`, each car's ``info``.
"""

import math
from typing import Any

import numpy as np

from sb3_difffp.envs.racing.config import AGENTS, ARCLENGTH_SCALE, CURVATURE_SCALE, LOOKAHEAD, POSITION_SCALE
from sb3_difffp.envs.racing.track import Track

# Where a car is, as Track.locate gives it: (track_position, lateral, heading_error, segment).
Pose = tuple[float, float, float, int]


def observe(
    track: Track, cars: dict[str, Any], poses: dict[str, Pose], arclengths: dict[str, float], max_speed: float
) -> dict[str, np.ndarray]:
    """
    Each car's observation, the other car being the opponent (the table of :class:`~sb3_difffp.envs.racing.env.RacingEnv`).

    :param track: the track the cars are on
    :param cars: highway-env's vehicle of each car
    :param poses: where each car is on the track
    :param arclengths: each car's arclength across laps [m]
    :param max_speed: the cars' top speed [m/s]
    :return: a float32 array in [-1, 1] per car
    """
    return {
        agent: _observe(track, cars[agent], cars[other], poses[agent], arclengths[agent] - arclengths[other], max_speed)
        for agent, other in zip(AGENTS, AGENTS[::-1])
    }


def _observe(track: Track, car: Any, rival: Any, pose: Pose, relative_arclength: float, max_speed: float) -> np.ndarray:
    track_position, lateral, heading_error, segment = pose
    centres = track.centres[segment]
    half_lane = track.lane_width / 2
    lane_offset = lateral - centres[np.argmin(np.abs(centres - lateral))]
    road_middle = (centres[0] + centres[-1]) / 2
    road_half_width = (abs(centres[-1] - centres[0]) + track.lane_width) / 2
    curvatures = [track.curvature_at(track_position + ahead) * CURVATURE_SCALE for ahead in LOOKAHEAD]
    # The other car in the own car's frame: x along the heading, y to the side of positive steering.
    cos, sin = math.cos(car.heading), math.sin(car.heading)
    offset = rival.position - car.position
    velocity = rival.velocity - car.velocity
    observation = np.array(
        [
            car.speed / max_speed,
            math.sin(heading_error),
            math.cos(heading_error),
            lane_offset / half_lane,
            (lateral - road_middle) / road_half_width,
            *curvatures,
            math.tanh((cos * offset[0] + sin * offset[1]) / POSITION_SCALE),
            math.tanh((-sin * offset[0] + cos * offset[1]) / POSITION_SCALE),
            (cos * velocity[0] + sin * velocity[1]) / max_speed,
            (-sin * velocity[0] + cos * velocity[1]) / max_speed,
            math.tanh(relative_arclength / ARCLENGTH_SCALE),
        ]
    )
    return np.clip(observation, -1.0, 1.0).astype(np.float32)


def car_infos(
    cars: dict[str, Any], poses: dict[str, Pose], arclengths: dict[str, float], lap_length: float
) -> dict[str, dict[str, Any]]:
    """
    Each car's ``info``: ``arclength``, ``laps``, ``track_position``, ``relative_arclength``, ``speed``, ``on_road``,
    ``crashed`` and ``position``, as plain Python values.

    :param lap_length: the length of one lap [m]
    """
    infos = {}
    for agent, other in zip(AGENTS, AGENTS[::-1]):
        car = cars[agent]
        arclength = arclengths[agent]
        infos[agent] = {
            "arclength": float(arclength),
            "laps": math.floor(arclength / lap_length),
            "track_position": float(poses[agent][0]),
            "relative_arclength": float(arclength - arclengths[other]),
            "speed": float(car.speed),
            "on_road": bool(car.on_road),
            "crashed": bool(car.crashed),
            "position": (float(car.position[0]), float(car.position[1])),
        }
    return infos
