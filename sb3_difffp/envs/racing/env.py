"""
The race as a PettingZoo ``ParallelEnv``: :class:`RacingEnv` places the two cars, measures their progress, scores
both and ends the episode. Who wins a race (the car to blame for a crash, the car behind) is in
:mod:`~sb3_difffp.envs.racing.outcome`; each driver's observation and info, built from highway-env's state, in
:mod:`~sb3_difffp.envs.racing.observation`.
"""

import functools
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_difffp.common.validation import is_finite_number, is_int
from sb3_difffp.envs.common import BoxSpacesParallelEnv, StepResult, as_env_action
from sb3_difffp.envs.racing.config import (
    AGENTS,
    ATTACKER_START,
    DT,
    OBSERVATION_SIZE,
    POLICY_FREQUENCY,
    PROGRESS_UNIT,
    TRACKS,
    check_gap_range,
    highway_config,
)
from sb3_difffp.envs.racing.observation import car_infos, observe
from sb3_difffp.envs.racing.outcome import behind, blamed_for_crash, race_outcomes
from sb3_difffp.envs.racing.track import CAR_LENGTH, START_SEGMENT, Track, unwrap_arclength


@functools.cache
def _simulators() -> dict[str, type]:
    """highway-env's track environments, with the cars placed by :class:`RacingEnv`, by track; imported on first use."""
    # highway-env is an optional dependency (the games extra): importing the racing package must not need it.
    from sb3_difffp.envs.racing import simulator

    return simulator.SIMULATORS


class RacingEnv(BoxSpacesParallelEnv):
    """
    Two cars, ``"attacker"`` and ``"defender"``, race on one of highway-env's tracks (:data:`TRACKS`).

    **Start.** Both cars start on the start straight, each on a lane of its own random choice (the same lane or
    not), at ``start_speed`` and aligned with the lane; the attacker starts 5 to 15 m along the straight and the
    defender a random ``gap`` (in ``gap_range``, centre to centre) ahead of it. Everything is drawn from the seed
    of ``reset``. ``reset(options=...)`` may fix ``"gap"`` [m], ``"attacker_lane"`` and ``"defender_lane"``
    (0 = lane 0 of the track); other keys are ignored.

    **Actions.** ``Box(-1, 1, (2,))`` per car: ``[throttle, steering]``, mapped by highway-env to an acceleration
    in [-5, 5] m/s^2 and a steering angle in [-pi/4, pi/4] (positive steering turns towards positive lateral
    offsets), held for one step of 0.2 s (3 integration steps at 15 Hz). Speeds stay in ``[0, max_speed]``:
    cars cannot reverse.

    **Arclength.** Each car's progress is measured along one reference line, lane 0 of every segment, from the
    start of the start straight, and accumulated across laps (:func:`unwrap_arclength`): crossing the start line
    counts on, and ``laps = floor(arclength / lap_length)``.

    **Reward**, per step, for a car ``i`` against the other car ``j``:

    - the change of ``(arclength_i - arclength_j)`` over the step, in car lengths (5 m), so gaining a car length
      on the other car is worth 1 (at most about 0.8 per step at the default top speed);
    - ``-off_track_penalty`` on the step a car leaves the track, ``-crash_penalty`` to the car blamed for a crash;
    - ``-slow_penalty`` on each step a car ends below ``min_speed``.

    With ``zero_sum=True`` only the zero-sum terms remain: the relative term, and the loser's penalty paid to the
    winner (the attacker gets ``x`` and the defender exactly ``-x``). The transfer keeps "leave the track" from
    being a free way out for a car that is falling behind, since the episode ends there.

    **End.** The episode terminates when a car leaves the track (highway-env's ``on_road``: its centre is off the
    lane it is closest to, which on these tracks means off the road; it loses, the other car wins) or on a crash
    between the cars: the car behind in the race, laps counted, is to blame and loses (level within
    0.5 m: a draw), so ramming never pays and the follower must keep its distance; a lapped car must yield to the car
    lapping it. If both cars lose on the same
    step, it is a draw. After ``max_steps`` steps the episode is truncated, and the car ahead in arclength wins
    (level within 0.5 m: a draw). ``info[agent]["outcome"]`` ("win", "loss" or "draw") and
    ``info[agent]["ended_by"]`` ("off_track", "crash" or "max_steps") come with the last step;
    ``info[agent]`` carries ``arclength``, ``laps``, ``track_position``, ``relative_arclength``, ``speed``,
    ``on_road``, ``crashed`` and ``position`` (the car's world x, y [m], for plotting) at every step and at reset.

    **Observation**, ``Box(-1, 1, (13,))`` float32 per car, from its own point of view (the "other car" is the
    opponent); lateral quantities are positive on the side positive steering turns to:

    ====  ====================================================================================================
    0     own speed / ``max_speed``
    1     sin(heading error), the car's heading minus the track's, so 0 when aligned
    2     cos(heading error)
    3     lateral offset to the nearest lane centre / half a lane width (2.5 m)
    4     lateral position across the road / half the road width: -1 and +1 are the edges
    5     curvature of the reference line here, times 15 m (the tightest turn gives +-1)
    6     the same, 10 m ahead along the track
    7     the same, 30 m ahead
    8     the other car's offset ahead along the own car's heading, ``tanh(dx / 25 m)``
    9     the other car's offset sideways in the own car's frame, ``tanh(dy / 25 m)``
    10    the other car's velocity minus the own car's, along the own heading, / ``max_speed``
    11    the same, sideways
    12    the relative arclength, own minus other's, ``tanh(ds / 50 m)``: positive when ahead
    ====  ====================================================================================================

    Values are clipped to [-1, 1]. (:data:`OBSERVATION_LAYOUT` holds the same list.)

    :param track: ``"racetrack"`` (training), ``"oval"`` or ``"large"`` (unseen, for evaluation); see :data:`TRACKS`
    :param zero_sum: keep only the zero-sum reward terms (see above)
    :param max_steps: the episode's length limit in steps of 0.2 s (default 300, one minute: up to about three
        and a half laps of the racetrack, two of the large track)
    :param render_mode: None or ``"rgb_array"`` (``render()`` returns highway-env's 600 x 600 view, centred on the
        attacker, as an H x W x 3 uint8 array)
    :param max_speed: the cars' top speed [m/s] (default 20: 4 m, under a car length, per decision; highway-env's
        cars have no grip limit, so any speed takes any turn, but a simple lane-follower deciding 5 times a second
        stays within about 1.3 m of its lane centre at 20 m/s on all three tracks)
    :param min_speed: the speed below which a car pays ``slow_penalty`` [m/s] (default 5, a quarter of top speed)
    :param start_speed: both cars' speed at the start [m/s] (default 10)
    :param gap_range: the range of the defender's start ahead of the attacker [m] (default 10 to 25: two to five car
        lengths, centre to centre); at least 6 (a car length and a metre)
    :param off_track_penalty: the penalty for leaving the track (default 10: losing ten car lengths)
    :param crash_penalty: the penalty to the car to blame for a crash (default 10)
    :param slow_penalty: the penalty per step below ``min_speed`` (default 0.1)
    """

    metadata: dict[str, Any] = {"name": "racing_v0", "render_modes": ["rgb_array"], "render_fps": POLICY_FREQUENCY}  # noqa: RUF012

    def __init__(
        self,
        track: str = "racetrack",
        zero_sum: bool = False,
        max_steps: int = 300,
        render_mode: str | None = None,
        max_speed: float = 20.0,
        min_speed: float = 5.0,
        start_speed: float = 10.0,
        gap_range: tuple[float, float] = (10.0, 25.0),
        off_track_penalty: float = 10.0,
        crash_penalty: float = 10.0,
        slow_penalty: float = 0.1,
    ):
        if track not in TRACKS:
            raise ValueError(f"Unknown track {track!r}: the tracks are {', '.join(repr(name) for name in TRACKS)}.")
        if not isinstance(zero_sum, bool | np.bool_):
            raise ValueError(f"zero_sum must be True or False, got {zero_sum!r}.")
        if not is_int(max_steps, 1):
            raise ValueError(f"max_steps must be an integer >= 1 (steps of {DT:g} s), got {max_steps!r}.")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}.")
        if not is_finite_number(max_speed) or max_speed <= 0:
            raise ValueError(f"max_speed must be a number > 0 [m/s], got {max_speed!r}.")
        if not is_finite_number(min_speed) or not 0 <= min_speed < max_speed:
            raise ValueError(f"min_speed must be a number in [0, max_speed) = [0, {max_speed}) [m/s], got {min_speed!r}.")
        if not is_finite_number(start_speed) or not 0 <= start_speed <= max_speed:
            raise ValueError(f"start_speed must be a number in [0, max_speed] = [0, {max_speed}] [m/s], got {start_speed!r}.")
        for name, value in (
            ("off_track_penalty", off_track_penalty),
            ("crash_penalty", crash_penalty),
            ("slow_penalty", slow_penalty),
        ):
            if not is_finite_number(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0 (it is subtracted from the reward), got {value!r}.")
        self.track_name = track
        self.zero_sum = bool(zero_sum)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.max_speed = float(max_speed)
        self.min_speed = float(min_speed)
        self.start_speed = float(start_speed)
        self.off_track_penalty = float(off_track_penalty)
        self.crash_penalty = float(crash_penalty)
        self.slow_penalty = float(slow_penalty)
        # The start straight's length is known once the road is built: the gap range is checked against it below.
        self.gap_range = check_gap_range(gap_range, max_gap=math.inf)
        self._options: dict[str, Any] = {}

        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        # One space object per agent, returned as is by the space methods: PettingZoo requires the same object,
        # so that seeding a space sticks.
        self.observation_spaces = {
            agent: spaces.Box(-1.0, 1.0, shape=(OBSERVATION_SIZE,), dtype=np.float32) for agent in AGENTS
        }
        self.action_spaces = {agent: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) for agent in AGENTS}

        # highway-env resets once on construction, which places the cars: the start parameters above come first.
        self.sim = _simulators()[track](self._place_cars, highway_config(track, self.max_steps, self.max_speed), render_mode)
        self.track = Track(self.sim.road.network)
        self.max_gap = self._start_straight_length() - CAR_LENGTH - ATTACKER_START[1]
        self.gap_range = check_gap_range(gap_range, max_gap=self.max_gap)

        self._cars: dict[str, Any] = {}
        self._arclengths = dict.fromkeys(AGENTS, 0.0)
        self._poses: dict[str, tuple[float, float, float, int]] = {}
        self._steps = 0

    @property
    def lap_length(self) -> float:
        """The length of one lap along the reference line [m]."""
        return self.track.lap_length

    # ------------------------------------------------------------------------------------------------------------
    # The PettingZoo ParallelEnv

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self._options = self._check_options(options or {})
        self.sim.reset(seed=seed)
        # The road is rebuilt at every reset: measure on the new one (same geometry, new lane objects).
        self.track = Track(self.sim.road.network)
        self._cars = dict(zip(AGENTS, self.sim.controlled_vehicles))
        self._locate()
        self._arclengths = {agent: self._poses[agent][0] for agent in AGENTS}
        self._steps = 0
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        if not self.agents:
            raise RuntimeError("The race is over: call reset() before step().")
        if set(actions) != set(AGENTS):
            raise ValueError(f"step() needs one action for each of {list(AGENTS)}, got actions for {sorted(actions)}.")
        before = self._arclengths["attacker"] - self._arclengths["defender"]
        self.sim.step(tuple(as_env_action(actions[agent], agent, 2, "2 values, [throttle, steering]") for agent in AGENTS))
        self._steps += 1
        self._locate()
        for agent in AGENTS:
            self._arclengths[agent] = unwrap_arclength(self._arclengths[agent], self._poses[agent][0], self.lap_length)
        after = self._arclengths["attacker"] - self._arclengths["defender"]

        off_track = {agent: not self._cars[agent].on_road for agent in AGENTS}
        blamed = blamed_for_crash(self._cars, self._arclengths)
        penalties = {
            agent: self.off_track_penalty * off_track[agent] + self.crash_penalty * (agent in blamed) for agent in AGENTS
        }
        relative = (after - before) / PROGRESS_UNIT
        if self.zero_sum:
            # The attacker's reward, and exactly its negation for the defender: the loser pays the winner.
            attacker = relative - penalties["attacker"] + penalties["defender"]
            rewards = {"attacker": attacker, "defender": -attacker}
        else:
            rewards = {
                agent: sign * relative - penalties[agent] - self.slow_penalty * (self._cars[agent].speed < self.min_speed)
                for agent, sign in zip(AGENTS, (1.0, -1.0))
            }
        rewards = {agent: float(reward) for agent, reward in rewards.items()}

        losers = {agent for agent in AGENTS if off_track[agent] or agent in blamed}
        terminated = bool(losers)
        truncated = not terminated and self._steps >= self.max_steps
        infos = self._infos()
        if terminated or truncated:
            if terminated:
                ended_by = "off_track" if any(off_track.values()) else "crash"
                outcomes = race_outcomes(losers)
            else:
                ended_by = "max_steps"
                # At the time limit the race goes to the car ahead, laps counted.
                outcomes = race_outcomes(behind(-after))
            for agent in AGENTS:
                infos[agent]["outcome"] = outcomes[agent]
                infos[agent]["ended_by"] = ended_by
            self.agents = []
        observations = self._observations()
        return (
            observations,
            rewards,
            dict.fromkeys(AGENTS, terminated),
            dict.fromkeys(AGENTS, truncated),
            infos,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode: build the env with render_mode='rgb_array'.")
            return None
        image = self.sim.render()
        # highway-env takes a render() as the start of a recording and would also draw the next step's intermediate
        # frames, for nothing here.
        self.sim.enable_auto_render = False
        return image

    def close(self) -> None:
        self.sim.close()

    # ------------------------------------------------------------------------------------------------------------
    # The race

    def _place_cars(self, sim: Any, car_class: type) -> list[Any]:
        """The fair start: both cars in lanes on the start straight, the attacker a random gap behind."""
        rng = sim.np_random
        lanes = sim.road.network.graph[START_SEGMENT[0]][START_SEGMENT[1]]
        # Every draw is made whatever the options, so that the options change only what they name.
        attacker_start = rng.uniform(*ATTACKER_START)
        gap = rng.uniform(*self.gap_range)
        lane_ids = {agent: int(rng.integers(len(lanes))) for agent in AGENTS}
        gap = self._options.get("gap", gap)
        for agent in AGENTS:
            lane_ids[agent] = self._options.get(f"{agent}_lane", lane_ids[agent])
        starts = {"attacker": attacker_start, "defender": attacker_start + gap}
        cars = []
        for agent in AGENTS:
            lane = lanes[lane_ids[agent]]
            car = car_class(sim.road, lane.position(starts[agent], 0.0), lane.heading_at(starts[agent]), self.start_speed)
            car.color = (50, 200, 0) if agent == "attacker" else (200, 0, 150)
            cars.append(car)
        return cars

    def _start_straight_length(self) -> float:
        return float(min(lane.length for lane in self.track.lanes[0]))

    def _check_options(self, options: dict[str, Any]) -> dict[str, Any]:
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}.")
        checked: dict[str, Any] = {}
        if "gap" in options:
            gap = options["gap"]
            if not is_finite_number(gap) or not CAR_LENGTH + 1.0 <= gap <= self.max_gap:
                raise ValueError(
                    f"options['gap'] must be a number in [{CAR_LENGTH + 1.0:g}, {self.max_gap:g}] m on the {self.track_name} "
                    f"track (at least a car length and a metre, and both cars on the start straight), got {gap!r}."
                )
            checked["gap"] = float(gap)
        n_lanes = len(self.track.lanes[0])
        for agent in AGENTS:
            key = f"{agent}_lane"
            if key in options:
                lane = options[key]
                if not is_int(lane, 0) or lane >= n_lanes:
                    raise ValueError(
                        f"options[{key!r}] must be a lane of the {self.track_name} track, an integer in 0..{n_lanes - 1}, "
                        f"got {lane!r}."
                    )
                checked[key] = int(lane)
        return checked

    def _locate(self) -> None:
        self._poses = {agent: self.track.locate(self._cars[agent]) for agent in AGENTS}

    # ------------------------------------------------------------------------------------------------------------
    # What each car sees

    def _observations(self) -> dict[str, np.ndarray]:
        return observe(self.track, self._cars, self._poses, self._arclengths, self.max_speed)

    def _infos(self) -> dict[str, dict[str, Any]]:
        return car_infos(self._cars, self._poses, self._arclengths, self.lap_length)


def parallel_env(
    track: str = "racetrack", zero_sum: bool = False, max_steps: int = 300, render_mode: str | None = None, **kwargs: Any
) -> RacingEnv:
    """
    The two-car race, PettingZoo's way: ``from sb3_difffp.envs import racing_v0; racing_v0.parallel_env(...)``.

    :param track: ``"racetrack"``, ``"oval"`` or ``"large"`` (see :data:`TRACKS`)
    :param zero_sum: keep only the zero-sum reward terms
    :param max_steps: the episode's length limit in steps of 0.2 s
    :param render_mode: None or ``"rgb_array"``
    :param kwargs: the other arguments of :class:`RacingEnv` (speeds, gap range, penalties)
    """
    return RacingEnv(track=track, zero_sum=zero_sum, max_steps=max_steps, render_mode=render_mode, **kwargs)
