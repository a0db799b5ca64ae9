import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

from sb3_difffp.diffusion.buffers import DiffusionNStepReplayBuffer, DiffusionReplayBuffer

N_ENVS = 3
OBSERVATION_SPACE = spaces.Box(-5.0, 5.0, shape=(4,), dtype=np.float32)
ACTION_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
BUFFER_LIST = [DiffusionReplayBuffer, DiffusionNStepReplayBuffer]
PARENT = {DiffusionReplayBuffer: ReplayBuffer, DiffusionNStepReplayBuffer: NStepReplayBuffer}


def make_buffer(buffer_class, buffer_size=100, n_envs=N_ENVS, **kwargs):
    """A buffer of ``buffer_size`` rows of ``n_envs`` transitions (SB3 divides its size argument by n_envs)."""
    if issubclass(buffer_class, NStepReplayBuffer):
        kwargs = {"n_steps": 3, "gamma": 0.9, **kwargs}
    return buffer_class(buffer_size * n_envs, OBSERVATION_SPACE, ACTION_SPACE, device="cpu", n_envs=n_envs, **kwargs)


def fill(buffer, n_transitions, seed=0):
    """Add random transitions (with some episode ends) from a private RNG, leaving the global one alone."""
    rng = np.random.default_rng(seed)
    n_envs = buffer.n_envs
    for _ in range(n_transitions):
        obs = rng.normal(size=(n_envs, 4)).astype(np.float32)
        next_obs = rng.normal(size=(n_envs, 4)).astype(np.float32)
        action = rng.uniform(-1, 1, size=(n_envs, 2)).astype(np.float32)
        reward = rng.normal(size=n_envs).astype(np.float32)
        done = rng.random(n_envs) < 0.2
        infos = [{"TimeLimit.truncated": bool(rng.random() < 0.1)} for _ in range(n_envs)]
        buffer.add(obs, next_obs, action, reward, done, infos)


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
def test_samples_carry_their_rows(buffer_class):
    buffer = make_buffer(buffer_class)
    fill(buffer, 50)
    samples = buffer.sample(64)
    batch_indices, env_indices = samples.batch_indices, samples.env_indices
    assert batch_indices.shape == env_indices.shape == (64,)
    assert np.all(env_indices < N_ENVS)
    np.testing.assert_array_equal(samples.actions.numpy(), buffer.actions[batch_indices, env_indices])
    np.testing.assert_array_equal(samples.observations.numpy(), buffer.observations[batch_indices, env_indices])
    np.testing.assert_array_equal(samples.refined_actions.numpy(), buffer.actions[batch_indices, env_indices])
    if buffer_class is DiffusionReplayBuffer:
        np.testing.assert_array_equal(samples.next_observations.numpy(), buffer.next_observations[batch_indices, env_indices])
        np.testing.assert_array_equal(samples.rewards.numpy().ravel(), buffer.rewards[batch_indices, env_indices])


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
def test_refined_actions_start_as_actions(buffer_class):
    buffer = make_buffer(buffer_class)
    fill(buffer, 20)
    assert buffer.refined_actions.shape == buffer.actions.shape
    np.testing.assert_array_equal(buffer.refined_actions[:20], buffer.actions[:20])


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
def test_set_refined_actions(buffer_class):
    buffer = make_buffer(buffer_class)
    fill(buffer, 50)
    actions_before = buffer.actions.copy()
    samples = buffer.sample(32)
    new_actions = np.random.default_rng(1).uniform(-1, 1, size=(32, 2)).astype(np.float32)
    buffer.set_refined_actions(samples.batch_indices, samples.env_indices, new_actions)

    expected = actions_before.copy()
    expected[samples.batch_indices, samples.env_indices] = new_actions
    np.testing.assert_array_equal(buffer.refined_actions, expected)
    np.testing.assert_array_equal(buffer.actions, actions_before)
    # The next sample of the same rows carries the refined actions, and still the real ones.
    again = buffer._get_samples(samples.batch_indices)
    np.testing.assert_array_equal(again.refined_actions.numpy(), expected[samples.batch_indices, again.env_indices])
    np.testing.assert_array_equal(again.actions.numpy(), actions_before[samples.batch_indices, again.env_indices])


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
@pytest.mark.parametrize("buffer_size", [100, 16])
@pytest.mark.parametrize("n_envs", [1, N_ENVS])
def test_same_samples_as_sb3(buffer_class, buffer_size, n_envs):
    ours = make_buffer(buffer_class, buffer_size, n_envs)
    theirs = make_buffer(PARENT[buffer_class], buffer_size, n_envs)
    fill(ours, 40)
    fill(theirs, 40)
    for seed in range(3):
        np.random.seed(seed)
        our_samples = ours.sample(64)
        our_next_draw = np.random.random()
        np.random.seed(seed)
        their_samples = theirs.sample(64)
        their_next_draw = np.random.random()
        for field in their_samples._fields:
            our_value, their_value = getattr(our_samples, field), getattr(their_samples, field)
            if their_value is None:
                assert our_value is None
            else:
                assert th.equal(our_value, their_value), field
        # The global RNG is left exactly where SB3's buffer leaves it.
        assert our_next_draw == their_next_draw
        # The rows carried are the rows sampled (with one env, every row's env index is 0).
        rows = our_samples.batch_indices, our_samples.env_indices
        np.testing.assert_array_equal(our_samples.actions.numpy(), ours.actions[rows])
        assert n_envs > 1 or not our_samples.env_indices.any()


def test_same_samples_as_sb3_memory_efficient():
    kwargs = dict(optimize_memory_usage=True, handle_timeout_termination=False)
    ours = make_buffer(DiffusionReplayBuffer, 16, **kwargs)
    theirs = make_buffer(ReplayBuffer, 16, **kwargs)
    fill(ours, 40)
    fill(theirs, 40)
    np.random.seed(0)
    our_samples = ours.sample(64)
    np.random.seed(0)
    their_samples = theirs.sample(64)
    for field in ("observations", "actions", "next_observations", "dones", "rewards"):
        assert th.equal(getattr(our_samples, field), getattr(their_samples, field)), field
    np.testing.assert_array_equal(
        our_samples.refined_actions.numpy(), ours.actions[our_samples.batch_indices, our_samples.env_indices]
    )


def test_n_step_rewards_as_sb3():
    ours = make_buffer(DiffusionNStepReplayBuffer)
    theirs = make_buffer(NStepReplayBuffer)
    fill(ours, 60)
    fill(theirs, 60)
    np.random.seed(0)
    our_samples = ours.sample(128)
    np.random.seed(0)
    their_samples = theirs.sample(128)
    assert th.equal(our_samples.rewards, their_samples.rewards)
    assert th.equal(our_samples.discounts, their_samples.discounts)
    assert th.equal(our_samples.next_observations, their_samples.next_observations)
    assert th.equal(our_samples.dones, their_samples.dones)
    # A real n-step return: some rows sum more than their own reward.
    own_rewards = ours.rewards[our_samples.batch_indices, our_samples.env_indices]
    assert not np.allclose(our_samples.rewards.numpy().ravel(), own_rewards)


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
def test_pickle_round_trip(buffer_class, tmp_path):
    buffer = make_buffer(buffer_class)
    fill(buffer, 30)
    samples = buffer.sample(16)
    buffer.set_refined_actions(samples.batch_indices, samples.env_indices, np.full((16, 2), 0.5, dtype=np.float32))
    save_to_pkl(tmp_path / "buffer.pkl", buffer)
    loaded = load_from_pkl(tmp_path / "buffer.pkl")
    assert type(loaded) is buffer_class
    np.testing.assert_array_equal(loaded.refined_actions, buffer.refined_actions)
    np.testing.assert_array_equal(loaded.actions, buffer.actions)
    assert loaded.pos == buffer.pos
    assert not np.array_equal(loaded.refined_actions, loaded.actions)


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
def test_wrap_around(buffer_class):
    buffer = make_buffer(buffer_class, buffer_size=7)
    fill(buffer, 5)
    buffer.set_refined_actions(np.arange(5), np.zeros(5, dtype=int), np.full((5, 2), 0.25, dtype=np.float32))
    fill(buffer, 12, seed=1)
    assert buffer.full
    assert buffer.pos == (5 + 12) % 7
    # Every row was overwritten after the refinement, so the refined store again holds the real actions.
    np.testing.assert_array_equal(buffer.refined_actions, buffer.actions)
    samples = buffer.sample(32)
    np.testing.assert_array_equal(samples.refined_actions.numpy(), samples.actions.numpy())


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
def test_wrap_around_keeps_rows_not_overwritten(buffer_class):
    buffer = make_buffer(buffer_class, buffer_size=7)
    fill(buffer, 7)
    buffer.set_refined_actions(np.arange(7), np.ones(7, dtype=int), np.full((7, 2), 0.25, dtype=np.float32))
    fill(buffer, 3, seed=1)  # overwrites rows 0, 1, 2
    assert buffer.pos == 3
    np.testing.assert_array_equal(buffer.refined_actions[:3], buffer.actions[:3])
    np.testing.assert_array_equal(buffer.refined_actions[3:, 1], np.full((4, 2), 0.25, dtype=np.float32))
    np.testing.assert_array_equal(buffer.refined_actions[3:, [0, 2]], buffer.actions[3:, [0, 2]])


def fill_episodes(buffer, n_transitions, seed=0):
    """
    Add transitions of continuing episodes (each row observes the previous row's next observation unless an episode
    ended there: terminated, or truncated with SB3's done flag and ``TimeLimit.truncated``), and return the insertion
    step of every row, -1 where never written.
    """
    rng = np.random.default_rng(seed)
    written = np.full((buffer.buffer_size, N_ENVS), -1)
    obs = rng.normal(size=(N_ENVS, 4)).astype(np.float32)
    for step in range(n_transitions):
        next_obs = rng.normal(size=(N_ENVS, 4)).astype(np.float32)
        truncated = rng.random(N_ENVS) < 0.05
        done = (rng.random(N_ENVS) < 0.1) | truncated
        infos = [{"TimeLimit.truncated": bool(flag)} for flag in truncated]
        written[buffer.pos] = step
        buffer.add(obs, next_obs, rng.uniform(-1, 1, size=(N_ENVS, 2)).astype(np.float32), np.zeros(N_ENVS), done, infos)
        reset = rng.normal(size=(N_ENVS, 4)).astype(np.float32)
        obs = np.where(done[:, None], reset, next_obs)
    return written


@pytest.mark.parametrize("buffer_class", BUFFER_LIST)
@pytest.mark.parametrize("n_transitions", [60, 170])  # the buffer holds 100 rows: 170 wraps it
def test_next_refined_actions_are_those_of_the_row_that_observed_s_prime(buffer_class, n_transitions):
    buffer = make_buffer(buffer_class)
    written = fill_episodes(buffer, n_transitions)
    buffer.refined_actions[:] = np.random.default_rng(1).uniform(-1, 1, size=buffer.refined_actions.shape)
    n_steps = getattr(buffer, "n_steps", 1)
    samples = buffer.sample(512)
    actions, found = buffer.next_refined_actions(samples)
    rows, envs = samples.batch_indices, samples.env_indices
    next_rows = (rows + n_steps) % buffer.buffer_size
    # Found: the row n steps on was written n steps after the sampled one, within the episode, and observed s'.
    expected = written[next_rows, envs] == written[rows, envs] + n_steps
    window = (rows[:, None] + np.arange(n_steps)) % buffer.buffer_size
    expected &= ~buffer.dones[window, envs[:, None]].astype(bool).any(axis=1)
    np.testing.assert_array_equal(found, expected)
    assert 0 < found.mean() < 1
    np.testing.assert_array_equal(actions[found], buffer.refined_actions[next_rows, envs][found])
    np.testing.assert_array_equal(buffer.observations[next_rows, envs][found], samples.next_observations.numpy()[found])
    # Not found: the episode ended within the window, or the row n steps on is not (or no longer) the next one.
    ended = samples.dones.numpy().ravel().astype(bool)
    assert not found[ended].any()


def test_next_refined_actions_skip_rows_that_may_not_be_written_back():
    buffer = make_buffer(DiffusionReplayBuffer)
    fill_episodes(buffer, 60)
    samples = buffer.sample(64)
    _, found = buffer.next_refined_actions(samples)
    writable = np.arange(64) % 2 == 0
    _, found_writable = buffer.next_refined_actions(samples._replace(writable=writable))
    np.testing.assert_array_equal(found_writable, found & writable)
