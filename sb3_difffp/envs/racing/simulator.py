"""
highway-env's track environments, changed only in how the two cars are put on the road and in how a car holds
its speed range.

highway-env is an optional dependency (the ``games`` extra): this module imports it, so
:class:`~sb3_difffp.envs.racing.RacingEnv` imports this module only when a race is built.
"""

from collections.abc import Callable
from typing import Any

try:
    from highway_env.envs.racetrack_env import RacetrackEnv, RacetrackEnvLarge, RacetrackEnvOval
    from highway_env.vehicle.kinematics import Vehicle
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(
        "racing_v0 runs on highway-env, an optional dependency: pip install 'sb3-difffp[games]' (or highway-env>=1.10)."
    ) from error


class Car(Vehicle):
    """highway-env's kinematic car, whose speed stays inside its speed range."""

    def step(self, dt: float) -> None:
        super().step(dt)
        # highway-env holds the speed range by clipping the acceleration only once the speed is outside it, so a
        # full brake near standstill overshoots below MIN_SPEED (to -0.3 m/s with MIN_SPEED 0) and the car rolls
        # back about 0.3 m over a few seconds: clamp the speed after integrating instead.
        self.speed = min(max(self.speed, self.MIN_SPEED), self.MAX_SPEED)


class TwoCars:
    """
    Puts the two cars on the road with ``place_cars(env, car_class)`` instead of highway-env's stock spawn,
    which puts any car but the first 20 to 50 m along a random lane of the whole network, past the end of the
    shorter lanes (off the road about a quarter of the time on the racetrack), and adds scripted traffic.

    A mixin, first among the bases of a highway-env track environment.
    """

    def __init__(self, place_cars: Callable[[Any, type], list[Any]], config: dict[str, Any], render_mode: str | None):
        self._place_cars = place_cars
        super().__init__(config=config, render_mode=render_mode)

    def _make_vehicles(self) -> None:
        self.controlled_vehicles = self._place_cars(self, Car)
        self.road.vehicles.extend(self.controlled_vehicles)


class RacingRacetrack(TwoCars, RacetrackEnv):
    """``racetrack-v0`` with two cars."""


class RacingOval(TwoCars, RacetrackEnvOval):
    """``racetrack-oval-v0`` with two cars."""


class RacingLarge(TwoCars, RacetrackEnvLarge):
    """``racetrack-large-v0`` with two cars."""


SIMULATORS: dict[str, type] = {"racetrack": RacingRacetrack, "oval": RacingOval, "large": RacingLarge}
"""The simulator of each track of :data:`~sb3_difffp.envs.racing.TRACKS`."""
