"""
Racing: two cars on highway-env's race tracks, as a two-player game of relative progress.

The attacker starts behind the defender; each is paid for the arclength it gains on the other, and loses the
race by leaving the track or by running into the other car from behind. highway-env (an optional dependency,
the ``games`` extra) simulates the cars and the road (:mod:`~sb3_difffp.envs.racing.simulator`, imported when a
race is built); :class:`RacingEnv` (:mod:`~sb3_difffp.envs.racing.env`) places the cars, measures progress on the
track's geometry (:mod:`~sb3_difffp.envs.racing.track`), scores both cars, ends the episode (who wins:
:mod:`~sb3_difffp.envs.racing.outcome`) and builds each driver's observation from highway-env's state
(:mod:`~sb3_difffp.envs.racing.observation`), since the stock environment scores and checks only its first car
and its stock observations are not a driver's view. The settings are in :mod:`~sb3_difffp.envs.racing.config`.

PettingZoo's way: ``from sb3_difffp.envs import racing_v0; racing_v0.parallel_env(track="oval")``.
"""

from sb3_difffp.envs.common import StepResult
from sb3_difffp.envs.racing.config import (
    AGENTS,
    ARCLENGTH_SCALE,
    ATTACKER_START,
    CURVATURE_SCALE,
    DRAW_TOLERANCE,
    DT,
    LOOKAHEAD,
    OBSERVATION_LAYOUT,
    OBSERVATION_SIZE,
    POLICY_FREQUENCY,
    POSITION_SCALE,
    PROGRESS_UNIT,
    SIMULATION_FREQUENCY,
    TRACKS,
    highway_config,
)
from sb3_difffp.envs.racing.env import RacingEnv, parallel_env
from sb3_difffp.envs.racing.track import CAR_LENGTH, START_SEGMENT, unwrap_arclength

__all__ = [
    "AGENTS",
    "ARCLENGTH_SCALE",
    "ATTACKER_START",
    "CAR_LENGTH",
    "CURVATURE_SCALE",
    "DRAW_TOLERANCE",
    "DT",
    "LOOKAHEAD",
    "OBSERVATION_LAYOUT",
    "OBSERVATION_SIZE",
    "POLICY_FREQUENCY",
    "POSITION_SCALE",
    "PROGRESS_UNIT",
    "SIMULATION_FREQUENCY",
    "START_SEGMENT",
    "TRACKS",
    "RacingEnv",
    "StepResult",
    "highway_config",
    "parallel_env",
    "unwrap_arclength",
]
