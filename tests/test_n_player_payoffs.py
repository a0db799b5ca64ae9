"""The payoff table of a game of three players: one profile of members per entry, every player's return of it."""

import json

import numpy as np
import pytest

from sb3_difffp.envs.general_sum_games import cournot
from sb3_difffp.fictitious_play import PayoffTable
from sb3_difffp.fictitious_play.payoff_solvers import PRDSolver
from sb3_difffp.store import PayoffTableError

AGENTS = ["player_0", "player_1", "player_2"]


class Quantity:
    """Always plays the action ``x``."""

    def __init__(self, x: float):
        self.x = x

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full((len(observation), 1), self.x, dtype=np.float32), state


def played_table(tmp_path, members: int = 2) -> tuple[PayoffTable, dict[str, list[float]]]:
    """Each firm's members play the given actions; every profile of them played."""
    actions = {agent: [-1.0 + 0.5 * (i + m) for m in range(members)] for i, agent in enumerate(AGENTS)}
    table = PayoffTable(tmp_path / "payoffs.json", AGENTS, n_episodes=2, seed=0)
    for agent in AGENTS:
        for m in range(members):
            table.register(agent, m, f"{agent}:{m}")
    table.play(lambda: cournot(n_firms=3), lambda agent, m: Quantity(actions[agent][m]))
    return table, actions


def test_every_profile_keeps_every_players_return(tmp_path):
    table, actions = played_table(tmp_path)
    game = cournot(n_firms=3)
    assert table.missing() == [] and len(table._pairs) == 2**3
    tensor = table.meta_game("player_1", 1)
    assert tensor.shape == (3, 2, 2, 2)
    for profile in np.ndindex(2, 2, 2):
        quantities = [game.quantity(actions[agent][m]) for agent, m in zip(AGENTS, profile)]
        price = game.a - game.b * sum(quantities)
        for player in range(3):
            assert tensor[(player, *profile)] == pytest.approx(quantities[player] * (price - game.c), abs=1e-6)


def test_a_new_member_plays_only_the_profiles_it_is_in(tmp_path):
    table, _ = played_table(tmp_path)
    table.register("player_2", 2, "player_2:2")
    # (k + 2)^n - (k + 1)^n profiles once every player has a new member; here one player's: 2 * 2 profiles.
    assert table.missing() == [(i, j, 2) for i in range(2) for j in range(2)]


def test_round_trip_and_version(tmp_path):
    table, _ = played_table(tmp_path)
    data = json.loads(table.path.read_text())
    assert data["version"] == 2 and all(len(entry) == 9 for entry in data["pairs"])
    loaded = PayoffTable.load(table.path)
    assert loaded.members == table.members and loaded._pairs == table._pairs
    np.testing.assert_array_equal(loaded.meta_game("player_0", 1), table.meta_game("player_0", 1))


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(version=1), r"payoffs.json is invalid: a table of 3 players has version 2, not 1"),
        (lambda d: d["pairs"][0].pop(), r"payoffs.json is invalid: a profile must be 3 indices, 3 means, 3 variances"),
        (lambda d: d["pairs"][0].__setitem__(2, 5), r"payoffs.json is invalid: the pair .* names no profile of listed"),
        (lambda d: d["pairs"][0].__setitem__(8, -1.0), r"payoffs.json is invalid: the pair .* negative variance"),
    ],
)
def test_damaged_tables_refused_naming_the_file(tmp_path, change, message):
    table, _ = played_table(tmp_path)
    data = json.loads(table.path.read_text())
    change(data)
    table.path.write_text(json.dumps(data))
    with pytest.raises(PayoffTableError, match=message):
        PayoffTable.load(table.path)


def test_two_player_table_stays_version_1(tmp_path):
    table = PayoffTable(tmp_path / "payoffs.json", AGENTS[:2], n_episodes=1, seed=0)
    for agent in AGENTS[:2]:
        table.register(agent, 0, f"{agent}:0")
    table.play(cournot, lambda agent, m: Quantity(0.0))
    data = json.loads(table.path.read_text())
    assert data["version"] == 1 and len(data["pairs"][0]) == 6


def test_weights_of_each_player_from_the_n_player_meta_game(tmp_path):
    table, _ = played_table(tmp_path)
    solver = PRDSolver(table, iterations=2000)
    weights = [table.solution(solver, agent, 1) for agent in AGENTS]
    expected = solver.meta_strategies(table.meta_game("player_0", 1), [np.array([0.5, 0.5])] * 3)
    for found, want in zip(weights, expected):
        np.testing.assert_allclose(found, want)


def test_unplayed_profile_refused(tmp_path):
    table, _ = played_table(tmp_path)
    for agent in AGENTS:
        table.register(agent, 2, f"{agent}:2")
    with pytest.raises(PayoffTableError, match=r"has not played the profile \[0, 0, 2\]"):
        table.meta_game("player_0", 2)
    with pytest.raises(PayoffTableError, match=r"lists 3 members of 'player_0', not the 4"):
        table.meta_game("player_0", 3)
