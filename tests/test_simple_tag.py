"""MPE simple_tag as a shipped game: three pursuers sharing one policy against an evader, the team through SuperSuit."""

from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from test_wrapper import ConstantPolicy

import sb3_difffp
from sb3_difffp.cli import main
from sb3_difffp.envs import simple_tag_v0
from sb3_difffp.envs.games import GAMES
from sb3_difffp.envs.simple_tag import TAG_REWARD, SimpleTagEnv, raw_actions
from sb3_difffp.fictitious_play import FPOpponentVecEnv, SharedPolicyVecEnv
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.sharing import policy_spaces

pytest.importorskip("mpe2")  # the games extra

CONFIG = Path(sb3_difffp.__file__).parent / "zoo_configs" / "fp" / "simple_tag_sac.yml"


def mpe2_simple_tag(**kwargs):
    try:
        from mpe2 import simple_tag_v4 as simple_tag
    except ImportError:
        from mpe2 import simple_tag_v3 as simple_tag
    return simple_tag.parallel_env(continuous_actions=True, **kwargs)


def place(env: SimpleTagEnv, evader, pursuers) -> None:
    """Put the evader and the pursuers at rest where a test needs them, the obstacles far away and apart."""
    world = env._world
    for agent in world.agents:
        agent.state.p_vel = np.zeros(2)
    for agent, position in zip(world.agents, [*pursuers, evader]):
        agent.state.p_pos = np.array(position, dtype=float)
    for i, landmark in enumerate(world.landmarks):
        landmark.state.p_pos = np.array([5.0 + 3 * i, 5.0])


def idle(env: SimpleTagEnv) -> dict[str, np.ndarray]:
    return {agent: np.zeros(env.action_space(agent).shape, np.float32) for agent in env.possible_agents}


def test_the_pursuers_are_one_player_of_three_agents_sharing_one_policy():
    env = simple_tag_v0.parallel_env()
    assert env.possible_agents == list(GAMES["simple_tag"].players) == ["pursuers", "evader"]
    assert env.parameter_sharing == {"pursuers": 3} and env.zero_sum is False and env.max_cycles == 25
    assert env.observation_space("pursuers").shape == (3, 16) and env.observation_space("evader").shape == (14,)
    assert env.action_space("pursuers").shape == (3, 2) and env.action_space("evader").shape == (2,)
    observation_space, action_space = policy_spaces(env, "pursuers")
    assert observation_space.shape == (16,) and action_space.shape == (2,) and action_space.low[0] == -1.0
    raw = SimpleTagEnv(n_pursuers=2, n_obstacles=1, action_mode="raw")
    assert raw.observation_space("pursuers").shape == (2, 12) and raw.observation_space("evader").shape == (10,)
    assert raw.action_space("pursuers").shape == (2, 5) and raw.action_space("evader").low[0] == 0.0


@pytest.mark.parametrize("kwargs", [{}, {"action_mode": "raw", "n_pursuers": 2, "n_obstacles": 0}])
def test_pettingzoo_api(kwargs):
    parallel_api_test(simple_tag_v0.parallel_env(**kwargs), num_cycles=30)
    parallel_seed_test(lambda: simple_tag_v0.parallel_env(**kwargs))


def test_each_row_is_mpe2s_own_agent_seed_for_seed():
    ours, theirs = SimpleTagEnv(max_cycles=10), mpe2_simple_tag(max_cycles=11)
    observations, mpe = ours.reset(seed=3)[0], theirs.reset(seed=3)[0]
    rng = np.random.default_rng(0)
    for _ in range(10):
        for k in range(3):
            np.testing.assert_array_equal(observations["pursuers"][k], mpe[f"adversary_{k}"])
        np.testing.assert_array_equal(observations["evader"], mpe["agent_0"])
        pursuers, evader = rng.uniform(-1, 1, (3, 2)).astype(np.float32), rng.uniform(-1, 1, 2).astype(np.float32)
        observations, rewards, *_ = ours.step({"pursuers": pursuers, "evader": evader})
        forces = raw_actions(np.vstack([pursuers, evader[None]])).astype(np.float32)
        mpe, mpe_rewards, *_ = theirs.step({agent: forces[i] for i, agent in enumerate(theirs.possible_agents)})
        # The team counts once the reward mpe2 gives each pursuer alike.
        assert rewards == {"pursuers": mpe_rewards["adversary_0"], "evader": mpe_rewards["agent_0"]}
        assert mpe_rewards["adversary_0"] == mpe_rewards["adversary_1"] == mpe_rewards["adversary_2"]


def test_a_tag_pays_the_pursuers_what_it_costs_the_evader_and_the_boundary_penalty_goes_to_nobody():
    env = SimpleTagEnv(max_cycles=3)
    env.reset(seed=0)
    place(env, evader=(0.0, 0.0), pursuers=[(0.06, 0.0), (0.5, 0.5), (-0.5, 0.5)])
    push = {"pursuers": np.array([[-1, 0], [0, 0], [0, 0]], np.float32), "evader": np.array([1, 0], np.float32)}
    _, rewards, terminations, truncations, infos = env.step(push)  # one pursuer on the evader, in the centre
    assert rewards == {"pursuers": TAG_REWARD, "evader": -TAG_REWARD} and infos == {"pursuers": {}, "evader": {}}
    assert not any(terminations.values()) and not any(truncations.values())
    place(env, evader=(0.95, 0.0), pursuers=[(-0.5, -0.5), (0.0, 0.5), (-0.5, 0.5)])
    _, rewards, *_ = env.step(idle(env))  # nobody near the evader, which is 0.05 past the edge of the centre
    assert rewards["pursuers"] == 0.0 and rewards["evader"] == pytest.approx(-0.5)
    _, _, terminations, truncations, infos = env.step(idle(env))
    assert truncations == {"pursuers": True, "evader": True} and not any(terminations.values()) and not env.agents
    assert infos["pursuers"] == {"outcome": "win", "reason": "tag", "tags": 1}
    assert infos["evader"] == {"outcome": "loss", "reason": "tag", "tags": 1}


def test_an_evader_never_touched_wins_at_the_time_limit():
    env = SimpleTagEnv(max_cycles=4)
    env.reset(seed=0)
    place(env, evader=(0.0, 0.0), pursuers=[(-0.6, -0.6), (0.6, 0.6), (-0.6, 0.6)])
    for _ in range(4):
        _, rewards, _, truncations, infos = env.step(idle(env))
        assert rewards == {"pursuers": 0.0, "evader": 0.0}
    assert truncations["evader"] and infos["evader"] == {"outcome": "win", "reason": "escape", "tags": 0}
    assert infos["pursuers"]["outcome"] == "loss"
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step(idle(env))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_pursuers": 0}, "n_pursuers must be an integer >= 1 and <= 16, got 0"),
        ({"n_pursuers": 17}, "n_pursuers must be an integer >= 1 and <= 16, got 17"),
        ({"n_obstacles": -1}, "n_obstacles must be an integer >= 0 and <= 16, got -1"),
        ({"n_obstacles": True}, "n_obstacles must be an integer >= 0 and <= 16, got True"),
        ({"n_obstacles": 10**6}, "n_obstacles must be an integer >= 0 and <= 16, got 1000000"),
        ({"max_cycles": 0}, "max_cycles must be an integer >= 1, got 0"),
        ({"action_mode": "polar"}, "Unknown action_mode 'polar': choose one of 'xy', 'raw'"),
        ({"render_mode": "human"}, "Unknown render_mode 'human': choose None or 'rgb_array'"),
    ],
)
def test_bad_arguments_are_refused_in_one_line(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimpleTagEnv(**kwargs)


def test_a_wrong_action_is_refused_with_the_players_name():
    env = SimpleTagEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"pursuers's action must hold 6 values"):
        env.step({"pursuers": np.zeros(4, np.float32), "evader": np.zeros(2, np.float32)})
    with pytest.raises(ValueError, match=r"step\(\) needs one action for each of \['pursuers', 'evader'\]"):
        env.step({"pursuers": np.zeros((3, 2), np.float32)})


def test_the_pursuers_learner_sees_through_supersuit_what_the_copies_give_seed_for_seed():
    # The same copies, the same seeds and the same actions: SharedPolicyVecEnv's slot i K + k is row k of copy i of the
    # plain vectorised copies, its time limits flagged as SB3 flags them, its last infos the finished episode's.
    opponent = MixturePolicy([ConstantPolicy(-0.5, 2), ConstantPolicy(0.5, 2)], [0.5, 0.5], member_ids=[3, 7])
    make = [lambda: SimpleTagEnv(max_cycles=4)] * 2
    shared, plain = (
        SharedPolicyVecEnv(FPOpponentVecEnv(make, "pursuers", opponent), 3),
        FPOpponentVecEnv(make, "pursuers", opponent),
    )
    assert shared.num_envs == 6 and shared.observation_space.shape == (16,) and shared.action_space.shape == (2,)
    assert shared.seed(11) == plain.seed(11) == [11, 12]
    np.testing.assert_array_equal(shared.reset(), plain.reset().reshape(6, 16))
    assert [info["opponent_id"] for info in shared.reset_infos] == [
        info["opponent_id"] for info in plain.reset_infos for _ in range(3)
    ]
    rng, members = np.random.default_rng(0), set()
    for t in range(1, 13):
        actions = rng.uniform(-1, 1, (6, 2)).astype(np.float32)
        observations, rewards, dones, infos = shared.step(actions)
        plain_observations, plain_rewards, plain_dones, plain_infos = plain.step(actions.reshape(2, 3, 2))
        np.testing.assert_array_equal(observations, plain_observations.reshape(6, 16))
        np.testing.assert_array_equal(rewards, np.repeat(plain_rewards, 3))
        assert dones.dtype == bool and dones.tolist() == np.repeat(plain_dones, 3).tolist() == [t % 4 == 0] * 6
        for slot, info in enumerate(infos):
            copy, k = divmod(slot, 3)
            expected = plain_infos[copy]
            assert info["opponent_id"] == expected["opponent_id"] and info["TimeLimit.truncated"] == (t % 4 == 0)
            members.add(info["opponent_id"])
            if t % 4 == 0:
                np.testing.assert_array_equal(info["terminal_observation"], expected["terminal_observation"][k])
                assert info["episode"]["r"] == expected["episode"]["r"] and info["outcome"] == expected["outcome"]
    assert members == {3, 7}


@pytest.mark.slow
def test_a_tiny_run_of_the_shipped_config_goes_through_every_cli_verb(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    tiny = ["--seeds", "0", "--n-iterations", "1", "--br-timesteps", "30", "--eval-episodes", "2", "--no-progress-bar"]
    assert main(["fp", str(CONFIG), "--out", "run", *tiny]) == 0
    assert "fictitious play: simple_tag, sac best responses" in capsys.readouterr().out
    assert (tmp_path / "run" / "seed0" / "history.json").is_file()
    assert main(["exploitability", "run", "--timesteps", "30", "--eval-episodes", "2"]) == 0
    assert "| run | after iteration | seeds | exploitability | pursuers | evader |" in capsys.readouterr().out
    assert main(["tournament", "a=run", "b=run", "--games", "4", "--resamples", "50"]) == 0
    assert "| run | wins as pursuers, over its opponents | wins as evader, over its opponents |" in capsys.readouterr().out
    assert main(["plot", "run"]) == 0
    assert (tmp_path / "run" / "exploitability.png").is_file()
