import multiprocessing

import numpy as np
import pytest
import torch as th
from conftest import SMALL

from sb3_difffp import DiffusionQL
from sb3_difffp.envs import TWO_PEAK_LAYOUTS, TwoPeakBandit


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(policy_improvement="bc"), r"policy_improvement.*'action_gradient', 'q_loss'"),
        (dict(action_gradient_steps=-1), "action_gradient_steps must be an integer >= 0"),
        (dict(action_gradient_steps=1.5), "action_gradient_steps must be an integer >= 0"),
        (dict(action_lr=0.0), "action_lr must be > 0"),
        (dict(action_grad_norm=0.0), "action_grad_norm must be 'auto' or a number > 0"),
        (dict(action_grad_norm="max"), "action_grad_norm must be 'auto' or a number > 0"),
        (dict(action_lr="0.03"), "action_lr must be > 0, got '0.03'"),
        (dict(eta=-1), "eta must be >= 0"),
        (dict(eta="1"), "eta must be >= 0, got '1'"),
        (dict(refinement_starts=-1), r"refinement_starts must be an integer >= 0"),
        (dict(refinement_starts=2.5), r"refinement_starts must be an integer >= 0"),
        (dict(persistence_starts=-1), r"persistence_starts must be an integer >= 0"),
        (dict(persistence_starts=0.5), r"persistence_starts must be an integer >= 0"),
        (dict(target_diffusion_steps=0), r"target_diffusion_steps must be None \(the full chain\) or an integer >= 1"),
        (dict(target_diffusion_steps=1.5), r"target_diffusion_steps must be None \(the full chain\) or an integer >= 1"),
        (dict(target_action_source="buffer"), r"Unknown target_action_source 'buffer': choose one of 'actor', 'replay'"),
        (
            dict(target_action_source="replay", policy_improvement="q_loss"),
            r"target_action_source='replay' needs policy_improvement='action_gradient'",
        ),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiffusionQL("MlpPolicy", "Pendulum-v1", **kwargs)


def collect(persist_refined_actions, **kwargs):
    """A model whose buffer holds 200 transitions, trained on none of them yet."""
    model = DiffusionQL(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=200,
        persist_refined_actions=persist_refined_actions,
        policy_kwargs=SMALL,
        seed=0,
        **{"refinement_starts": 0, "persistence_starts": 0, **kwargs},
    )
    model.learn(200)
    assert model._n_updates == 0
    return model


def record_samples(monkeypatch, buffer):
    samples = []
    sample = buffer.sample

    def recording_sample(*args, **kwargs):
        samples.append(sample(*args, **kwargs))
        return samples[-1]

    monkeypatch.setattr(buffer, "sample", recording_sample)
    return samples


def test_persist_refined_actions(monkeypatch):
    model = collect(persist_refined_actions=True, action_gradient_steps=3)
    buffer = model.replay_buffer
    actions_before = buffer.actions.copy()
    samples = record_samples(monkeypatch, buffer)
    model.train(gradient_steps=1, batch_size=64)

    (batch,) = samples
    np.testing.assert_array_equal(buffer.actions, actions_before)
    sampled = np.zeros(buffer.actions.shape[:2], dtype=bool)
    sampled[batch.batch_indices, batch.env_indices] = True
    changed = np.any(buffer.refined_actions != actions_before, axis=-1)
    assert changed.any()
    assert not (changed & ~sampled).any()
    # The critic learned from the real actions; the refined ones moved by at most K steps of size action_lr.
    shift = np.abs(buffer.refined_actions - actions_before).max()
    assert 0 < shift <= 3 * model.action_lr * 1.01
    assert model.logger.name_to_value["train/action_refinement"] > 0

    # The next update starts from the stored refined actions.
    model.train(gradient_steps=1, batch_size=64)
    (_, second_batch) = samples
    rows = (second_batch.batch_indices, second_batch.env_indices)
    np.testing.assert_array_equal(second_batch.actions.numpy(), actions_before[rows])
    assert np.all(np.abs(buffer.refined_actions[rows] - actions_before[rows]) <= 6 * model.action_lr * 1.01)


@pytest.mark.parametrize("name", ["refinement_radius", "target_policy_noise", "target_noise_clip", "policy_delay"])
def test_options_the_measurements_retired_are_gone(name):
    # Each lost in every measurement (the learning studies): DiffusionQL takes them no more, as Python refuses any
    # unknown keyword argument.
    with pytest.raises(TypeError, match=name):
        DiffusionQL("MlpPolicy", "Pendulum-v1", **{name: 1})


def test_refinement_starts():
    # The first refinement_starts updates fit the actions taken: the refined store is still the taken actions.
    model = collect(persist_refined_actions=True)
    model.refinement_starts = 10
    model.train(gradient_steps=10, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    model.train(gradient_steps=1, batch_size=64)
    assert np.any(model.replay_buffer.refined_actions != model.replay_buffer.actions)


def test_persistence_starts():
    # Refinement runs from the first update, but its actions are written back only from update persistence_starts.
    model = collect(persist_refined_actions=True, persistence_starts=10)
    model._total_timesteps = 10_000  # a long run: persistence_starts, not a third of the run, decides
    model.train(gradient_steps=10, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    assert model.logger.name_to_value["train/action_refinement"] > 0
    model.train(gradient_steps=1, batch_size=64)
    assert np.any(model.replay_buffer.refined_actions != model.replay_buffer.actions)


@pytest.mark.parametrize("total_timesteps, start", [(100_000, 1000), (3100, 1000), (400, 100), (1000, 300), (50, 0)])
def test_persistence_start_is_at_most_a_third_of_the_run(total_timesteps, start):
    model = DiffusionQL("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL)
    model._total_timesteps = total_timesteps  # what learn() sets
    assert model.persistence_start() == start


def test_short_run_writes_back():
    # 400 steps after 100 of warm-up: write-back starts at update 100, with refinement, not after the run.
    model = DiffusionQL("MlpPolicy", "Pendulum-v1", learning_starts=100, policy_kwargs=SMALL, seed=0).learn(400)
    buffer = model.replay_buffer
    assert np.any(buffer.refined_actions[: buffer.pos] != buffer.actions[: buffer.pos])


def test_refinement_without_radius_goes_further():
    model = collect(persist_refined_actions=True, action_gradient_steps=5)
    model.train(gradient_steps=40, batch_size=64)
    assert np.abs(model.replay_buffer.refined_actions - model.replay_buffer.actions).max() > 0.3


def test_refined_actions_not_persisted():
    model = collect(persist_refined_actions=False)
    model.train(gradient_steps=5, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    assert model.logger.name_to_value["train/action_refinement"] > 0


def test_q_loss_leaves_buffer_alone():
    model = collect(persist_refined_actions=True, policy_improvement="q_loss")
    model.train(gradient_steps=3, batch_size=64)
    np.testing.assert_array_equal(model.replay_buffer.refined_actions, model.replay_buffer.actions)
    assert "train/action_refinement" not in model.logger.name_to_value
    assert np.isfinite(model.logger.name_to_value["train/actor_loss"])


def near_peaks(model, env, n=2000):
    """The fraction of ``n`` stochastic actions within 0.15 of each peak."""
    actions, _ = model.predict(np.zeros((n, 1), dtype=np.float32), deterministic=False)
    return [float(np.mean(np.abs(actions.ravel() - peak) < 0.15)) for peak in env.peaks]


def two_peak_run(layout: str, seed: int) -> tuple[list[float], list[bool], bool]:
    """
    One run of the two-peak test: the shares of 2,000 samples near each peak, whether the one-chain deterministic
    action lands on a peak for 20 observation keys, and whether the best of 8 chains does for key 0.
    """
    import torch as th

    th.set_num_threads(1)
    env = TwoPeakBandit(**TWO_PEAK_LAYOUTS[layout])
    model = DiffusionQL("MlpPolicy", env, seed=seed, learning_starts=200, policy_kwargs=dict(net_arch=[128, 128]))
    model.learn(2500)
    shares = near_peaks(model, env)
    # The one-chain deterministic action is a sample of the policy (DDIM from a start keyed by the observation), so
    # over many keys it lands on a peak as often as samples do, where a zero-noise chain ends between the peaks.
    model.policy.deterministic_candidates = 1
    on_a_peak = []
    for key in range(20):
        model.actor.deterministic_seed = key
        action, _ = model.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)
        on_a_peak.append(bool(np.min(np.abs(action.item() - env.peaks)) < 0.15))
    # The best of 8 such samples by the critics (the default) lands on a peak for the one key too.
    model.actor.deterministic_seed = 0
    model.policy.deterministic_candidates = 8
    best, _ = model.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)
    return shares, on_a_peak, bool(np.min(np.abs(best.item() - env.peaks)) < 0.15)


@pytest.mark.slow
def test_two_peak_bandit_keeps_both_peaks_at_the_defaults():
    # Only learning_starts and net_arch set: over 5 seeds the smaller mode holds 25% of the samples or more on average,
    # and at least 15% in every seed. (Collapse, as with the previous defaults, left 3-18% at the smaller peak. A
    # count of seeds over 25% sits on the edge: one seed at 20-23% passes on one CPU model and fails on another.)
    # Two layouts: equal peaks, and a narrower peak in the smaller basin (benchmarks/two_peak.py measures all four).
    # The ten runs are independent: two processes run them side by side.
    layouts = ("symmetric", "uneven")
    jobs = [(layout, seed) for layout in layouts for seed in range(5)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        results = dict(zip(jobs, pool.starmap(two_peak_run, jobs)))
    for layout in layouts:
        runs = [results[(layout, seed)] for seed in range(5)]
        shares = [run[0] for run in runs]
        smaller = [min(share) for share in shares]
        assert np.mean(smaller) >= 0.25 and min(smaller) >= 0.15, (layout, shares)
        on_a_peak = np.mean([hit for run in runs for hit in run[1]])
        assert on_a_peak >= np.mean([sum(share) for share in shares]) - 0.15, (layout, on_a_peak, shares)
        assert all(run[2] for run in runs), (layout, [run[2] for run in runs])


@pytest.mark.parametrize("target_diffusion_steps", [None, 1, 2])
def test_critic_target_chain(target_diffusion_steps, monkeypatch):
    model = DiffusionQL("MlpPolicy", "Pendulum-v1", target_diffusion_steps=target_diffusion_steps, seed=0, policy_kwargs=SMALL)
    passes = []
    denoise = model.actor_target.denoiser.denoise
    monkeypatch.setattr(model.actor_target.denoiser, "denoise", lambda *args: passes.append(1) or denoise(*args))
    actions = model._target_actions(th.zeros(4, 3))
    assert actions.shape == (4, 1) and actions.abs().max() <= 1
    assert len(passes) == (model.n_diffusion_steps if target_diffusion_steps is None else target_diffusion_steps)


@pytest.mark.parametrize("n_steps", [1, 3])
def test_replay_target_takes_the_stored_refined_action_of_s_prime(n_steps, monkeypatch):
    model = collect(True, target_action_source="replay", n_steps=n_steps)
    buffer = model.replay_buffer
    buffer.refined_actions[:] = np.random.default_rng(0).uniform(-1, 1, size=buffer.refined_actions.shape)
    samples = buffer.sample(256)
    stored, found = buffer.next_refined_actions(samples)
    assert 0 < found.mean() < 1  # Pendulum's 200-step episodes: the rows whose window reaches an episode's end
    chain_rows = []
    target_actions = model._target_actions
    monkeypatch.setattr(model, "_target_actions", lambda obs: chain_rows.append(len(obs)) or target_actions(obs))
    with th.no_grad():
        actions = model._critic_target_actions(samples).numpy()
    np.testing.assert_array_equal(actions[found], stored[found])
    # Only the rows without a stored action went through the actor's chain, in one call.
    assert chain_rows == [int((~found).sum())]
    assert np.abs(actions[~found]).max() <= 1


def test_replay_target_skips_the_chain_for_terminal_rows(monkeypatch):
    model = collect(True, target_action_source="replay", target_diffusion_steps=1, n_steps=3)
    buffer = model.replay_buffer
    samples = buffer.sample(256)
    stored, found = buffer.next_refined_actions(samples)
    # Pendulum only truncates (3-step windows: three rows end at its episode's end): mark half of the rows without a
    # stored action as terminal, whose target is r alone.
    missing = np.flatnonzero(~found)
    assert missing.size >= 2
    dones = samples.dones.clone()
    dones[th.as_tensor(missing[::2])] = 1.0
    samples = samples._replace(dones=dones)
    chain_rows, passes = [], []
    target_actions = model._target_actions
    monkeypatch.setattr(model, "_target_actions", lambda obs: chain_rows.append(len(obs)) or target_actions(obs))
    denoise = model.actor_target.denoiser.denoise
    monkeypatch.setattr(model.actor_target.denoiser, "denoise", lambda *args: passes.append(1) or denoise(*args))
    with th.no_grad():
        actions = model._critic_target_actions(samples).numpy()
    assert chain_rows == [len(missing[1::2])] and passes == [1]  # the truncated rows only, by a 1-pass chain
    np.testing.assert_array_equal(actions[missing[::2]], stored[missing[::2]])
    np.testing.assert_array_equal(actions[found], stored[found])


def test_replay_target_learns_saves_and_loads(tmp_path):
    def run():
        model = DiffusionQL(
            "MlpPolicy", "Pendulum-v1", target_action_source="replay", learning_starts=50, policy_kwargs=SMALL, seed=3
        )
        return model.learn(150)

    first, second = run(), run()
    for a, b in zip(first.policy.parameters(), second.policy.parameters(), strict=True):
        assert th.equal(a, b)  # same seed, same result
    first.save(tmp_path / "model.zip")
    loaded = DiffusionQL.load(tmp_path / "model.zip")
    assert loaded.target_action_source == "replay"
    observations = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    expected = first.predict(observations, deterministic=True)[0]
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], expected)
