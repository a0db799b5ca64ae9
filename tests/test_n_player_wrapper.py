"""The opponent wrapper in a game of three players: every other seat filled from its own player's average."""

from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.wrapper import FPOpponentVecEnv, FPOpponentWrapper

AGENTS = ("player_0", "player_1", "player_2")


class Constant:
    """Plays ``value`` in every row."""

    def __init__(self, value: float):
        self.value = value

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full((len(observation), 1), self.value, dtype=np.float32), state


class ThreeSum(ParallelEnv):
    """One step: every player is paid the sum of the others' actions times 10 to the power of its seat (so the reward
    shows which member each other seat played)."""

    metadata: dict[str, Any] = {"name": "three_sum", "render_modes": []}  # noqa: RUF012

    def __init__(self):
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> spaces.Space:
        return spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)

    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float32)

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        return {agent: np.zeros(1, dtype=np.float32) for agent in self.agents}, {agent: {} for agent in self.agents}

    def step(self, actions):
        assert set(actions) == set(AGENTS)
        rewards = {agent: float(actions[AGENTS[1]][0]) + 10.0 * float(actions[AGENTS[2]][0]) for agent in AGENTS}
        self.agents = []
        observations = {agent: np.zeros(1, dtype=np.float32) for agent in AGENTS}
        return observations, rewards, dict.fromkeys(AGENTS, True), dict.fromkeys(AGENTS, False), {a: {} for a in AGENTS}


def opponents() -> dict[str, MixturePolicy]:
    # Each seat's members are told apart by the action: player_1 plays 1 or 2, player_2 plays 3 or 4 (weights apart).
    return {
        "player_1": MixturePolicy([Constant(1.0), Constant(2.0)], [0.5, 0.5]),
        "player_2": MixturePolicy([Constant(3.0), Constant(4.0)], [0.2, 0.8]),
    }


def test_every_other_seat_plays_its_own_member():
    env = FPOpponentWrapper(ThreeSum(), "player_0", opponents())
    env.reset(seed=0)
    assert env.opponent_agents == ["player_1", "player_2"]
    seen = set()
    for _ in range(300):
        _, info = env.reset()
        ids = info["opponent_ids"]
        assert info["opponent_id"] == ids["player_1"]
        _, reward, terminated, _, step_info = env.step(np.zeros(1, dtype=np.float32))
        assert terminated and step_info["opponent_ids"] == ids
        assert reward == pytest.approx((1.0 + ids["player_1"]) + 10.0 * (3.0 + ids["player_2"]))
        seen.add((ids["player_1"], ids["player_2"]))
    assert seen == {(0, 0), (0, 1), (1, 0), (1, 1)}  # the two seats draw independently


def test_each_seat_draws_with_its_own_weights():
    env = FPOpponentWrapper(ThreeSum(), "player_1", {"player_0": Constant(0.0), "player_2": opponents()["player_2"]})
    env.reset(seed=1)
    draws = [env.reset()[1]["opponent_ids"]["player_2"] for _ in range(2000)]
    assert np.mean(draws) == pytest.approx(0.8, abs=0.04)


def test_vec_env_plays_as_the_wrappers_do():
    venv = FPOpponentVecEnv([ThreeSum] * 3, "player_0", opponents())
    venv.seed(5)
    venv.reset()
    for _ in range(20):
        ids = [info["opponent_ids"] for info in venv.reset_infos]
        _, rewards, _, _ = venv.step(np.zeros((3, 1), dtype=np.float32))
        expected = [(1.0 + i["player_1"]) + 10.0 * (3.0 + i["player_2"]) for i in ids]
        np.testing.assert_allclose(rewards, expected)


def test_opponents_for_other_players_refused():
    with pytest.raises(ValueError, match=r"The opponents name the players \['player_1'\]; give one for each of"):
        FPOpponentWrapper(ThreeSum(), "player_0", {"player_1": Constant(0.0)})
