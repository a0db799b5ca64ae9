import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy import stats
from stable_baselines3 import SAC

from sb3_difffp.common.predict import seeded_predict
from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.common.validation import validate_weights
from sb3_difffp.fictitious_play import MixturePolicy

OBS_SPACE = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
ACTION_SPACE = spaces.Box(np.array([-2.0, 0.0], dtype=np.float32), np.array([2.0, 1.0], dtype=np.float32))


class ConstantPolicy:
    """Returns its value for every row, and records the batch size of every call."""

    def __init__(self, value: float):
        self.value = value
        self.calls: list[int] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        first = next(iter(observation.values())) if isinstance(observation, dict) else observation
        self.calls.append(len(first))
        return np.full((len(first), 1), self.value, dtype=np.float32), state


class TorchNoisePolicy:
    """Samples from torch's global RNG, as SB3 models do."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return th.rand(len(observation), 2).numpy(), state


def observations(n: int) -> np.ndarray:
    return np.zeros((n, 3), dtype=np.float32)


@pytest.mark.parametrize(
    ("weights", "problem"),
    [
        ([0.5, -0.1, 0.6], "negative"),
        ([0.5, float("nan")], "NaN"),
        ([0.0, 0.0], "all zero"),
        ([1.0, float("inf")], "infinite"),
    ],
)
def test_invalid_weights(weights, problem):
    with pytest.raises(ValueError, match=problem) as info:
        validate_weights(weights)
    assert np.array2string(np.asarray(weights, dtype=float), separator=", ") in str(info.value)
    with pytest.raises(ValueError, match=problem):
        MixturePolicy([ConstantPolicy(i) for i in range(len(weights))], weights)


def test_valid_weights_are_normalised():
    np.testing.assert_array_equal(validate_weights([0.0, 1.0]), [0.0, 1.0])
    mixture = MixturePolicy([ConstantPolicy(0), ConstantPolicy(1), ConstantPolicy(2)], [0.0, 1.0, 3.0], seed=0)
    np.testing.assert_allclose(mixture.weights, [0.0, 0.25, 0.75])
    np.testing.assert_array_equal(mixture.member_ids, [0, 1, 2])
    with pytest.raises(ValueError, match="2 policies but 3 weights"):
        MixturePolicy([ConstantPolicy(0), ConstantPolicy(1)], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="distinct integers"):
        MixturePolicy([ConstantPolicy(0), ConstantPolicy(1)], [1.0, 1.0], member_ids=[3, 3])


def test_draw_frequencies_match_weights():
    weights = np.array([0.1, 0.2, 0.3, 0.4, 0.0])
    policies = [ConstantPolicy(i) for i in range(len(weights))]
    mixture = MixturePolicy(policies, weights, seed=0)
    n = 20_000
    actions, state = mixture.predict(observations(n), episode_start=np.ones(n, dtype=bool))
    assert state.shape == (n,)
    # Each row plays the member its state names.
    np.testing.assert_array_equal(actions[:, 0], state)
    counts = np.bincount(state, minlength=len(weights))
    assert counts[-1] == 0, "a member of weight 0 was drawn"
    _, p_value = stats.chisquare(counts[:-1], n * weights[:-1])
    assert p_value > 1e-3, (counts, p_value)


def test_one_predict_call_per_member():
    policies = [ConstantPolicy(i) for i in range(3)]
    mixture = MixturePolicy(policies, [1.0, 1.0, 1.0], seed=1)
    _, state = mixture.predict(observations(300))
    assert [len(policy.calls) for policy in policies] == [1, 1, 1]
    assert [policy.calls[0] for policy in policies] == np.bincount(state).tolist()


def test_member_kept_until_episode_start():
    n = 8
    policies = [ConstantPolicy(i) for i in range(4)]
    mixture = MixturePolicy(policies, [1.0, 1.0, 1.0, 1.0], seed=2, member_ids=[10, 11, 12, 13])
    actions, state = mixture.predict(observations(n))
    assert set(state.tolist()) <= {10, 11, 12, 13}
    np.testing.assert_array_equal(actions[:, 0] + 10, state)
    first = state.copy()
    for _ in range(20):
        actions, state = mixture.predict(observations(n), state=state, episode_start=np.zeros(n, dtype=bool))
        np.testing.assert_array_equal(state, first)
        np.testing.assert_array_equal(actions[:, 0] + 10, first)

    # Row 0 starts a new episode at every call: it draws again, the other rows keep their member.
    starts = np.zeros(n, dtype=bool)
    starts[0] = True
    seen = set()
    for _ in range(40):
        _, state = mixture.predict(observations(n), state=state, episode_start=starts)
        np.testing.assert_array_equal(state[1:], first[1:])
        seen.add(int(state[0]))
    assert len(seen) > 1

    with pytest.raises(ValueError, match="not in this mixture"):
        mixture.predict(observations(n), state=np.full(n, 99), episode_start=np.zeros(n, dtype=bool))
    with pytest.raises(ValueError, match="one bool per observation"):
        mixture.predict(observations(n), state=state, episode_start=np.zeros(n + 1, dtype=bool))


def test_seeded_mixture_is_reproducible_and_leaves_torch_rng():
    # One uniform member shared by every mixture, as a pool caches it: each call re-seeds it from the mixture.
    uniform = UniformRandomPolicy(ACTION_SPACE, seed=5)

    def run(seed: int) -> list[np.ndarray]:
        mixture = MixturePolicy([TorchNoisePolicy(), uniform], [0.5, 0.5], seed=seed)
        outputs = []
        state, starts = None, None
        for step in range(4):
            actions, state = mixture.predict(observations(16), state=state, episode_start=starts)
            starts = np.full(16, step % 2 == 1)
            outputs.append(actions)
        return outputs

    th.manual_seed(0)
    before = th.random.get_rng_state()
    first, second = run(seed=7), run(seed=7)
    assert th.equal(th.random.get_rng_state(), before), "the mixture changed torch's global RNG"
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.concatenate(first), np.concatenate(run(seed=8)))

    # The option matters: without it the members draw from the global RNG.
    mixture = MixturePolicy([TorchNoisePolicy()], [1.0], seed=0, isolate_torch_rng=False)
    mixture.predict(observations(4))
    assert not th.equal(th.random.get_rng_state(), before)


def test_reseed_restarts_the_draws():
    mixture = MixturePolicy([ConstantPolicy(i) for i in range(5)], np.ones(5), seed=3)
    first = mixture.draw(50)
    mixture.predict(observations(10))
    mixture.reseed(3)
    np.testing.assert_array_equal(mixture.draw(50), first)
    assert mixture.seed == 3


def test_seeded_predict_with_sac():
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), buffer_size=100, seed=0)
    obs = np.zeros((5, 3), dtype=np.float32)
    before = th.random.get_rng_state()
    a, _ = seeded_predict(model, obs, seed=11)
    b, _ = seeded_predict(model, obs, seed=11)
    c, _ = seeded_predict(model, obs, seed=12)
    assert th.equal(th.random.get_rng_state(), before)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # A real SB3 member in a mixture, with a single (unbatched) observation: SB3's convention, one action back.
    mixture = MixturePolicy([model, UniformRandomPolicy(model.action_space, seed=0)], [0.5, 0.5], seed=0)
    assert mixture.observation_space is model.observation_space
    action, state = mixture.predict(obs[0])
    assert action.shape == model.action_space.shape and state.shape == (1,)


def test_single_observation_and_dict_observations():
    mixture = MixturePolicy([ConstantPolicy(4)], [1.0], seed=0, observation_space=OBS_SPACE)
    action, state = mixture.predict(np.zeros(3, dtype=np.float32))
    assert action.shape == (1,) and action[0] == 4 and state.tolist() == [0]
    dict_space = spaces.Dict({"a": spaces.Box(-1, 1, shape=(2,)), "b": spaces.Box(-1, 1, shape=(1,))})
    mixture = MixturePolicy([ConstantPolicy(4), ConstantPolicy(5)], [1.0, 1.0], seed=0, observation_space=dict_space)
    actions, _ = mixture.predict({"a": np.zeros((6, 2)), "b": np.zeros((6, 1))})
    assert actions.shape == (6, 1)


def test_uniform_random_policy():
    policy = UniformRandomPolicy(ACTION_SPACE, seed=0)
    actions, state = policy.predict(observations(1000), state="kept")
    assert state == "kept"
    assert actions.shape == (1000, 2) and actions.dtype == np.float32
    assert np.all(actions >= ACTION_SPACE.low) and np.all(actions <= ACTION_SPACE.high)
    # Uniform on [-2, 2] x [0, 1]: mean (0, 0.5), standard deviations 4 / sqrt(12) and 1 / sqrt(12).
    standard_error = np.array([4.0, 1.0]) / np.sqrt(12 * 1000)
    assert np.all(np.abs(actions.mean(axis=0) - [0.0, 0.5]) < 4 * standard_error), actions.mean(axis=0)

    single, _ = policy.predict(np.zeros(3, dtype=np.float32))
    assert single.shape == (2,)
    with_space = UniformRandomPolicy(ACTION_SPACE, seed=0, observation_space=spaces.Box(-1, 1, shape=(2, 2)))
    assert with_space.predict(np.zeros((2, 2)))[0].shape == (2,)
    assert with_space.predict(np.zeros((5, 2, 2)))[0].shape == (5, 2)

    policy.reseed(4)
    a = policy.predict(observations(3))[0]
    policy.reseed(4)
    np.testing.assert_array_equal(policy.predict(observations(3))[0], a)
    assert policy.seed == 0, "reseed changes the stream, not the policy's recorded seed"
    # deterministic is ignored: the uniform policy stays the uniform distribution, reproducible through its seed.
    policy.reseed(5)
    deterministic = policy.predict(observations(3), deterministic=True)[0]
    policy.reseed(5)
    np.testing.assert_array_equal(policy.predict(observations(3))[0], deterministic)
    assert len(np.unique(deterministic[:, 0])) == 3, "a sample per row"
    assert not np.array_equal(policy.predict(observations(3), deterministic=True)[0], deterministic), "and per call"

    with pytest.raises(ValueError, match="finite bounds"):
        UniformRandomPolicy(spaces.Box(-np.inf, np.inf, shape=(1,)))
    with pytest.raises(ValueError, match="Box"):
        UniformRandomPolicy(spaces.Discrete(3))
    with pytest.raises(ValueError, match="seed"):
        UniformRandomPolicy(ACTION_SPACE, seed=-1)


def test_draw_from_a_given_generator():
    mixture = MixturePolicy([ConstantPolicy(0), ConstantPolicy(1)], [0.3, 0.7], seed=0, member_ids=[4, 9])
    own = np.random.default_rng(0)
    expected = np.array([4, 9])[np.random.default_rng(5).choice(2, size=20, p=mixture.weights)]
    np.testing.assert_array_equal(mixture.draw(20, np.random.default_rng(5)), expected)
    # The mixture's own generator was left alone.
    np.testing.assert_array_equal(mixture.draw(20), np.array([4, 9])[own.choice(2, size=20, p=mixture.weights)])


def test_predict_member_calls_that_member_once():
    members = [ConstantPolicy(0.2), ConstantPolicy(0.9)]
    mixture = MixturePolicy(members, [0.5, 0.5], member_ids=[3, 7])
    np.testing.assert_array_equal(mixture.predict_member(7, observations(4), seed=1), np.full((4, 1), 0.9, np.float32))
    assert members[0].calls == [] and members[1].calls == [4]


def test_a_pure_strategy_plays_from_the_evaluation_generator():
    policy = ConstantPolicy(0.5)
    pure = MixturePolicy.of(policy)
    rng, untouched = np.random.default_rng(2), np.random.default_rng(2)
    np.testing.assert_array_equal(pure.start_episodes(5, rng), np.zeros(5))
    assert rng.random() == untouched.random()  # nothing to draw
    pure.act_episodes(np.zeros(3, dtype=np.int64), observations(3), rng)
    untouched.integers(2**63 - 1)  # one seed per call
    assert rng.random() == untouched.random()
    assert policy.calls == [3]


def test_a_mixture_restarts_its_generator_from_the_evaluation_generator():
    mixture = MixturePolicy([ConstantPolicy(0), ConstantPolicy(1)], [0.5, 0.5])
    first = mixture.start_episodes(50, np.random.default_rng(4))
    again = mixture.start_episodes(50, np.random.default_rng(4))
    np.testing.assert_array_equal(first, again)
    actions = mixture.act_episodes(first[:10], observations(10), np.random.default_rng(0))
    np.testing.assert_array_equal(actions[:, 0], first[:10].astype(np.float32))


def diffusion_members(n: int, net_arch=(32, 32), algo=None, **policy_kwargs):
    from sb3_difffp import DiffusionQL

    algo = algo or DiffusionQL
    kwargs = dict(net_arch=list(net_arch), **policy_kwargs)
    return [algo("MlpPolicy", "Pendulum-v1", seed=seed, policy_kwargs=kwargs) for seed in range(n)]


@pytest.mark.parametrize("deterministic", [False, True])
def test_stacked_members_act_as_the_members_themselves(deterministic):
    # Diffusion members of one architecture go through one stacked chain; each call's actions are the member's own
    # under the same seed, for any number of rows per member.
    from sb3_difffp import QSM

    for algo, kwargs in ((None, {}), (QSM, {}), (None, {"prediction": "v"})):
        mixture = MixturePolicy(diffusion_members(4, algo=algo, **kwargs), [1, 1, 1, 1], seed=0)
        assert mixture._stack() is not None
        batches = [np.random.default_rng(n).normal(size=(n, 3)).astype(np.float32) for n in (1, 5, 3)]
        ids, seeds = [2, 0, 3], [11, 12, 13]
        torch_state = th.get_rng_state()
        stacked = mixture.predict_members(ids, batches, seeds, deterministic)
        assert th.equal(th.get_rng_state(), torch_state)
        for member, obs, seed, actions in zip(ids, batches, seeds, stacked):
            own = mixture.predict_member(member, obs, seed, deterministic)
            assert actions.shape == own.shape
            np.testing.assert_allclose(actions, own, rtol=0, atol=1e-5)


def test_members_that_predict_different_things_act_alone():
    # An epsilon member and a v member cannot share one chain: the chain reads each output as what it stands for.
    members = diffusion_members(2) + diffusion_members(1, prediction="v")
    mixture = MixturePolicy(members, [1, 1, 1], seed=0)
    assert mixture._stack() is None
    obs = np.random.default_rng(0).normal(size=(3, 3)).astype(np.float32)
    actions = mixture.predict_members([0, 2], [obs, obs], [1, 2], False)
    np.testing.assert_array_equal(actions[1], mixture.predict_member(2, obs, 2, False))


def test_best_of_n_members_stack_their_samples_and_choose_their_deterministic_actions_alone():
    # deterministic_candidates > 1: the deterministic action is chosen by each member's critics, so it is not stacked;
    # samples are, and both equal the member's own.
    members = diffusion_members(3)
    for member in members:
        member.policy.deterministic_candidates = 4
    mixture = MixturePolicy(members, [1, 1, 1], seed=0)
    assert mixture._stack() is not None
    batches = [np.random.default_rng(n).normal(size=(n, 3)).astype(np.float32) for n in (2, 4, 1)]
    for deterministic in (False, True):
        actions = mixture.predict_members([0, 1, 2], batches, [1, 2, 3], deterministic)
        for member, obs, seed, action in zip((0, 1, 2), batches, (1, 2, 3), actions):
            np.testing.assert_allclose(action, mixture.predict_member(member, obs, seed, deterministic), rtol=0, atol=1e-5)


def test_members_that_cannot_share_a_chain_are_called_one_by_one():
    sac = SAC("MlpPolicy", "Pendulum-v1", seed=0, policy_kwargs=dict(net_arch=[8]))
    assert MixturePolicy([sac, *diffusion_members(1)], [1, 1])._stack() is None
    assert MixturePolicy(diffusion_members(1) + diffusion_members(1, net_arch=(16,)), [1, 1])._stack() is None
    mixture = MixturePolicy([sac, sac], [1, 1], seed=0)
    obs = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    for actions, member in zip(mixture.predict_members([0, 1], [obs, obs], [5, 6]), (0, 1)):
        np.testing.assert_array_equal(actions, mixture.predict_member(member, obs, 5 + member))
