import warnings
from typing import Any

import gymnasium
import gymnasium.utils.env_checker
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3 import SAC
from stable_baselines3.common import env_checker as sb3_env_checker
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_difffp import DiffusionQL
from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.envs import hide_and_seek, saddle_game, sum_game_2d
from sb3_difffp.fictitious_play import CheckpointPool, FPOpponentVecEnv, FPOpponentWrapper, MixturePolicy

GAMES = {"saddle_game": saddle_game, "hide_and_seek": hide_and_seek, "sum_game_2d": sum_game_2d}
LEARNERS = ("player_0", "player_1")
OPPONENT_KINDS = ("uniform_pool", "trained_pool", "mixture", "model")


def tiny(**kwargs: Any) -> dict[str, Any]:
    """Arguments of a tiny SB3 model; a new policy_kwargs each time, since SAC writes into the one it is given."""
    return dict(policy_kwargs=dict(net_arch=[16]), buffer_size=200, batch_size=32, seed=0) | kwargs


def other(learner: str) -> str:
    return "player_1" if learner == "player_0" else "player_0"


class ConstantPolicy:
    """Plays ``value`` in every coordinate of every row: an opponent whose action is known."""

    def __init__(self, value: float, action_dim: int = 1):
        self.value = value
        self.action_dim = action_dim

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full((len(observation), self.action_dim), self.value, dtype=np.float32), state


class ObservationPolicy:
    """Plays ``offset + 0.1 * observation``: an opponent whose action shows which member it is and what it saw."""

    def __init__(self, offset: float):
        self.offset = offset

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return (self.offset + 0.1 * np.asarray(observation, dtype=np.float32)).astype(np.float32), state


def count_calls(policy: Any) -> list[int]:
    """Replace ``policy.predict`` by a spy that records the batch size of every call; return that record."""
    calls: list[int] = []
    predict = policy.predict

    def spy(observation, *args, **kwargs):
        calls.append(len(observation))
        return predict(observation, *args, **kwargs)

    policy.predict = spy
    return calls


class RepeatedGame(ParallelEnv):
    """
    A game of ``length`` steps: every player observes the step count and gets the product of the actions (player_0)
    or its negative; each player's info holds the other's last action. The episode ends by termination, or by
    truncation with ``truncate=True``. ``agents`` and per-agent spaces can be replaced, to build invalid games.
    """

    metadata: dict[str, Any] = {"name": "repeated_game", "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        length: int = 5,
        truncate: bool = False,
        possible_agents: tuple[str, ...] = ("player_0", "player_1"),
        observation_spaces: dict[str, spaces.Space] | None = None,
        action_spaces: dict[str, spaces.Space] | None = None,
    ):
        self.length = length
        self.truncate = truncate
        self.possible_agents = list(possible_agents)
        self.agents: list[str] = []
        box = spaces.Box(0.0, float(length), shape=(1,), dtype=np.float32)
        self.observation_spaces = {agent: box for agent in possible_agents} | (observation_spaces or {})
        self.action_spaces = {agent: spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32) for agent in possible_agents}
        self.action_spaces |= action_spaces or {}
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    def _observations(self) -> dict[str, np.ndarray]:
        return {agent: np.array([self.t], dtype=np.float32) for agent in self.possible_agents}

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        self.t = 0
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions):
        assert set(actions) == set(self.agents), f"actions for {sorted(actions)}, agents {self.agents}"
        self.t += 1
        a, b = float(actions["player_0"][0]), float(actions["player_1"][0])
        done = self.t >= self.length
        terminations = dict.fromkeys(self.agents, done and not self.truncate)
        truncations = dict.fromkeys(self.agents, done and self.truncate)
        infos = {"player_0": {"other_action": b}, "player_1": {"other_action": a}}
        rewards = {"player_0": a * b, "player_1": -a * b}
        if done:
            self.agents = []
        return self._observations(), rewards, terminations, truncations, infos


def uniform_pool(directory, game: ParallelEnv, agent: str, seed: int = 0) -> CheckpointPool:
    return CheckpointPool(
        directory, agent, game.action_space(agent), seed=seed, observation_space=game.observation_space(agent)
    )


@pytest.fixture(scope="module")
def trained_sac(tmp_path_factory):
    """One tiny SAC per game, trained as player_0 against the uniform member; both players share the spaces."""
    models = {}
    for name, make in GAMES.items():
        game = make()
        env = FPOpponentWrapper(game, "player_0", uniform_pool(tmp_path_factory.mktemp(name), game, "player_1"))
        model = SAC("MlpPolicy", env, **tiny(learning_starts=50))
        models[name] = model.learn(100)
    return models


@pytest.fixture(scope="module")
def diffusion_ql(tmp_path_factory):
    """One untrained DiffusionQL per game: a stochastic opponent that samples from torch's RNG."""
    models = {}
    for name, make in GAMES.items():
        game = make()
        env = FPOpponentWrapper(game, "player_0", uniform_pool(tmp_path_factory.mktemp(name), game, "player_1"))
        models[name] = DiffusionQL("MlpPolicy", env, **tiny())
    return models


def make_opponent(kind: str, name: str, game: ParallelEnv, agent: str, tmp_path, trained_sac, diffusion_ql) -> Any:
    if kind == "uniform_pool":
        return uniform_pool(tmp_path / "pool", game, agent)
    if kind == "trained_pool":
        pool = uniform_pool(tmp_path / "pool", game, agent)
        pool.add(trained_sac[name], 1)
        return pool
    if kind == "mixture":
        dim = game.action_space(agent).shape[0]
        return MixturePolicy([ConstantPolicy(-0.5, dim), ConstantPolicy(0.5, dim)], [0.4, 0.6], member_ids=[2, 5])
    return diffusion_ql[name]


def check_both(env: gymnasium.Env) -> None:
    """SB3's and gymnasium's env checkers, with every warning an error except the one about a missing spec."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*Not able to test alternative render modes")
        sb3_env_checker.check_env(env)
        gymnasium.utils.env_checker.check_env(env)


# ------------------------------------------------------------------------------------------------ FPOpponentWrapper


@pytest.mark.parametrize("kind", OPPONENT_KINDS)
@pytest.mark.parametrize("learner", LEARNERS)
@pytest.mark.parametrize("name", sorted(GAMES))
def test_env_checkers(name, learner, kind, tmp_path, trained_sac, diffusion_ql):
    game = GAMES[name]()
    opponent = make_opponent(kind, name, game, other(learner), tmp_path, trained_sac, diffusion_ql)
    env = FPOpponentWrapper(game, learner, opponent)
    assert env.observation_space is game.observation_space(learner)
    assert env.action_space is game.action_space(learner)
    check_both(env)


@pytest.mark.parametrize("truncate", [False, True])
def test_env_checkers_multi_step(truncate):
    mixture = MixturePolicy([ConstantPolicy(-0.5), UniformRandomPolicy(spaces.Box(-1, 1, (1,)), seed=1)], [0.5, 0.5])
    check_both(FPOpponentWrapper(RepeatedGame(truncate=truncate), "player_1", mixture))


@pytest.mark.parametrize("learner", LEARNERS)
@pytest.mark.parametrize("name", sorted(GAMES))
def test_reward_is_the_learners_payoff(name, learner):
    game = GAMES[name]()
    dim = game.action_dim
    b = 0.35
    env = FPOpponentWrapper(game, learner, ConstantPolicy(b, dim))
    obs, info = env.reset(seed=0)
    assert info["opponent_id"] == 0
    np.testing.assert_array_equal(obs, np.zeros(1, dtype=np.float32))
    for a in np.linspace(-1.0, 1.0, 7):
        learner_action = np.full(dim, a, dtype=np.float32)
        opponent_action = np.full(dim, b, dtype=np.float32)
        # The payoff is player_0's: u(player_0's action, player_1's action).
        pair = (learner_action, opponent_action) if learner == "player_0" else (opponent_action, learner_action)
        u = float(game.payoff(pair[0][None].astype(np.float64), pair[1][None].astype(np.float64))[0])
        obs, reward, terminated, truncated, info = env.step(learner_action)
        assert isinstance(reward, float)
        assert reward == pytest.approx(u if learner == "player_0" else -u, abs=1e-6)
        assert terminated is True and truncated is False
        assert info["opponent_id"] == 0
        env.reset()


@pytest.mark.parametrize(
    ("make", "learner", "a", "b", "reward"),
    [
        (saddle_game, "player_0", 0.3, -0.2, -0.06),  # -(0)^2 + (0)^2 + 0.3 * -0.2
        (saddle_game, "player_1", -0.2, 0.3, 0.06),  # player_0 plays 0.3, player_1 -0.2: -u
        (hide_and_seek, "player_0", 0.5, -0.25, 0.75),
        (hide_and_seek, "player_1", -0.25, 0.5, -0.75),
        (saddle_game, "player_0", 0.16, -0.28, -0.058),  # the equilibrium: the game's value
    ],
)
def test_known_rewards(make, learner, a, b, reward):
    env = FPOpponentWrapper(make(), learner, ConstantPolicy(b))
    env.reset(seed=0)
    assert env.step(np.array([a], dtype=np.float32))[1] == pytest.approx(reward, abs=1e-6)


def test_opponent_drawn_with_its_weight():
    # hide_and_seek against a learner at 0 pays |b|: the reward tells which member played.
    values = {3: 0.2, 7: 0.9}
    mixture = MixturePolicy([ConstantPolicy(values[3]), ConstantPolicy(values[7])], [0.25, 0.75], member_ids=[3, 7])
    env = FPOpponentWrapper(hide_and_seek(), "player_0", mixture)
    n = 4000
    ids = []
    env.reset(seed=0)
    for episode in range(n):
        _, reset_info = env.reset() if episode else env.reset(seed=0)
        _, reward, terminated, _, info = env.step(np.zeros(1, dtype=np.float32))
        assert terminated and info["opponent_id"] == reset_info["opponent_id"] == env.opponent_id
        assert reward == pytest.approx(values[info["opponent_id"]], abs=1e-6)
        ids.append(info["opponent_id"])
    ids = np.array(ids)
    assert set(ids.tolist()) == {3, 7}
    frequency = np.mean(ids == 3)
    assert abs(frequency - 0.25) < 4 * np.sqrt(0.25 * 0.75 / n), frequency


def test_zero_weight_member_is_never_drawn(tmp_path):
    game = hide_and_seek()
    mixture = MixturePolicy([ConstantPolicy(0.2), ConstantPolicy(0.9)], [0.0, 1.0], member_ids=[0, 1])
    env = FPOpponentWrapper(game, "player_0", mixture)
    env.reset(seed=0)
    assert {env.reset()[1]["opponent_id"] for _ in range(200)} == {1}


@pytest.mark.parametrize("truncate", [False, True])
def test_opponent_fixed_within_an_episode(truncate):
    offsets = {3: -0.5, 7: 0.3}
    mixture = MixturePolicy([ObservationPolicy(offsets[3]), ObservationPolicy(offsets[7])], [0.5, 0.5], member_ids=[3, 7])
    env = FPOpponentWrapper(RepeatedGame(length=5, truncate=truncate), "player_0", mixture)
    seen = set()
    obs, info = env.reset(seed=0)
    for _ in range(40):
        member = info["opponent_id"]
        seen.add(member)
        np.testing.assert_array_equal(obs, [0.0])
        for t in range(1, 6):
            obs, reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
            # The member of the episode played, on the observation of this step (t - 1 steps done before it).
            b = offsets[member] + 0.1 * (t - 1)
            assert info["opponent_id"] == member == env.opponent_id
            assert info["other_action"] == pytest.approx(b)
            assert reward == pytest.approx(0.5 * b)
            np.testing.assert_array_equal(obs, [float(t)])
            last = t == 5
            assert (terminated, truncated) == ((last and not truncate), (last and truncate))
        obs, info = env.reset()
    assert seen == {3, 7}


def step_sampled_members(env, n_episodes: int, length: int) -> np.ndarray:
    """The member whose action each step of ``n_episodes`` episodes shows (RepeatedGame's other_action)."""
    offsets = {3: -0.5, 7: 0.3}
    rows = []
    env.reset(seed=0)
    for _ in range(n_episodes):
        members = []
        for t in range(1, length + 1):
            _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
            member = info["opponent_id"]
            assert info["other_action"] == pytest.approx(offsets[member] + 0.1 * (t - 1))  # that member acted
            members.append(member)
        rows.append(members)
        env.reset()
    return np.array(rows)


def test_a_step_sampled_opponent_draws_its_member_at_every_step_with_its_weight():
    mixture = MixturePolicy([ObservationPolicy(-0.5), ObservationPolicy(0.3)], [0.25, 0.75], member_ids=[3, 7])
    env = FPOpponentWrapper(RepeatedGame(length=5), "player_0", mixture, opponent_sampling="step")
    members = step_sampled_members(env, n_episodes=800, length=5)
    n = members.size
    assert abs(np.mean(members == 3) - 0.25) < 4 * np.sqrt(0.25 * 0.75 / n)
    # Drawn independently at each step: an episode changes member as often as two independent draws differ.
    changes = np.mean(members[:, 1:] != members[:, :-1])
    assert abs(changes - 2 * 0.25 * 0.75) < 4 * np.sqrt(0.375 * 0.625 / members[:, 1:].size), changes
    # The episode default keeps one member per episode.
    env = FPOpponentWrapper(RepeatedGame(length=5), "player_0", mixture)
    members = step_sampled_members(env, n_episodes=50, length=5)
    assert (members == members[:, :1]).all() and len(np.unique(members[:, 0])) == 2


def test_a_step_sampled_vec_env_draws_per_step_and_is_seeded():
    mixture = MixturePolicy([ObservationPolicy(-0.5), ObservationPolicy(0.3)], [0.5, 0.5], member_ids=[3, 7])

    def members(seed: int) -> list[list[int]]:
        env = vec_env(lambda: RepeatedGame(length=5), mixture, n_envs=4, opponent_sampling="step")
        env.seed(seed)
        env.reset()
        rows = []
        for _ in range(10):
            _, _, _, infos = env.step(np.full((4, 1), 0.5, dtype=np.float32))
            rows.append([info["opponent_id"] for info in infos])
        return rows

    rows = np.array(members(0))
    assert members(0) == rows.tolist() and members(1) != rows.tolist()
    assert (rows[1:5] != rows[0:4]).any()  # within the first episode of some copy the member changed


def test_an_unknown_opponent_sampling_is_refused():
    with pytest.raises(ValueError, match="Unknown opponent_sampling 'agent': choose one of 'episode', 'step'"):
        FPOpponentWrapper(hide_and_seek(), "player_0", ConstantPolicy(0.1), opponent_sampling="agent")


def test_learner_player_1_multi_step():
    env = FPOpponentWrapper(RepeatedGame(length=3), "player_1", ConstantPolicy(0.25))
    env.reset(seed=0)
    for t in range(1, 4):
        _, reward, terminated, _, info = env.step(np.array([-0.8], dtype=np.float32))
        assert reward == pytest.approx(-(0.25 * -0.8))
        assert info["other_action"] == pytest.approx(0.25)
        assert terminated == (t == 3)


def stochastic_mixture(diffusion_ql) -> MixturePolicy:
    uniform = UniformRandomPolicy(spaces.Box(-1.0, 1.0, (1,), dtype=np.float32), seed=0)
    return MixturePolicy([uniform, diffusion_ql["hide_and_seek"]], [0.5, 0.5], member_ids=[0, 1])


def wrapper_trajectory(env: FPOpponentWrapper, seed: int, n_episodes: int = 50) -> list[tuple]:
    """Episodes of hide_and_seek with the learner at 0: each reward is |b|, the opponent's action."""
    trajectory = []
    for episode in range(n_episodes):
        obs, info = env.reset(seed=seed) if episode == 0 else env.reset()
        next_obs, reward, _, _, step_info = env.step(np.zeros(1, dtype=np.float32))
        trajectory.append((obs.tobytes(), info["opponent_id"], next_obs.tobytes(), reward, step_info["opponent_id"]))
    return trajectory


def test_wrapper_deterministic_given_its_seed(diffusion_ql):
    mixture = stochastic_mixture(diffusion_ql)
    rng_state = th.get_rng_state()
    first = wrapper_trajectory(FPOpponentWrapper(hide_and_seek(), "player_0", mixture), seed=7)
    second = wrapper_trajectory(FPOpponentWrapper(hide_and_seek(), "player_0", mixture), seed=7)
    assert th.equal(th.get_rng_state(), rng_state), "stepping the wrapper changed torch's global RNG"
    assert first == second
    # Not vacuous: both members play, the opponent's actions vary, and another seed gives another sequence.
    assert {step[1] for step in first} == {0, 1}
    assert len({step[3] for step in first}) > 25  # the DiffusionQL member clips some samples to 1
    assert wrapper_trajectory(FPOpponentWrapper(hide_and_seek(), "player_0", mixture), seed=8) != first


def test_bare_model_opponent_leaves_torch_rng(diffusion_ql):
    env = FPOpponentWrapper(hide_and_seek(), "player_1", diffusion_ql["hide_and_seek"])
    rng_state = th.get_rng_state()
    first = wrapper_trajectory(env, seed=0, n_episodes=20)
    assert th.equal(th.get_rng_state(), rng_state)
    assert first == wrapper_trajectory(env, seed=0, n_episodes=20)


# ------------------------------------------------------------------------------------------------ FPOpponentVecEnv

N_ENVS = 8


def vec_env(make=hide_and_seek, opponent=None, learner="player_0", n_envs=N_ENVS, **kwargs) -> FPOpponentVecEnv:
    return FPOpponentVecEnv([make for _ in range(n_envs)], learner, opponent, **kwargs)


@pytest.mark.parametrize("kind", ["uniform_pool", "trained_pool"])
def test_vec_env_one_member_one_call_per_step(kind, tmp_path, trained_sac, diffusion_ql):
    game = hide_and_seek()
    pool = make_opponent(kind, "hide_and_seek", game, "player_1", tmp_path, trained_sac, diffusion_ql)
    env = vec_env(opponent=pool)
    assert len(env.opponent.policies) == 1
    calls = count_calls(env.opponent.policies[0])
    env.seed(0)
    obs = env.reset()
    assert obs.shape == (N_ENVS, 1) and obs.dtype == np.float32
    assert len(env.reset_infos) == N_ENVS and all("opponent_id" in info for info in env.reset_infos)
    member_id = env.opponent.member_ids[0]
    for step in range(5):
        obs, rewards, dones, infos = env.step(np.zeros((N_ENVS, 1), dtype=np.float32))
        assert obs.shape == (N_ENVS, 1) and rewards.shape == (N_ENVS,) and dones.shape == (N_ENVS,)
        assert dones.all() and len(infos) == N_ENVS
        assert calls == [N_ENVS] * (step + 1), calls
        for info, reward in zip(infos, rewards):
            assert info["opponent_id"] == member_id
            np.testing.assert_array_equal(info["terminal_observation"], [0.0])
            assert info["TimeLimit.truncated"] is False
            # Monitor rounds episode returns to 6 decimals.
            assert info["episode"]["l"] == 1 and info["episode"]["r"] == pytest.approx(reward, abs=1e-6)


def test_per_env_wrappers_call_once_per_env(tmp_path):
    # The contrast to the batched env: a DummyVecEnv of wrappers runs one forward pass per env per step.
    policy = ConstantPolicy(0.5)
    calls = count_calls(policy)
    env = DummyVecEnv([lambda: FPOpponentWrapper(hide_and_seek(), "player_0", policy) for _ in range(N_ENVS)])
    env.reset()
    env.step(np.zeros((N_ENVS, 1), dtype=np.float32))
    assert calls == [1] * N_ENVS


def test_vec_env_groups_rows_by_member():
    values = {3: 0.2, 7: 0.9}
    members = [ConstantPolicy(values[3]), ConstantPolicy(values[7])]
    mixture = MixturePolicy(members, [0.25, 0.75], member_ids=[3, 7])
    env = vec_env(opponent=mixture)
    calls = [count_calls(policy) for policy in env.opponent.policies]
    env.seed(0)
    env.reset()
    ids = []
    for _ in range(500):
        previous = [len(c) for c in calls]
        _, rewards, dones, infos = env.step(np.zeros((N_ENVS, 1), dtype=np.float32))
        new = [c[n:] for c, n in zip(calls, previous)]
        assert all(len(batch) <= 1 for batch in new), new  # one call per member per step, at most
        assert sum(sum(batch) for batch in new) == N_ENVS
        assert dones.all()
        for info, reward in zip(infos, rewards):
            assert reward == pytest.approx(values[info["opponent_id"]], abs=1e-6)  # row i got its own member's action
            ids.append(info["opponent_id"])
    ids = np.array(ids)
    frequency = np.mean(ids == 3)
    assert abs(frequency - 0.25) < 4 * np.sqrt(0.25 * 0.75 / len(ids)), frequency


@pytest.mark.parametrize("truncate", [False, True])
def test_vec_env_multi_step(truncate):
    offsets = {3: -0.5, 7: 0.3}
    mixture = MixturePolicy([ObservationPolicy(offsets[3]), ObservationPolicy(offsets[7])], [0.5, 0.5], member_ids=[3, 7])
    # Episodes of different lengths put the rows out of phase: rows of one member see different observations.
    lengths = [3, 4, 5, 6]
    env = FPOpponentVecEnv([lambda n=n: RepeatedGame(n, truncate) for n in lengths], "player_1", mixture)
    env.seed(0)
    env.reset()
    current = [info["opponent_id"] for info in env.reset_infos]
    t = [0] * len(lengths)
    seen = set(current)
    for _ in range(40):
        obs, rewards, dones, infos = env.step(np.full((len(lengths), 1), 0.5, dtype=np.float32))
        for i, info in enumerate(infos):
            a = offsets[current[i]] + 0.1 * t[i]
            t[i] += 1
            assert info["opponent_id"] == current[i]
            assert info["other_action"] == pytest.approx(a)
            assert rewards[i] == pytest.approx(-0.5 * a)
            assert dones[i] == (t[i] == lengths[i])
            if dones[i]:
                assert info["TimeLimit.truncated"] is truncate
                np.testing.assert_array_equal(info["terminal_observation"], [lengths[i]])
                np.testing.assert_array_equal(obs[i], [0.0])
                assert info["episode"]["l"] == lengths[i]
                current[i] = env.reset_infos[i]["opponent_id"]
                seen.add(current[i])
                t[i] = 0
            else:
                np.testing.assert_array_equal(obs[i], [t[i]])
    assert seen == {3, 7}


def vec_trajectory(env: FPOpponentVecEnv, seed: int = 0, n_steps: int = 20) -> list[tuple]:
    """As :func:`wrapper_trajectory`, for every row of the vectorised env."""
    env.seed(seed)
    trajectory = [(env.reset().tobytes(), tuple(info["opponent_id"] for info in env.reset_infos))]
    for _ in range(n_steps):
        obs, rewards, dones, infos = env.step(np.zeros((env.num_envs, 1), dtype=np.float32))
        trajectory.append((obs.tobytes(), rewards.tobytes(), dones.tobytes(), tuple(info["opponent_id"] for info in infos)))
    return trajectory


def test_vec_env_same_seed_same_trajectories(diffusion_ql):
    mixture = stochastic_mixture(diffusion_ql)
    env = vec_env(opponent=mixture)
    rng_state = th.get_rng_state()
    first = vec_trajectory(env)
    assert th.equal(th.get_rng_state(), rng_state)
    assert vec_trajectory(env) == first
    assert vec_trajectory(vec_env(opponent=mixture)) == first
    rewards = np.concatenate([np.frombuffer(step[1], dtype=np.float32) for step in first[1:]])
    assert len(np.unique(rewards)) > 100
    assert {member for step in first for member in step[-1]} == {0, 1}
    assert vec_trajectory(env, seed=1) != first


def test_train_on_vec_env(tmp_path):
    game = hide_and_seek()
    env = vec_env(opponent=uniform_pool(tmp_path / "pool", game, "player_1"))
    model = DiffusionQL("MlpPolicy", env, **tiny(learning_starts=50))
    model.learn(100)
    assert model.num_timesteps >= 100
    assert model.replay_buffer.size() > 0
    assert len(model.ep_info_buffer) > 0  # Monitor's episode records reached the logger


def test_vec_env_without_monitor():
    env = vec_env(opponent=ConstantPolicy(0.5), monitor=False, n_envs=2)
    env.reset()
    infos = env.step(np.zeros((2, 1), dtype=np.float32))[3]
    assert all("episode" not in info and "opponent_id" in info for info in infos)


# ------------------------------------------------------------------------------------------------ errors


def vec_env_of(game: ParallelEnv, learner: str, opponent: Any) -> FPOpponentVecEnv:
    return FPOpponentVecEnv([lambda: game], learner, opponent)


@pytest.mark.parametrize("build", [FPOpponentWrapper, vec_env_of])
def test_one_opponent_in_three_players_refused(build):
    game = RepeatedGame(possible_agents=("player_0", "player_1", "player_2"))
    with pytest.raises(ValueError, match=r"A game of 3 players needs one opponent for each other player: give a dict"):
        build(game, "player_0", ConstantPolicy(0.0))


@pytest.mark.parametrize("build", [FPOpponentWrapper, vec_env_of])
def test_one_player_refused(build):
    game = RepeatedGame(possible_agents=("player_0",))
    with pytest.raises(ValueError, match=r"two or more distinct possible_agents, got 1"):
        build(game, "player_0", ConstantPolicy(0.0))


def test_unknown_learner():
    with pytest.raises(ValueError, match=r"Unknown learner 'ego'.*'player_0' and 'player_1'"):
        FPOpponentWrapper(hide_and_seek(), "ego", ConstantPolicy(0.0))


@pytest.mark.parametrize("kind", ["observation", "action"])
@pytest.mark.parametrize("player", LEARNERS)
def test_discrete_space_refused(kind, player):
    game = RepeatedGame(**{f"{kind}_spaces": {player: spaces.Discrete(3)}})
    with pytest.raises(ValueError, match=rf"Player '{player}' has a Discrete {kind} space: .* needs Box spaces"):
        FPOpponentWrapper(game, "player_0", ConstantPolicy(0.0))


@pytest.mark.parametrize("opponent", [object(), "path/to/model.zip", None])
def test_opponent_without_predict(opponent):
    with pytest.raises(TypeError, match=r"must be a CheckpointPool, a MixturePolicy, an SB3 model or any object with SB3's"):
        FPOpponentWrapper(hide_and_seek(), "player_0", opponent)
    with pytest.raises(TypeError, match=type(opponent).__name__):
        vec_env(opponent=opponent, n_envs=1)


def test_vec_env_refuses_a_shared_game():
    # Every copy would step the same game: its state would jump between rows.
    game = RepeatedGame()
    with pytest.raises(ValueError, match=r"same ParallelEnv instance more than once.*not \[lambda: game\] \* n_envs"):
        FPOpponentVecEnv([lambda: game] * 4, "player_0", ConstantPolicy(0.0))
