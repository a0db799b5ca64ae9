"""MPE-adversary as a two-player game: the protocol, the layouts, and outcomes of scripted play with known answers."""

import numpy as np
import pytest
from conftest import check_one_fictitious_play_iteration

pytest.importorskip("mpe2")

from pettingzoo.test import parallel_api_test, parallel_seed_test
from stable_baselines3.common.env_checker import check_env

from sb3_difffp.envs import mpe_adversary_v0
from sb3_difffp.envs.mpe_adversary import MPEAdversaryEnv
from sb3_difffp.fictitious_play import FPOpponentWrapper


class Idle:
    """An opponent that applies no force (xy mode) or the no-op (raw mode)."""

    def __init__(self, space):
        self.space = space

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        observation = np.asarray(observation)
        batch = observation.shape[:-1]
        return np.zeros((*batch, *self.space.shape), dtype=np.float32), state


def place(env: MPEAdversaryEnv, goal, good, adversary) -> None:
    """Put the true goal, the good agents and the adversary where a test needs them, velocities at rest."""
    world = env._env.unwrapped.world
    world.agents[0].goal_a.state.p_pos = np.asarray(goal, dtype=np.float64)
    for agent, position in zip(world.agents[1:], good):
        agent.state.p_pos = np.asarray(position, dtype=np.float64)
        agent.state.p_vel = np.zeros(2)
    world.agents[0].state.p_pos = np.asarray(adversary, dtype=np.float64)
    world.agents[0].state.p_vel = np.zeros(2)


def toward(env: MPEAdversaryEnv, target, mover) -> np.ndarray:
    """An xy force that drives ``mover`` to ``target``, easing off near it."""
    return np.clip(3.0 * (np.asarray(target) - mover.state.p_pos), -1.0, 1.0).astype(np.float32)


def play(env: MPEAdversaryEnv, ego_policy, adversary_policy):
    """Play out the episode; return the rewards of every step and the final step's flags and infos."""
    rewards = []
    while env.agents:
        _, reward, terminated, truncated, infos = env.step({"ego": ego_policy(), "adversary": adversary_policy()})
        rewards.append(reward)
    return rewards, terminated, truncated, infos


# The world of the paper's public code: 2 good agents, 3 landmarks, 100-step episodes.
AUTHORS_WORLD = {"N": 2, "n_landmarks": 3, "max_cycles": 100}


@pytest.mark.parametrize("kwargs", [{"action_mode": "xy"}, {"action_mode": "raw"}, AUTHORS_WORLD, {"team": "shared"}])
def test_pettingzoo_api_and_seed(kwargs):
    parallel_api_test(mpe_adversary_v0.parallel_env(**kwargs), num_cycles=100)
    parallel_seed_test(lambda: mpe_adversary_v0.parallel_env(**kwargs))


@pytest.mark.parametrize("learner", ["ego", "adversary"])
def test_wrapped_env_passes_sb3_check_env(learner):
    env = mpe_adversary_v0.parallel_env()
    opponent = "adversary" if learner == "ego" else "ego"
    check_env(FPOpponentWrapper(env, learner, Idle(env.action_space(opponent))))


@pytest.mark.parametrize(
    ("N", "action_mode", "n_landmarks"), [(2, "xy", None), (3, "xy", None), (2, "raw", None), (1, "raw", None), (2, "xy", 3)]
)
def test_spaces(N, action_mode, n_landmarks):
    env = MPEAdversaryEnv(N=N, action_mode=action_mode, n_landmarks=n_landmarks)
    L = N if n_landmarks is None else n_landmarks
    assert env.possible_agents == ["ego", "adversary"]
    assert env.observation_space("ego").shape == (N * (2 + 2 * L + 2 * N),)
    assert env.observation_space("adversary").shape == (2 * L + 2 * N,)
    per_agent, low = (2, -1.0) if action_mode == "xy" else (5, 0.0)
    assert env.action_space("ego").shape == (N * per_agent,)
    assert env.action_space("adversary").shape == (per_agent,)
    assert np.all(env.action_space("ego").low == low) and np.all(env.action_space("ego").high == 1.0)
    observations, _ = env.reset(seed=0)
    for agent in env.possible_agents:
        assert env.observation_space(agent).contains(observations[agent])


@pytest.mark.parametrize("n_landmarks", [2, 3])
def test_observation_layout_is_mpe2s_in_agent_order(n_landmarks):
    env = MPEAdversaryEnv(N=2, n_landmarks=n_landmarks)
    observations, _ = env.reset(seed=3)
    world = env._env.unwrapped.world
    adversary, good = world.agents[0], world.agents[1:]
    goal = adversary.goal_a.state.p_pos
    landmarks = [landmark.state.p_pos for landmark in world.landmarks]
    assert len(landmarks) == n_landmarks and len({tuple(p) for p in landmarks}) == n_landmarks  # placed apart
    size = 2 + 2 * n_landmarks + 4
    for i, agent in enumerate(good):
        block = observations["ego"][size * i : size * (i + 1)]
        others = [adversary] + [other for other in good if other is not agent]
        expected = np.concatenate(
            [goal - agent.state.p_pos]
            + [p - agent.state.p_pos for p in landmarks]
            + [o.state.p_pos - agent.state.p_pos for o in others]
        )
        np.testing.assert_allclose(block, expected, atol=1e-6)
    expected = np.concatenate(
        [p - adversary.state.p_pos for p in landmarks] + [g.state.p_pos - adversary.state.p_pos for g in good]
    )
    np.testing.assert_allclose(observations["adversary"], expected, atol=1e-6)


def test_xy_and_raw_actions_move_agents_the_same_way():
    xy, raw = MPEAdversaryEnv(action_mode="xy", max_cycles=10), MPEAdversaryEnv(action_mode="raw", max_cycles=10)
    rng = np.random.default_rng(0)
    xy.reset(seed=5)
    raw.reset(seed=5)
    # Far apart, so that no outcome ends either episode early.
    for env in (xy, raw):
        place(env, goal=(2.0, 2.0), good=[(-1.0, -1.0), (-1.0, 1.0)], adversary=(1.0, -1.0))

    def as_raw(force):
        x, y = force
        return [0.0, max(-x, 0), max(x, 0), max(-y, 0), max(y, 0)]

    for _ in range(3):
        forces = rng.uniform(-0.3, 0.3, size=(3, 2)).astype(np.float32)
        xy.step({"ego": forces[:2].reshape(-1), "adversary": forces[2]})
        raw.step(
            {
                "ego": np.array(as_raw(forces[0]) + as_raw(forces[1]), dtype=np.float32),
                "adversary": np.array(as_raw(forces[2]), dtype=np.float32),
            }
        )
    for a, b in zip(xy._env.unwrapped.world.agents, raw._env.unwrapped.world.agents):
        np.testing.assert_allclose(a.state.p_pos, b.state.p_pos, atol=1e-6)
        assert np.linalg.norm(a.state.p_vel) > 0


def test_agent_driven_at_the_goal_wins_against_an_idle_adversary():
    env = MPEAdversaryEnv()
    env.reset(seed=0)
    place(env, goal=(0.5, 0.5), good=[(-0.5, -0.5), (-0.8, 0.8)], adversary=(0.9, -0.9))
    world = env._env.unwrapped.world
    rewards, terminated, truncated, infos = play(
        env,
        lambda: np.concatenate([toward(env, (0.5, 0.5), world.agents[1]), np.zeros(2, np.float32)]),
        lambda: np.zeros(2, np.float32),
    )
    assert terminated["ego"] and not truncated["ego"] and len(rewards) < env.max_cycles
    assert infos["ego"] == {"outcome": "win", "reason": "goal"}
    assert infos["adversary"] == {"outcome": "loss", "reason": "goal"}
    assert np.linalg.norm(world.agents[1].state.p_pos - (0.5, 0.5)) <= env.goal_radius


def test_adversary_catching_the_goal_directed_agent_wins():
    env = MPEAdversaryEnv()
    env.reset(seed=0)
    place(env, goal=(0.9, 0.9), good=[(0.0, 0.0), (-0.9, -0.9)], adversary=(-0.6, 0.6))
    world = env._env.unwrapped.world
    _, terminated, _, infos = play(
        env, lambda: np.zeros(4, np.float32), lambda: toward(env, world.agents[1].state.p_pos, world.agents[0])
    )
    assert terminated["adversary"]
    assert infos["adversary"] == {"outcome": "win", "reason": "capture"}
    assert infos["ego"]["outcome"] == "loss"


def test_capture_is_checked_before_the_goal():
    env = MPEAdversaryEnv()
    env.reset(seed=0)
    # The goal-directed agent sits on the goal, and so does the adversary: an interception, not a goal.
    place(env, goal=(0.2, 0.2), good=[(0.2, 0.2), (-0.9, -0.9)], adversary=(0.25, 0.2))
    *_, infos = env.step({"ego": np.zeros(4, np.float32), "adversary": np.zeros(2, np.float32)})
    assert infos["ego"] == {"outcome": "loss", "reason": "capture"}


@pytest.mark.parametrize("decoy_catch", ["failure", "ignore"])
def test_catching_a_decoy(decoy_catch):
    env = MPEAdversaryEnv(decoy_catch=decoy_catch, max_cycles=5)
    env.reset(seed=0)
    # agent_0 is nearer the goal, so agent_1 is the decoy, and the adversary is on it.
    place(env, goal=(0.9, 0.9), good=[(0.3, 0.3), (-0.8, -0.8)], adversary=(-0.8, -0.75))
    rewards, terminated, truncated, infos = play(env, lambda: np.zeros(4, np.float32), lambda: np.zeros(2, np.float32))
    if decoy_catch == "failure":
        assert len(rewards) == 1 and terminated["ego"]
        assert infos["ego"] == {"outcome": "win", "reason": "decoy_capture"}
        assert infos["adversary"]["outcome"] == "loss"
    else:  # play goes on to a draw
        assert len(rewards) == 5 and truncated["ego"] and not terminated["ego"]
        assert infos["ego"] == {"outcome": "draw", "reason": "time"}


def test_draw_at_max_cycles_is_a_truncation():
    env = MPEAdversaryEnv(max_cycles=7)
    env.reset(seed=0)
    place(env, goal=(0.9, 0.9), good=[(-0.9, -0.9), (-0.9, 0.9)], adversary=(0.9, -0.9))
    rewards, terminated, truncated, infos = play(env, lambda: np.zeros(4, np.float32), lambda: np.zeros(2, np.float32))
    assert len(rewards) == 7
    assert truncated == {"ego": True, "adversary": True} and terminated == {"ego": False, "adversary": False}
    assert infos["adversary"] == {"outcome": "draw", "reason": "time"}
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"ego": np.zeros(4, np.float32), "adversary": np.zeros(2, np.float32)})


@pytest.mark.parametrize("reward", ["shaped", "sparse"])
def test_rewards_are_zero_sum_and_follow_the_mode(reward):
    env = MPEAdversaryEnv(reward=reward, outcome_bonus=7.0)
    outcomes = set()
    for seed in range(30):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        while env.agents:
            actions = {agent: rng.uniform(-1, 1, env.action_space(agent).shape).astype(np.float32) for agent in env.agents}
            world = env._env.unwrapped.world
            _, rewards, _, _, infos = env.step(actions)
            assert rewards["ego"] == -rewards["adversary"]
            adversary, good = world.agents[0], world.agents[1:]
            goal = adversary.goal_a.state.p_pos
            shaped = np.linalg.norm(adversary.state.p_pos - goal) - min(np.linalg.norm(g.state.p_pos - goal) for g in good)
            outcome = infos["ego"].get("outcome")
            sign = {"win": 1.0, "loss": -1.0}.get(outcome, 0.0)
            expected = shaped + 7.0 * sign if reward == "shaped" else sign
            assert rewards["ego"] == pytest.approx(expected, abs=1e-9)
        outcomes.add(outcome)
    assert outcomes == {"win", "loss", "draw"}  # random play reaches every outcome in 30 games


def test_the_authors_world_draws_its_goal_among_three_landmarks_and_lasts_100_steps():
    env = MPEAdversaryEnv(**AUTHORS_WORLD)
    goals = set()
    for seed in range(40):
        env.reset(seed=seed)
        world = env._env.unwrapped.world
        goals.add(world.landmarks.index(world.agents[0].goal_a))
    assert goals == {0, 1, 2}
    env.reset(seed=0)
    place(env, goal=(0.9, 0.9), good=[(-0.9, -0.9), (-0.9, 0.9)], adversary=(0.9, -0.9))
    idle = np.zeros(4, np.float32), np.zeros(2, np.float32)
    rewards, terminated, truncated, infos = play(env, lambda: idle[0], lambda: idle[1])
    assert len(rewards) == 100 and truncated["ego"] and not terminated["ego"]
    assert infos["ego"] == {"outcome": "draw", "reason": "time"}


@pytest.mark.parametrize("action_mode", ["xy", "raw"])
def test_a_shared_team_observes_and_acts_row_by_row_as_the_joint_team_does(action_mode):
    joint = MPEAdversaryEnv(N=3, action_mode=action_mode, max_cycles=10)
    shared = MPEAdversaryEnv(N=3, action_mode=action_mode, max_cycles=10, team="shared")
    assert shared.parameter_sharing == {"ego": 3} and joint.parameter_sharing == {}
    per_agent = 2 if action_mode == "xy" else 5
    assert shared.observation_space("ego").shape == (3, 14) and shared.action_space("ego").shape == (3, per_agent)
    assert shared.observation_space("adversary") == joint.observation_space("adversary")
    observations = joint.reset(seed=4)[0], shared.reset(seed=4)[0]
    # Seeded samples: unseeded ones could end the episode (a capture or a goal) before the last step, at random.
    ego_space, adversary_space = shared.action_space("ego"), joint.action_space("adversary")
    ego_space.seed(1)
    adversary_space.seed(2)
    for _ in range(5):
        np.testing.assert_array_equal(observations[1]["ego"], observations[0]["ego"].reshape(3, 14))  # row i: agent_i
        ego, adversary = ego_space.sample(), adversary_space.sample()
        steps = [
            env.step({"ego": action, "adversary": adversary}) for env, action in ((joint, ego.reshape(-1)), (shared, ego))
        ]
        observations = steps[0][0], steps[1][0]
        assert steps[0][1:] == steps[1][1:]  # the same rewards, ends and outcomes: the same moves
        assert not (steps[0][2]["ego"] or steps[0][3]["ego"])  # these seeds play all five steps in both modes


def test_render_rgb_array():
    env = MPEAdversaryEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert MPEAdversaryEnv().render() is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"action_mode": "polar"}, "Unknown action_mode 'polar': choose one of 'xy', 'raw'"),
        ({"reward": "dense"}, "Unknown reward 'dense': choose one of 'shaped', 'sparse'"),
        ({"decoy_catch": "win"}, "Unknown decoy_catch 'win': choose one of 'failure', 'ignore'"),
        ({"goal_radius": -0.1}, "goal_radius must be a finite distance > 0"),
        ({"capture_radius": 0.0}, "capture_radius must be a finite distance > 0"),
        ({"capture_radius": float("nan")}, "capture_radius must be a finite distance > 0"),
        ({"outcome_bonus": -1.0}, "outcome_bonus must be a finite number >= 0"),
        ({"N": 0}, "N must be an integer >= 1"),
        ({"n_landmarks": 0}, "n_landmarks must be an integer >= 1"),
        ({"team": "split"}, "Unknown team 'split': choose one of 'joint', 'shared'"),
        ({"max_cycles": 2.5}, "max_cycles must be an integer >= 1"),
        ({"render_mode": "human"}, "Unknown render_mode 'human'"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MPEAdversaryEnv(**kwargs)


def test_bad_actions():
    env = MPEAdversaryEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="ego's action must hold 4 values"):
        env.step({"ego": np.zeros(3, np.float32), "adversary": np.zeros(2, np.float32)})
    with pytest.raises(ValueError, match="needs one action for each of"):
        env.step({"ego": np.zeros(4, np.float32)})
    with pytest.raises(ValueError, match="must be finite"):
        env.step({"ego": np.full(4, np.nan, np.float32), "adversary": np.zeros(2, np.float32)})


def test_fictitious_play_runs_on_it_unchanged(tmp_path):
    from stable_baselines3 import TD3

    from sb3_difffp import DiffusionQL

    check_one_fictitious_play_iteration(mpe_adversary_v0.parallel_env, {"ego": DiffusionQL, "adversary": TD3}, tmp_path)
