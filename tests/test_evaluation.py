import numpy as np
import pytest
import torch as th
from conftest import SpacesEnv
from gymnasium import spaces
from stable_baselines3 import SAC

from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.envs.one_shot import hide_and_seek, saddle_game
from sb3_difffp.fictitious_play import MixturePolicy, expected_return, play_episodes
from sb3_difffp.fictitious_play.evaluation import expected_returns

BOX = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


class ConstantPolicy:
    """Plays the same action for every observation."""

    def __init__(self, action: float):
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full((len(observation), 1), self.action, dtype=np.float32), state


class FailingPolicy:
    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        raise AssertionError("a member of weight 0 was played")


def saddle(a: float, b: float) -> float:
    return -((a - 0.3) ** 2) + (b + 0.2) ** 2 + a * b


def constants(actions: list[float], weights: list[float], seed: int = 0) -> MixturePolicy:
    return MixturePolicy([ConstantPolicy(action) for action in actions], weights, seed=seed)


@pytest.fixture(scope="module")
def sac():
    return SAC("MlpPolicy", SpacesEnv(BOX, BOX), policy_kwargs=dict(net_arch=[8]), buffer_size=100, seed=0)


@pytest.mark.parametrize("a, b", [(0.5, -0.5), (-1.0, 1.0), (0.25, 0.0)])
def test_constant_policies_get_the_payoff(a, b):
    returns = play_episodes(saddle_game, {"player_0": ConstantPolicy(a), "player_1": ConstantPolicy(b)}, 7, seed=3)
    assert set(returns) == {"player_0", "player_1"}
    assert returns["player_0"].shape == (7,)
    np.testing.assert_array_equal(returns["player_0"], np.full(7, saddle(a, b)))
    np.testing.assert_array_equal(returns["player_1"], np.full(7, -saddle(a, b)))


def test_actions_are_clipped_by_the_game():
    returns = play_episodes(hide_and_seek, {"player_0": ConstantPolicy(3.0), "player_1": ConstantPolicy(-0.5)}, 2)
    np.testing.assert_array_equal(returns["player_0"], [1.5, 1.5])


def test_missing_policy_raises():
    with pytest.raises(ValueError, match=r"No policy for player\(s\) \['player_1'\]"):
        play_episodes(saddle_game, {"player_0": ConstantPolicy(0.0)}, 3)
    with pytest.raises(ValueError, match=r"\['player_0', 'player_1'\]"):
        play_episodes(saddle_game, {}, 3)


@pytest.mark.parametrize("stochastic", ["uniform", "sac"])
def test_same_seed_same_returns(sac, stochastic):
    def policies():
        hider = UniformRandomPolicy(BOX, seed=11) if stochastic == "uniform" else sac
        return {"player_0": hider, "player_1": UniformRandomPolicy(BOX, seed=5)}

    torch_state = th.random.get_rng_state()
    first = play_episodes(saddle_game, policies(), 16, seed=42)
    second = play_episodes(saddle_game, policies(), 16, seed=42)
    other = play_episodes(saddle_game, policies(), 16, seed=43)
    assert th.equal(th.random.get_rng_state(), torch_state), "play_episodes changed torch's global RNG"
    for agent in first:
        np.testing.assert_array_equal(first[agent], second[agent])
        assert len(np.unique(first[agent])) == 16, "the policies should be stochastic"
        assert not np.array_equal(first[agent], other[agent])
    np.testing.assert_allclose(first["player_0"], -first["player_1"], rtol=0, atol=1e-12)


def test_mixture_draws_one_member_per_episode():
    # Hide and seek against a seeker at 0: the hider's return is |a|, so each episode tells which member played.
    hider = constants([0.25, 0.5], [0.25, 0.75])
    returns = play_episodes(hide_and_seek, {"player_0": hider, "player_1": ConstantPolicy(0.0)}, 400, seed=1)["player_0"]
    assert set(returns) == {0.25, 0.5}
    assert abs(np.mean(returns == 0.5) - 0.75) < 0.07
    again = play_episodes(hide_and_seek, {"player_0": hider, "player_1": ConstantPolicy(0.0)}, 400, seed=1)["player_0"]
    np.testing.assert_array_equal(returns, again)


def test_average_strategy_of_a_mixture_and_of_a_policy():
    mixture = constants([-1.0, 1.0], [1.0, 3.0])
    assert MixturePolicy.of(mixture) is mixture and not mixture.pure
    assert [member.action for member in mixture.policies] == [-1.0, 1.0]
    np.testing.assert_allclose(mixture.weights, [0.25, 0.75])
    single = ConstantPolicy(0.5)
    pure = MixturePolicy.of(single)
    assert pure.pure and pure.policies == [single]
    np.testing.assert_array_equal(pure.weights, [1.0])
    np.testing.assert_array_equal(pure.member_ids, [0])
    with pytest.raises(TypeError, match="has none"):
        MixturePolicy.of(object())


def test_expected_return_of_the_equilibrium_hider():
    # The hider at -1 and +1 with probability 1/2 earns exactly 1 against any seeker.
    hider = constants([-1.0, 1.0], [0.5, 0.5])
    assert expected_return(hide_and_seek, "player_0", hider, ConstantPolicy(0.0), 5) == (1.0, 0.0)
    # Against the seeker (0.25 at -1, 0.75 at +1): 0.5 * 0.75 * 2 + 0.5 * 0.25 * 2 = 1.
    seeker = constants([-1.0, 1.0], [0.25, 0.75])
    mean, se = expected_return(hide_and_seek, "player_0", hider, seeker, 5)
    assert mean == pytest.approx(1.0, abs=1e-12) and se == 0.0
    mean, se = expected_return(hide_and_seek, "player_1", seeker, hider, 5)
    assert mean == pytest.approx(-1.0, abs=1e-12) and se == 0.0


def test_expected_return_is_the_weighted_sum_of_pairwise_payoffs():
    # Hider (0.25 at -1, 0.75 at 0.5) against seeker (0.4 at 0, 0.6 at 1):
    # 0.25 * (0.4 * 1 + 0.6 * 2) + 0.75 * (0.4 * 0.5 + 0.6 * 0.5) = 0.4 + 0.375 = 0.775.
    hider = constants([-1.0, 0.5], [0.25, 0.75])
    seeker = constants([0.0, 1.0], [0.4, 0.6])
    mean, se = expected_return(hide_and_seek, "player_0", hider, seeker, 3, seed=9)
    assert mean == pytest.approx(0.775, abs=1e-12) and se == 0.0
    mean, se = expected_return(hide_and_seek, "player_1", seeker, hider, 3, seed=9)
    assert mean == pytest.approx(-0.775, abs=1e-12) and se == 0.0


def test_expected_return_on_the_saddle_game():
    hider = constants([0.5, -0.5], [0.3, 0.7])
    mean, se = expected_return(saddle_game, "player_0", hider, ConstantPolicy(0.125), 4)
    assert mean == pytest.approx(0.3 * saddle(0.5, 0.125) + 0.7 * saddle(-0.5, 0.125), abs=1e-12)
    assert se == 0.0


def test_zero_weight_members_are_not_played():
    hider = MixturePolicy([ConstantPolicy(1.0), FailingPolicy()], [1.0, 0.0])
    seeker = MixturePolicy([FailingPolicy(), ConstantPolicy(0.5)], [0.0, 1.0])
    assert expected_return(hide_and_seek, "player_0", hider, seeker, 4) == (0.5, 0.0)


def test_standard_error_of_a_stochastic_policy():
    hider = UniformRandomPolicy(BOX, seed=2)
    seeker = ConstantPolicy(0.0)
    mean, se = expected_return(hide_and_seek, "player_0", hider, seeker, 50, seed=8)
    returns = play_episodes(hide_and_seek, {"player_0": hider, "player_1": seeker}, 50, seed=8)["player_0"]
    assert mean == pytest.approx(returns.mean(), abs=1e-12)
    assert se == pytest.approx(returns.std(ddof=1) / np.sqrt(50), abs=1e-12)
    # |a| with a uniform on [-1, 1]: mean 1/2, variance 1/12.
    assert mean == pytest.approx(0.5, abs=4 * np.sqrt(1 / 12 / 50))
    assert se > 0
    assert expected_return(hide_and_seek, "player_0", hider, seeker, 1, seed=8)[1] == 0.0


def test_expected_return_uses_the_same_episodes_for_every_pair():
    # Two copies of the same stochastic member are one member: the mixture's mean is that member's mean.
    uniform = UniformRandomPolicy(BOX, seed=4)
    mixture = MixturePolicy([uniform, UniformRandomPolicy(BOX, seed=4)], [0.5, 0.5])
    single = expected_return(hide_and_seek, "player_0", uniform, ConstantPolicy(0.3), 20, seed=6)[0]
    mixed = expected_return(hide_and_seek, "player_0", mixture, ConstantPolicy(0.3), 20, seed=6)[0]
    assert mixed == pytest.approx(single, abs=1e-12)


def test_expected_returns_of_a_profile_are_each_players_expected_return():
    game = hide_and_seek()
    space = game.action_space("player_0")
    hider = MixturePolicy([UniformRandomPolicy(space, seed=1), UniformRandomPolicy(space, seed=2)], [0.3, 0.7])
    seeker = MixturePolicy([UniformRandomPolicy(space, seed=3), UniformRandomPolicy(space, seed=4)], [0.5, 0.5])
    both = expected_returns(hide_and_seek, {"player_0": hider, "player_1": seeker}, 20, seed=5)
    alone_0 = expected_return(hide_and_seek, "player_0", hider, seeker, 20, seed=5)
    alone_1 = expected_return(hide_and_seek, "player_1", seeker, hider, 20, seed=5)
    np.testing.assert_allclose(both["player_0"], alone_0, rtol=1e-12)
    np.testing.assert_allclose(both["player_1"], alone_1, rtol=1e-12)
    assert both["player_0"][0] == pytest.approx(-both["player_1"][0])  # zero-sum
