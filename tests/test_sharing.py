"""Players whose agents share one policy (parameter sharing): each agent a slot of the learner, a row of the opponent."""

from typing import Any, ClassVar

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.test import parallel_api_test
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv
from test_wrapper import ConstantPolicy, ObservationPolicy

from sb3_difffp.fictitious_play import FictitiousPlay, FPOpponentVecEnv, FPOpponentWrapper
from sb3_difffp.fictitious_play.evaluation import play_episodes
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.sharing import SharedPolicyVecEnv, TeamParallelEnv, policy_spaces, shared_slots

SLOTS = 3


class TeamGame(ParallelEnv):
    """
    ``"team"``: 3 agents sharing one policy, agent k observing ``[10 k + t]`` at step t; ``"solo"``: one agent observing
    ``[t]``. The team's reward is ``sum_k (k + 1) a_k`` (its agents' actions weighted by their index), the solo's the
    negative; the infos carry the actions the game received. Episodes last ``length`` steps.
    """

    metadata: dict[str, Any] = {"name": "team_game", "render_modes": []}  # noqa: RUF012

    def __init__(self, length: int = 3, sharing: Any = None):
        self.length = length
        self.possible_agents = ["team", "solo"]
        self.agents: list[str] = []
        self.parameter_sharing = {"team": SLOTS} if sharing is None else sharing
        self.observation_spaces = {
            "team": spaces.Box(0.0, 100.0, shape=(SLOTS, 1), dtype=np.float32),
            "solo": spaces.Box(0.0, 100.0, shape=(1,), dtype=np.float32),
        }
        self.action_spaces = {
            "team": spaces.Box(-1.0, 1.0, shape=(SLOTS, 1), dtype=np.float32),
            "solo": spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32),
        }
        self.t = 0

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def _observations(self):
        team = np.array([[10.0 * k + self.t] for k in range(SLOTS)], dtype=np.float32)
        return {"team": team, "solo": np.array([self.t], dtype=np.float32)}

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions):
        team = np.asarray(actions["team"], dtype=np.float64).reshape(SLOTS)
        reward = float(sum((k + 1) * team[k] for k in range(SLOTS)))
        self.t += 1
        done = self.t >= self.length
        infos = {
            agent: {"team_action": team.copy(), "solo_action": float(np.asarray(actions["solo"])[0])} for agent in self.agents
        }
        if done:
            self.agents = []
        flags = dict.fromkeys(self.possible_agents, done)
        return (
            self._observations(),
            {"team": reward, "solo": -reward},
            flags,
            dict.fromkeys(self.possible_agents, False),
            infos,
        )


def test_a_shared_players_policy_has_one_agents_spaces():
    game = TeamGame()
    assert shared_slots(game, "team") == SLOTS and shared_slots(game, "solo") is None
    observation_space, action_space = policy_spaces(game, "team")
    assert observation_space.shape == (1,) and action_space.shape == (1,) and action_space.high[0] == 1.0
    assert policy_spaces(game, "solo") == (game.observation_space("solo"), game.action_space("solo"))


def test_each_agent_is_a_slot_of_the_learners_vectorised_env():
    venv = SharedPolicyVecEnv(FPOpponentVecEnv([TeamGame, TeamGame], "team", ConstantPolicy(0.5)), SLOTS)
    assert venv.num_envs == 2 * SLOTS and venv.observation_space.shape == (1,) and venv.action_space.shape == (1,)
    observations = venv.reset()
    np.testing.assert_array_equal(observations[:, 0], [0, 10, 20] * 2)  # slot i K + k: agent k of copy i
    actions = np.array([[0.1], [0.2], [0.3], [-0.1], [-0.2], [-0.3]], dtype=np.float32)
    for t in range(1, 4):
        observations, rewards, dones, infos = venv.step(actions)
        np.testing.assert_allclose(infos[0]["team_action"], [0.1, 0.2, 0.3], atol=1e-6)  # row k is slot k's action
        np.testing.assert_allclose(infos[SLOTS]["team_action"], [-0.1, -0.2, -0.3], atol=1e-6)
        np.testing.assert_allclose(rewards, [1.4] * SLOTS + [-1.4] * SLOTS, atol=1e-5)  # every slot: the team's reward
        assert dones.tolist() == [t == 3] * (2 * SLOTS)
    for k in range(SLOTS):  # each slot keeps its own row of the terminal observation, and the team's episode record
        assert infos[k]["terminal_observation"].tolist() == [10.0 * k + 3]
        assert infos[k]["episode"]["r"] == pytest.approx(3 * 1.4, abs=1e-4)
    np.testing.assert_array_equal(observations[:, 0], [0, 10, 20] * 2)  # reset with the copies
    assert venv.get_attr("learner") == ["team"] * 6 and venv.env_method("opponent_observation", indices=[4])[0] == [0.0]


def test_a_shared_opponent_acts_for_each_agent_from_its_own_row_with_one_member():
    # ObservationPolicy's action shows the member (its offset) and the row it saw.
    mixture = MixturePolicy([ObservationPolicy(-0.5), ObservationPolicy(0.3)], [0.5, 0.5], member_ids=[3, 7])
    offsets = {3: -0.5, 7: 0.3}
    for venv in (FPOpponentVecEnv([TeamGame] * 4, "solo", mixture), FPOpponentVecEnv([TeamGame], "solo", mixture)):
        venv.seed(0)
        venv.reset()
        seen = set()
        for t in range(6):
            _, _, _, infos = venv.step(np.zeros((venv.num_envs, 1), dtype=np.float32))
            for info in infos:
                member = offsets[info["opponent_id"]]
                seen.add(info["opponent_id"])
                expected = [member + 0.1 * (10 * k + t % 3) for k in range(SLOTS)]
                np.testing.assert_allclose(info["team_action"], expected, atol=1e-5)
        assert seen == {3, 7}


def test_an_evaluation_plays_a_shared_team_row_by_row_with_its_episodes_member():
    mixture = MixturePolicy([ConstantPolicy(-1.0), ConstantPolicy(1.0)], [0.5, 0.5], member_ids=[0, 1])
    returns = play_episodes(TeamGame, {"team": mixture, "solo": ConstantPolicy(0.0)}, n_episodes=40, seed=0)
    # One member for the whole team in an episode: every agent plays -1 or every one +1, 3 steps of -6 or +6.
    assert set(np.round(returns["team"], 4)) == {-18.0, 18.0}
    np.testing.assert_allclose(returns["solo"], -returns["team"])


def test_fictitious_play_learns_one_shared_policy_of_one_agents_spaces(tmp_path):
    kwargs = dict(learning_starts=20, batch_size=16, buffer_size=500, policy_kwargs=dict(net_arch=[8]))
    fp = FictitiousPlay(TeamGame, SAC, kwargs, n_iterations=1, br_timesteps=60, eval_episodes=4, save_dir=tmp_path / "r")
    fp.learn()
    member = fp.pools["team"].policy(1)
    assert member.observation_space.shape == (1,) and member.action_space.shape == (1,)
    actions, _ = member.predict(np.zeros((SLOTS, 1), dtype=np.float32), deterministic=True)
    assert actions.shape == (SLOTS, 1)
    assert fp.history[0]["iteration"] == 1 and np.isfinite(fp.history[0]["exploitability"])


class BudgetSAC(SAC):
    """SAC that notes the total_timesteps of each learn() call, and which player's environment it learns in."""

    calls: ClassVar[list] = []

    def learn(self, total_timesteps, *args, **kwargs):
        BudgetSAC.calls.append((self.env.get_attr("learner")[0], total_timesteps))
        return super().learn(total_timesteps, *args, **kwargs)


def test_budgets_count_game_steps_for_a_shared_team_too(tmp_path, monkeypatch):
    monkeypatch.setattr(BudgetSAC, "calls", [])
    kwargs = dict(learning_starts=0, batch_size=16, buffer_size=500, policy_kwargs=dict(net_arch=[8]))
    options = dict(n_iterations=1, br_timesteps=30, eval_episodes=2, random_prefill=12, evaluation="episodes")
    FictitiousPlay(TeamGame, BudgetSAC, kwargs, save_dir=tmp_path / "run", **options).learn()
    # The team's learner takes K transitions per game step: its prefill and budget are K times the solo's.
    assert BudgetSAC.calls == [("team", 12 * SLOTS), ("team", 30 * SLOTS), ("solo", 12), ("solo", 30)]


@pytest.mark.slow
def test_a_shared_team_run_with_the_authors_loop_resumes_as_an_uninterrupted_one(tmp_path):
    # Round trip: members saved and read back, step-drawn opponents, a prefilled kept buffer; same seed, same run.
    from test_trainer import on_disk

    kwargs = dict(learning_starts=0, batch_size=16, buffer_size=500, policy_kwargs=dict(net_arch=[8]))
    options = dict(
        n_iterations=2,
        br_timesteps=30,
        eval_episodes=3,
        opponent_sampling="step",
        random_prefill=24,
        warm_start=True,
        keep_replay_buffer=True,
    )
    FictitiousPlay(TeamGame, SAC, kwargs, save_dir=tmp_path / "whole", **options).learn()
    FictitiousPlay(TeamGame, SAC, kwargs, save_dir=tmp_path / "resumed", **options).learn(1)
    resumed = FictitiousPlay(TeamGame, SAC, kwargs, save_dir=tmp_path / "resumed", **options).learn()
    assert on_disk(tmp_path / "resumed", agents=("team", "solo")) == on_disk(tmp_path / "whole", agents=("team", "solo"))
    member = resumed.pools["team"].policy(2)
    rows = np.arange(SLOTS, dtype=np.float32)[:, None]
    reloaded = FictitiousPlay(TeamGame, SAC, kwargs, save_dir=tmp_path / "whole", **options).pools["team"].policy(2)
    np.testing.assert_array_equal(member.predict(rows, deterministic=True)[0], reloaded.predict(rows, deterministic=True)[0])


@pytest.mark.parametrize(
    "sharing, message",
    [
        ({"teem": 3}, r"must map players of \['team', 'solo'\] to a number of agents >= 1"),
        ({"team": 0}, "to a number of agents >= 1"),
        ({"team": 2}, r"shares one policy among 2 agents, so its observation space needs one row per agent"),
        ({"solo": 1}, r"'solo' shares one policy among 1 agents, so its observation space needs one row per agent"),
        (["team"], "parameter_sharing must be a dict"),
    ],
)
def test_a_bad_sharing_declaration_is_refused(tmp_path, sharing, message):
    with pytest.raises(ValueError, match=message):
        FictitiousPlay(lambda: TeamGame(sharing=sharing), SAC, save_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_team_is_a_parallel_env_of_its_agents_each_acting_in_its_row():
    team = TeamParallelEnv(FPOpponentWrapper(TeamGame(), "team", ConstantPolicy(0.5)), SLOTS, "team")
    assert team.possible_agents == ["team_0", "team_1", "team_2"]
    assert team.observation_space("team_1") is team.observation_space("team_2") and team.action_space("team_0").shape == (1,)
    parallel_api_test(team, num_cycles=10)
    observations, _ = team.reset(seed=0)
    assert {agent: observation.tolist() for agent, observation in observations.items()} == {
        "team_0": [0.0],
        "team_1": [10.0],
        "team_2": [20.0],
    }
    actions = {"team_0": np.array([0.1]), "team_1": np.array([0.2]), "team_2": np.array([-0.3])}
    _, rewards, terminations, truncations, infos = team.step(actions)
    assert rewards == dict.fromkeys(team.possible_agents, pytest.approx(-0.4, abs=1e-6))  # the team's reward, each
    np.testing.assert_allclose(infos["team_2"]["team_action"], [0.1, 0.2, -0.3], atol=1e-6)  # row k: agent k's action
    assert infos["team_0"]["solo_action"] == 0.5 and infos["team_0"]["TimeLimit.truncated"] is False
    assert not any(terminations.values()) and not any(truncations.values())
    with pytest.raises(ValueError, match=r"step\(\) needs one action for each of \['team_0', 'team_1', 'team_2'\]"):
        team.step({"team_0": np.array([0.1])})


def test_the_learners_view_of_a_team_needs_its_game_copies_and_their_rows():
    copies = DummyVecEnv([lambda: FPOpponentWrapper(TeamGame(), "team", ConstantPolicy(0.5))])
    with pytest.raises(TypeError, match="SharedPolicyVecEnv takes the FPOpponentVecEnv of the learner's game copies, got"):
        SharedPolicyVecEnv(copies, SLOTS)
    with pytest.raises(ValueError, match=r"A team of 2 agents needs observations with one row per agent, shape \(2, ...\)"):
        TeamParallelEnv(FPOpponentWrapper(TeamGame(), "team", ConstantPolicy(0.5)), 2, "team")
