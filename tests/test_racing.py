"""Racing on highway-env's tracks: the PettingZoo API, fair starts, scoring, endings, and the highway-env settings."""

import functools
import math
import warnings

import numpy as np
import pytest
from conftest import check_one_fictitious_play_iteration

pytest.importorskip("highway_env")

from pettingzoo.test import parallel_api_test, parallel_seed_test
from stable_baselines3.common.env_checker import check_env

from sb3_difffp.envs import racing_v0
from sb3_difffp.envs.racing import (
    AGENTS,
    CURVATURE_SCALE,
    OBSERVATION_LAYOUT,
    OBSERVATION_SIZE,
    PROGRESS_UNIT,
    TRACKS,
    RacingEnv,
    parallel_env,
    unwrap_arclength,
)
from sb3_difffp.fictitious_play import FPOpponentWrapper

LANE_WIDTH = 5.0
N_LANES = {"racetrack": 2, "oval": 3, "large": 3}
FULL_BRAKE = np.array([-1.0, 0.0], dtype=np.float32)


class ZeroOpponent:
    """An opponent that holds its speed and steers straight: SB3's predict, nothing more."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.zeros((len(observation), 2), dtype=np.float32), state


def drive(observation: np.ndarray, speed: float, max_speed: float = 20.0, lane: int | None = None, n_lanes: int = 2):
    """
    A lane-following driver that reads only the observation: steering feeds forward the track's curvature (with
    highway-env's slip angle) and corrects the heading and lateral errors; throttle tracks ``speed``. It follows
    its nearest lane, or moves to ``lane`` when given.
    """
    own_speed = observation[0] * max_speed
    heading_error = math.atan2(observation[1], observation[2])
    if lane is None:
        lateral_error = observation[3] * LANE_WIDTH / 2
    else:
        target = (2 * lane - (n_lanes - 1)) / n_lanes  # the lane's centre, as a position across the road
        lateral_error = (observation[4] - target) * n_lanes * LANE_WIDTH / 2
    curvature = observation[5] / CURVATURE_SCALE
    # highway-env's car turns at speed * sin(beta) / (length / 2), with slip angle beta = atan(tan(steering) / 2),
    # and moves beta off its heading, towards the inside of the turn: on a bend its heading error is -beta.
    beta = math.asin(float(np.clip(2.5 * curvature, -1.0, 1.0)))
    steering = math.atan(2 * math.tan(beta)) - (heading_error + beta) - math.atan(2.0 * lateral_error / (own_speed + 1.0))
    throttle = (speed - own_speed) / 2.0
    return np.clip([throttle, steering / (math.pi / 4)], -1.0, 1.0).astype(np.float32)


# ----------------------------------------------------------------------------------------------------------------
# The PettingZoo and SB3 protocols


@pytest.mark.parametrize("track", TRACKS)
def test_pettingzoo_api(track):
    with warnings.catch_warnings():
        # The API test reports most problems as warnings: none is expected.
        warnings.simplefilter("error")
        parallel_api_test(parallel_env(track=track, max_steps=25), num_cycles=30)
        parallel_seed_test(lambda: parallel_env(track=track, max_steps=25), num_cycles=30)


@pytest.mark.parametrize("track", TRACKS)
def test_observations_and_infos(track):
    env = parallel_env(track=track, max_steps=50)
    observations, infos = env.reset(seed=0)
    for agent in AGENTS:
        env.action_space(agent).seed(1)
    keys = {"arclength", "laps", "track_position", "relative_arclength", "speed", "on_road", "crashed", "position"}
    for _ in range(120):
        for agent in AGENTS:
            assert env.observation_space(agent).contains(observations[agent])
            assert keys <= set(infos[agent])
            np.testing.assert_array_equal(infos[agent]["position"], env._cars[agent].position)
        if not env.agents:
            assert {infos[agent]["outcome"] for agent in AGENTS} <= {"win", "loss", "draw"}
            observations, infos = env.reset()
            continue
        # Random steering, but mostly forward, so that the cars get to the turns before they leave the road.
        actions = {agent: env.action_space(agent).sample() * np.array([1.0, 0.3], dtype=np.float32) for agent in AGENTS}
        observations, _, _, _, infos = env.step(actions)


def test_spaces_metadata_and_factories():
    env = parallel_env()
    assert isinstance(env, RacingEnv)
    assert env.possible_agents == ["attacker", "defender"]
    assert env.metadata["name"] == "racing_v0" and env.metadata["render_modes"] == ["rgb_array"]
    assert len(OBSERVATION_LAYOUT) == OBSERVATION_SIZE == 13
    for agent in AGENTS:
        assert env.action_space(agent).shape == (2,) and env.action_space(agent).dtype == np.float32
        assert np.all(env.action_space(agent).low == -1) and np.all(env.action_space(agent).high == 1)
        assert env.observation_space(agent).shape == (13,) and env.observation_space(agent).dtype == np.float32
    # PettingZoo's habit.
    assert isinstance(racing_v0.parallel_env(track="oval"), RacingEnv)
    assert racing_v0.parallel_env(track="large", zero_sum=True).zero_sum


def test_single_agent_view_passes_sb3_check_env():
    for learner in AGENTS:
        wrapped = FPOpponentWrapper(parallel_env(max_steps=20), learner, ZeroOpponent())
        check_env(wrapped, warn=True)


# ----------------------------------------------------------------------------------------------------------------
# Starts


@pytest.mark.parametrize("track", TRACKS)
def test_fair_starts(track):
    env = parallel_env(track=track)
    gaps, lanes = [], set()
    for seed in range(30):
        observations, infos = env.reset(seed=seed)
        cars = dict(zip(AGENTS, env.sim.controlled_vehicles))
        for agent, car in cars.items():
            assert car.on_road and not car.crashed and car.lane_index[:2] == ("a", "b")
            assert car.speed == env.start_speed
            # In a lane: on its centre line, aligned with it.
            assert observations[agent][3] == pytest.approx(0.0, abs=1e-6)
            assert observations[agent][1] == pytest.approx(0.0, abs=1e-6) and observations[agent][2] == pytest.approx(1.0)
        gap = infos["defender"]["arclength"] - infos["attacker"]["arclength"]
        assert env.gap_range[0] <= gap <= env.gap_range[1]
        assert infos["attacker"]["relative_arclength"] == pytest.approx(-gap)
        assert observations["attacker"][12] < 0 < observations["defender"][12]
        # The other car is ahead of the attacker, behind the defender.
        assert observations["attacker"][8] > 0 > observations["defender"][8]
        gaps.append(gap)
        lanes.add((cars["attacker"].lane_index[2], cars["defender"].lane_index[2]))
    assert len(set(np.round(gaps, 6))) == 30, "the gap is drawn at each reset"
    assert len(lanes) > 1, "the lanes are drawn at each reset"
    # The same seed, the same start.
    first = env.reset(seed=7)[1]
    again = env.reset(seed=7)[1]
    assert first == again


def test_reset_options_fix_the_start():
    env = parallel_env(track="oval")
    _, infos = env.reset(seed=1, options={"gap": 12.5, "attacker_lane": 2, "defender_lane": 0, "unrelated": 1})
    assert infos["defender"]["arclength"] - infos["attacker"]["arclength"] == pytest.approx(12.5)
    assert [car.lane_index[2] for car in env.sim.controlled_vehicles] == [2, 0]


# ----------------------------------------------------------------------------------------------------------------
# Scoring and endings


def follow_or_brake(env):
    """The attacker follows its lane at top speed; the defender brakes (start them in different lanes)."""
    return {"attacker": lambda observation: drive(observation, env.max_speed), "defender": lambda observation: FULL_BRAKE}


def test_lane_follower_beats_a_braking_car():
    env = parallel_env(track="racetrack", max_steps=40)
    policies = follow_or_brake(env)
    observations, infos = env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 1})
    total = dict.fromkeys(AGENTS, 0.0)
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(
            {agent: policies[agent](observations[agent]) for agent in AGENTS}
        )
        for agent in AGENTS:
            total[agent] += rewards[agent]
            assert infos[agent]["on_road"]
    assert truncations == {"attacker": True, "defender": True} and not any(terminations.values())
    assert infos["attacker"]["relative_arclength"] > 20.0, "the follower overtook the braking car"
    assert infos["attacker"]["outcome"] == "win" and infos["defender"]["outcome"] == "loss"
    assert infos["attacker"]["ended_by"] == "max_steps"
    assert infos["defender"]["speed"] == 0.0
    assert total["attacker"] > 0 > total["defender"]
    assert observations["attacker"][12] > 0 > observations["defender"][12]


def test_zero_sum_rewards_sum_to_zero_every_step():
    env = parallel_env(track="racetrack", zero_sum=True, max_steps=40)
    policies = follow_or_brake(env)
    observations, infos = env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 1})
    start = infos["attacker"]["relative_arclength"]
    total = 0.0
    while env.agents:
        observations, rewards, _, _, infos = env.step({agent: policies[agent](observations[agent]) for agent in AGENTS})
        assert rewards["attacker"] + rewards["defender"] == 0.0
        total += rewards["attacker"]
    # Only the relative term: the returns add up to the change of the relative arclength.
    assert total == pytest.approx((infos["attacker"]["relative_arclength"] - start) / PROGRESS_UNIT)


def test_general_sum_penalises_the_slow_car():
    env = parallel_env(track="racetrack", max_steps=40)
    policies = follow_or_brake(env)
    observations, infos = env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 1})
    slow_steps = 0
    while env.agents:
        previous = infos["attacker"]["relative_arclength"]
        observations, rewards, _, _, infos = env.step({agent: policies[agent](observations[agent]) for agent in AGENTS})
        relative = (infos["attacker"]["relative_arclength"] - previous) / PROGRESS_UNIT
        slow = infos["defender"]["speed"] < env.min_speed
        slow_steps += slow
        assert infos["attacker"]["speed"] >= env.min_speed
        assert rewards["attacker"] == pytest.approx(relative)
        assert rewards["defender"] == pytest.approx(-relative - env.slow_penalty * slow)
        assert rewards["attacker"] + rewards["defender"] == pytest.approx(-env.slow_penalty * slow)
    assert slow_steps > 20


@pytest.mark.parametrize("zero_sum", [False, True])
def test_leaving_the_track_ends_the_race_and_loses(zero_sum):
    env = parallel_env(track="racetrack", zero_sum=zero_sum, max_steps=100)
    observations, infos = env.reset(seed=3)
    hard_left = np.array([1.0, 1.0], dtype=np.float32)
    steps = 0
    while env.agents:
        previous = infos["attacker"]["relative_arclength"]
        observations, rewards, terminations, truncations, infos = env.step(
            {"attacker": hard_left, "defender": drive(observations["defender"], 10.0)}
        )
        steps += 1
    assert steps < 20
    assert terminations == {"attacker": True, "defender": True} and not any(truncations.values())
    assert not infos["attacker"]["on_road"] and infos["defender"]["on_road"]
    assert infos["attacker"]["outcome"] == "loss" and infos["defender"]["outcome"] == "win"
    assert infos["attacker"]["ended_by"] == infos["defender"]["ended_by"] == "off_track"
    relative = (infos["attacker"]["relative_arclength"] - previous) / PROGRESS_UNIT
    assert rewards["attacker"] == pytest.approx(relative - env.off_track_penalty)
    # General-sum: the defender is paid only its progress; zero-sum: the loser's penalty too.
    assert rewards["defender"] == pytest.approx(-relative + env.off_track_penalty * zero_sum)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({agent: np.zeros(2) for agent in AGENTS})


def test_running_into_the_car_ahead_is_the_rear_cars_fault():
    # The defender brake-checks; the attacker, right behind in the same lane, keeps its foot down.
    env = parallel_env(track="oval", max_steps=100)
    _, infos = env.reset(seed=0, options={"gap": 10.0, "attacker_lane": 1, "defender_lane": 1})
    while env.agents:
        previous = infos["attacker"]["relative_arclength"]
        _, rewards, terminations, _, infos = env.step(
            {"attacker": np.array([1.0, 0.0], dtype=np.float32), "defender": FULL_BRAKE}
        )
    assert all(terminations.values()) and infos["attacker"]["crashed"] and infos["defender"]["crashed"]
    assert infos["attacker"]["ended_by"] == "crash"
    assert infos["attacker"]["outcome"] == "loss" and infos["defender"]["outcome"] == "win"
    relative = (infos["attacker"]["relative_arclength"] - previous) / PROGRESS_UNIT
    assert rewards["attacker"] == pytest.approx(relative - env.crash_penalty)
    assert rewards["defender"] == pytest.approx(-relative - env.slow_penalty * (infos["defender"]["speed"] < env.min_speed))


def test_the_defender_is_to_blame_when_it_runs_into_the_attacker():
    # The attacker overtakes in lane 0 while the defender slows down in lane 1, then the attacker moves in front of
    # the defender and stops there; the defender drives into it.
    env = parallel_env(track="oval", max_steps=150)
    observations, infos = env.reset(seed=0, options={"gap": 10.0, "attacker_lane": 0, "defender_lane": 1})
    while env.agents:
        ahead = infos["attacker"]["relative_arclength"]
        if ahead < 15.0:
            actions = {"attacker": drive(observations["attacker"], 20.0), "defender": drive(observations["defender"], 3.0)}
        else:
            actions = {
                "attacker": drive(observations["attacker"], 0.0, lane=1, n_lanes=3),
                "defender": drive(observations["defender"], 20.0),
            }
        observations, _, terminations, _, infos = env.step(actions)
    assert all(terminations.values()) and infos["defender"]["ended_by"] == "crash"
    assert infos["defender"]["outcome"] == "loss" and infos["attacker"]["outcome"] == "win"
    assert infos["attacker"]["relative_arclength"] > 0


def test_a_lapped_car_that_is_run_into_loses():
    # The attacker stops in lane 1 at the start; the defender drives round in lane 1 and runs into it a lap later.
    # The car behind on the track is the defender, but it is a lap ahead in the race: the crawler is to blame.
    env = parallel_env(track="oval", max_steps=300)
    observations, infos = env.reset(seed=0, options={"gap": 10.0, "attacker_lane": 1, "defender_lane": 1})
    while env.agents:
        actions = {"attacker": FULL_BRAKE, "defender": drive(observations["defender"], 20.0, lane=1, n_lanes=3)}
        observations, rewards, terminations, _, infos = env.step(actions)
    assert all(terminations.values()) and infos["attacker"]["ended_by"] == "crash"
    assert infos["defender"]["laps"] - infos["attacker"]["laps"] == 1
    assert infos["attacker"]["relative_arclength"] < -env.lap_length / 2
    assert infos["attacker"]["outcome"] == "loss" and infos["defender"]["outcome"] == "win"
    assert rewards["attacker"] < -env.crash_penalty and rewards["defender"] > 0


# ----------------------------------------------------------------------------------------------------------------
# Arclength


def test_unwrap_arclength():
    assert unwrap_arclength(98.0, 2.0, 100.0) == pytest.approx(102.0)  # across the start line, forward
    assert unwrap_arclength(102.0, 99.0, 100.0) == pytest.approx(99.0)  # and back
    assert unwrap_arclength(250.0, 60.0, 100.0) == pytest.approx(260.0)  # laps are kept
    assert unwrap_arclength(250.0, 45.0, 100.0) == pytest.approx(245.0)
    assert unwrap_arclength(5.0, 95.0, 100.0) == pytest.approx(-5.0)  # backwards over the line from the start


@pytest.mark.parametrize("track", ["racetrack", "oval"])
def test_arclength_counts_laps(track):
    env = parallel_env(track=track, max_steps=150)
    observations, infos = env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 1, "gap": 10.0})
    attacker = env.sim.controlled_vehicles[0]
    lap = env.lap_length
    previous, position = infos["attacker"]["arclength"], attacker.position.copy()
    while env.agents and infos["attacker"]["laps"] < 1:
        observations, _, _, _, infos = env.step({agent: drive(observations[agent], env.max_speed) for agent in AGENTS})
        arclength = infos["attacker"]["arclength"]
        # No jump at the start line, nor at any junction: driving lane 0, the reference line, each step counts the
        # distance driven (to the curvature of the path between two of its points).
        driven = np.linalg.norm(attacker.position - position)
        assert arclength - previous == pytest.approx(driven, abs=0.2)
        assert infos["attacker"]["track_position"] == pytest.approx(arclength % lap, abs=1e-6)
        previous, position = arclength, attacker.position.copy()
    assert env.agents, "both cars drove a lap without leaving the track"
    assert infos["attacker"]["laps"] == 1 and lap < infos["attacker"]["arclength"] < lap + env.max_speed * 0.2
    assert infos["attacker"]["track_position"] < env.max_speed * 0.2


# ----------------------------------------------------------------------------------------------------------------
# highway-env's settings: each key racing_v0 sets does what it is there for (highway-env ignores unknown keys)


def test_highway_env_settings_take_effect():
    env = parallel_env(track="racetrack", max_speed=12.0)
    env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 1})
    sim = env.sim
    attacker, defender = sim.controlled_vehicles

    # observation: the stock one is empty, so computing it costs nothing.
    assert len(sim.observation_type.observe()) == 0
    # action: one continuous action per car, and no other car on the road (the stock spawn adds scripted traffic).
    assert len(sim.action_type.agents_action_types) == 2
    assert sim.road.vehicles == [attacker, defender]

    # policy and simulation frequency: one step is 3 integration steps, 0.2 s.
    position = attacker.position.copy()
    speed = attacker.speed
    env.step({"attacker": np.zeros(2), "defender": np.zeros(2)})
    assert sim.steps == 3 and sim.time == pytest.approx(0.2)
    assert np.linalg.norm(attacker.position - position) == pytest.approx(speed * 0.2)

    # longitudinal: the throttle changes the speed, by 5 m/s^2 for 0.2 s at full throttle or full brake.
    env.step({"attacker": np.array([1.0, 0.0]), "defender": FULL_BRAKE})
    assert attacker.speed == pytest.approx(speed + 1.0) and defender.speed == pytest.approx(speed - 1.0)
    # speed_range: no faster than max_speed...
    for _ in range(3):
        env.step({"attacker": np.array([1.0, 0.0]), "defender": FULL_BRAKE})
    assert attacker.speed == env.max_speed == 12.0
    # ... and no reversing: a full brake stops the car, and it stays put.
    for _ in range(12):
        before = defender.position.copy()
        env.step({"attacker": np.zeros(2), "defender": FULL_BRAKE})
        assert defender.speed >= 0.0
        assert np.dot(defender.position - before, defender.direction) >= 0.0
    assert defender.speed == 0.0

    # lateral: steering turns the car; without it, it keeps its heading.
    heading = attacker.heading
    env.step({"attacker": np.array([0.0, 0.5]), "defender": np.zeros(2)})
    assert attacker.heading > heading + 0.1
    heading = attacker.heading
    env.step({"attacker": np.zeros(2), "defender": np.zeros(2)})
    assert attacker.heading == pytest.approx(heading)


def test_highway_env_never_truncates_first():
    env = parallel_env(track="oval", max_steps=10)
    stock_truncations = []
    stock_step = env.sim.step

    def spy(action):
        result = stock_step(action)
        stock_truncations.append(result[3])
        return result

    env.sim.step = spy
    observations, _ = env.reset(seed=0, options={"attacker_lane": 0, "defender_lane": 2})
    while env.agents:
        observations, _, _, truncations, _ = env.step({agent: drive(observations[agent], 10.0) for agent in AGENTS})
    assert all(truncations.values()) and len(stock_truncations) == 10 and not any(stock_truncations)


def test_oval_is_the_same_track_every_time():
    # highway-env draws the oval's straight from an unseeded RNG unless its length is fixed.
    laps = {parallel_env(track="oval").lap_length for _ in range(3)}
    env = parallel_env(track="oval")
    for seed in range(3):
        env.reset(seed=seed)
        laps.add(env.lap_length)
    assert len(laps) == 1
    assert len(env.sim.road.network.graph["a"]["b"]) == N_LANES["oval"]
    assert env.sim.road.network.graph["a"]["b"][0].length == pytest.approx(101.0)


@pytest.mark.parametrize("track", TRACKS)
def test_track_shapes(track):
    env = parallel_env(track=track)
    assert len(env.track.lanes[0]) == N_LANES[track]
    assert env.lap_length == pytest.approx({"racetrack": 345.3, "oval": 380.0, "large": 549.3}[track], abs=0.1)
    # The curvature the cars see: none on the start straight, and turns of 15 to 25 m radius (observed as 1 to 0.6).
    curvatures = np.array([env.track.curvature_at(s) for s in np.arange(0.0, env.lap_length, 1.0)]) * CURVATURE_SCALE
    assert np.all(curvatures[: int(env.track.lengths[0])] == 0.0)
    assert 0.6 <= np.abs(curvatures).max() <= 1.0


# ----------------------------------------------------------------------------------------------------------------
# Arguments and rendering


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"track": "monza"}, "'racetrack', 'oval', 'large'"),
        ({"max_steps": -1}, "max_steps must be an integer >= 1"),
        ({"max_steps": 0}, "max_steps must be an integer >= 1"),
        ({"max_steps": 2.5}, "max_steps must be an integer >= 1"),
        ({"zero_sum": "yes"}, "zero_sum must be True or False"),
        ({"render_mode": "human"}, r"render_mode must be None or one of \['rgb_array'\]"),
        ({"off_track_penalty": -1.0}, "off_track_penalty must be a finite number >= 0"),
        ({"crash_penalty": float("nan")}, "crash_penalty must be a finite number >= 0"),
        ({"slow_penalty": "0.1"}, "slow_penalty must be a finite number >= 0"),
        ({"max_speed": 0.0}, "max_speed must be a number > 0"),
        ({"min_speed": 25.0}, r"min_speed must be a number in \[0, max_speed\)"),
        ({"start_speed": 30.0}, r"start_speed must be a number in \[0, max_speed\]"),
        ({"gap_range": (3.0, 10.0)}, r"gap_range must be a pair low <= high of numbers in >= 6 m"),
        ({"gap_range": (10.0, 50.0)}, r"gap_range must be a pair low <= high of numbers in \[6, 38\] m"),
        ({"gap_range": 10.0}, r"gap_range must be a pair \(low, high\)"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        parallel_env(**kwargs)


def test_bad_options_and_actions():
    env = parallel_env()
    with pytest.raises(ValueError, match=r"options\['gap'\] must be a number in \[6, 38\] m"):
        env.reset(options={"gap": 100.0})
    with pytest.raises(ValueError, match=r"an integer in 0\.\.1"):
        env.reset(options={"defender_lane": 2})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"needs one action for each of \['attacker', 'defender'\]"):
        env.step({"attacker": np.zeros(2)})
    with pytest.raises(ValueError, match=r"\[throttle, steering\]"):
        env.step({"attacker": np.zeros(3), "defender": np.zeros(2)})
    with pytest.raises(ValueError, match="must be finite"):
        env.step({"attacker": np.array([np.nan, 0.0]), "defender": np.zeros(2)})


def test_render_rgb_array():
    env = parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    env.step({agent: np.zeros(2) for agent in AGENTS})
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.std() > 0, "the road and cars are drawn"
    env.close()
    quiet = parallel_env()
    quiet.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert quiet.render() is None


def test_fictitious_play_runs_on_it_unchanged(tmp_path):
    from stable_baselines3 import SAC

    from sb3_difffp import DiffusionQL

    env_fn = functools.partial(parallel_env, max_steps=20)
    check_one_fictitious_play_iteration(env_fn, {"attacker": DiffusionQL, "defender": SAC}, tmp_path)
