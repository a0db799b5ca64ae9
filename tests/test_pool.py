import json
import random
import re
from fractions import Fraction

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC

from sb3_difffp import DiffusionQL
from sb3_difffp.common.imports import class_path
from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.fictitious_play import WEIGHTING_RULES, CheckpointPool, MixturePolicy, fp_weights, mixing_rate
from sb3_difffp.store import CheckpointIntegrityError, ManifestError, StoredPolicy, parameter_hash

ACTION_SPACE = spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)  # Pendulum-v1's
OBS = np.random.default_rng(0).uniform(-1, 1, size=(8, 3)).astype(np.float32)


def tiny_sac(seed: int = 0, **kwargs) -> SAC:
    return SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), buffer_size=100, seed=seed, **kwargs)


def tiny_diffusion_ql(seed: int = 0) -> DiffusionQL:
    return DiffusionQL("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), buffer_size=100, seed=seed)


def half_rate(k: int) -> float:
    return 0.5


def expected_weights(rule: str, k: int) -> list[Fraction]:
    """The weights of [pi_0, BR_1, ..., BR_k] in closed form (Algorithm 1, line 5)."""
    if rule == "fictitious":
        return [Fraction(0)] + [Fraction(1, k)] * k
    if rule == "linear":
        return [Fraction(0)] + [Fraction(2 * j, k * (k + 1)) for j in range(1, k + 1)]
    return [Fraction(0)] * k + [Fraction(1)]


@pytest.fixture(scope="module")
def sac():
    return tiny_sac()


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("rule", sorted(WEIGHTING_RULES))
def test_rule_weights(rule, k):
    np.testing.assert_allclose(fp_weights(rule, k), [float(w) for w in expected_weights(rule, k)], rtol=0, atol=1e-15)


def test_linear_known_answer():
    np.testing.assert_allclose(fp_weights("linear", 3), [0, 1 / 6, 1 / 3, 1 / 2], rtol=0, atol=1e-15)
    assert mixing_rate("fictitious", 0) == mixing_rate("linear", 0) == mixing_rate("self_play", 0) == 1.0


def test_custom_rate():
    np.testing.assert_allclose(fp_weights(half_rate, 2), [0.25, 0.25, 0.5])
    np.testing.assert_allclose(fp_weights(lambda k: 1 / (k + 1), 4), fp_weights("fictitious", 4))
    for bad in (0.0, 1.5, float("nan"), -0.2):
        with pytest.raises(ValueError, match=re.escape(f"alpha_0 = {bad!r}")):
            fp_weights(lambda k, bad=bad: bad, 1)
    with pytest.raises(ValueError, match="alpha_2 = 0"):
        fp_weights(lambda k: 1 if k < 2 else 0, 3)


def test_unknown_rule(tmp_path):
    for call in (lambda: fp_weights("fp", 1), lambda: CheckpointPool(tmp_path, "p0", ACTION_SPACE, weighting="fp")):
        with pytest.raises(ValueError, match="'fictitious', 'linear', 'self_play'"):
            call()


@pytest.mark.parametrize("rule", ["fictitious", "linear", "self_play"])
def test_pool_weights_follow_the_rule(tmp_path, sac, rule):
    pool = CheckpointPool(tmp_path, "player_0", ACTION_SPACE, weighting=rule)
    assert len(pool) == 1 and pool.weights.tolist() == [1.0] and pool.latest.kind == "uniform"
    for k in range(1, 6):
        member = pool.add(sac, iteration=k)
        assert pool.latest == member and member.iteration == k and len(pool) == k + 1
        np.testing.assert_array_equal(pool.weights, fp_weights(rule, k))
        np.testing.assert_allclose(pool.weights, [float(w) for w in expected_weights(rule, k)], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(CheckpointPool.load(tmp_path).weights, pool.weights)


def test_custom_rate_in_pool(tmp_path, sac):
    pool = CheckpointPool(tmp_path / "named", "p0", ACTION_SPACE, weighting=half_rate)
    pool.add(sac, 1)
    pool.add(sac, 2)
    np.testing.assert_allclose(pool.weights, [0.25, 0.25, 0.5])
    # A name read from a manifest is imported only if trusted: untrusted, the pool is as one of a lambda's.
    reopened = CheckpointPool.load(tmp_path / "named")
    assert reopened.weighting is None
    with pytest.raises(ValueError, match="weighting="):
        reopened.add(sac, 3)
    reopened = CheckpointPool.load(tmp_path / "named", trust_classes=[class_path(half_rate)])  # found again by name
    assert reopened.weighting is half_rate
    reopened.add(sac, 3)
    np.testing.assert_allclose(reopened.weights, [0.125, 0.125, 0.25, 0.5])

    pool = CheckpointPool(tmp_path / "lambda", "p0", ACTION_SPACE, weighting=lambda k: 1 / (k + 1))
    pool.add(sac, 1)
    reopened = CheckpointPool.load(tmp_path / "lambda")
    with pytest.raises(ValueError, match="weighting="):
        reopened.add(sac, 2)
    # The average as it stands needs no weighting; an earlier one must be rebuilt with it.
    assert reopened.mixture(n_best_responses=1).weights.tolist() == reopened.mixture().weights.tolist() == [1.0]
    with pytest.raises(ValueError, match=r"reopen it with CheckpointPool\.load"):
        reopened.mixture(n_best_responses=0)
    reopened = CheckpointPool.load(tmp_path / "lambda", weighting=lambda k: 1 / (k + 1))
    reopened.add(sac, 2)
    np.testing.assert_allclose(reopened.weights, [0, 0.5, 0.5])

    pool = CheckpointPool(tmp_path / "bad", "p0", ACTION_SPACE, weighting=lambda k: 2.0)
    with pytest.raises(ValueError, match=r"alpha_0 = 2\.0"):
        pool.add(sac, 1)
    assert len(CheckpointPool.load(tmp_path / "bad")) == 1 and not list((tmp_path / "bad").glob("*.zip"))


def test_weighting_callable_of_a_manifest_is_not_imported(tmp_path, monkeypatch):
    # A manifest edited to name a module beside it as its weighting rule: reading the pool must not import it.
    (tmp_path / "marker_rule.py").write_text(
        "import pathlib\npathlib.Path(__file__).with_name('imported').touch()\ndef rate(k):\n    return 1 / (k + 1)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    CheckpointPool(tmp_path / "pool", "p0", ACTION_SPACE)
    manifest = json.loads((tmp_path / "pool" / "manifest.json").read_text())
    manifest["weighting"] = {"callable": "marker_rule:rate"}
    (tmp_path / "pool" / "manifest.json").write_text(json.dumps(manifest))
    pool = CheckpointPool.load(tmp_path / "pool")
    assert pool.weighting is None and not (tmp_path / "imported").exists()
    assert CheckpointPool.load(tmp_path / "pool", trusted=True).weighting is not None
    assert (tmp_path / "imported").exists()


def test_round_trip(tmp_path):
    models = [tiny_sac(seed=1), tiny_diffusion_ql(seed=2)]
    pool = CheckpointPool(tmp_path, "player_1", ACTION_SPACE, weighting="linear", seed=3)
    for iteration, model in enumerate(models, start=1):
        pool.add(model, iteration)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["members"][1]["algorithm"] == "stable_baselines3.sac.sac:SAC"
    assert manifest["members"][2]["algorithm"] == "sb3_difffp.diffusion_ql.diffusion_ql:DiffusionQL"
    assert manifest["members"][0] == {
        "kind": "uniform",
        "iteration": 0,
        "weight": 0.0,
        "seed": 3,
        "action_space": {"low": [-2.0], "high": [2.0], "shape": [1], "dtype": "float32"},
    }

    loaded = CheckpointPool.load(tmp_path)
    assert loaded.members == pool.members and loaded.agent == "player_1" and loaded.weighting == "linear"
    np.testing.assert_allclose(loaded.weights, [0, 1 / 3, 2 / 3], rtol=0, atol=1e-15)
    assert loaded.action_space == ACTION_SPACE
    for index, model in enumerate(models, start=1):
        policy = loaded.policy(index)
        assert isinstance(policy, StoredPolicy) and policy is loaded.policy(index), "loaded once, then cached"
        assert type(policy.policy) is type(model.policy) and policy.algorithm == manifest["members"][index]["algorithm"]
        assert parameter_hash(policy) == parameter_hash(model) == loaded[index].param_hash
        np.testing.assert_array_equal(policy.predict(OBS, deterministic=True)[0], model.predict(OBS, deterministic=True)[0])
    uniform = loaded.policy(0)
    assert isinstance(uniform, UniformRandomPolicy) and uniform.seed == 3
    np.testing.assert_array_equal(uniform.predict(OBS)[0], pool.policy(0).predict(OBS)[0])

    mixture = loaded.mixture(seed=0)
    assert isinstance(mixture, MixturePolicy)
    np.testing.assert_array_equal(mixture.member_ids, [1, 2])  # the weight-0 uniform member is left out
    np.testing.assert_allclose(mixture.weights, [1 / 3, 2 / 3])
    actions, state = mixture.predict(OBS)
    assert actions.shape == (8, 1) and set(state.tolist()) <= {1, 2}


def test_member_plays_the_same_under_other_defaults(tmp_path, monkeypatch):
    # A member's file records its sampling options as built: a release whose policy defaults differ (here one DDIM
    # chain instead of the best of 8 by the critics, and another schedule) rebuilds the member that was stored.
    from sb3_difffp.diffusion_ql.policies import DiffusionQLPolicy

    model = tiny_diffusion_ql(seed=2)
    pool = CheckpointPool(tmp_path, "player_1", ACTION_SPACE, seed=3)
    pool.add(model, 1)
    recorded = json.loads((tmp_path / pool[1].arguments).read_text())["policy_kwargs"]
    assert recorded["deterministic_candidates"] == 8 and recorded["beta_schedule"] == model.beta_schedule
    assert {"sample_clip", "time_embedding_dim", "deterministic_seed", "n_diffusion_steps"} <= set(recorded)
    original_init = DiffusionQLPolicy.__init__

    def other_defaults(self, *args, **kwargs):
        kwargs.setdefault("deterministic_candidates", 1)
        kwargs.setdefault("beta_schedule", "cosine")
        original_init(self, *args, **kwargs)

    monkeypatch.setattr(DiffusionQLPolicy, "__init__", other_defaults)
    policy = CheckpointPool.load(tmp_path).policy(1)
    assert policy.policy.deterministic_candidates == 8 and policy.policy.actor.beta_schedule == model.beta_schedule
    np.testing.assert_array_equal(policy.predict(OBS, deterministic=True)[0], model.predict(OBS, deterministic=True)[0])


def test_parameter_hash(tmp_path, sac):
    digest = parameter_hash(sac)
    assert len(digest) == 64 and digest == parameter_hash(sac.policy)
    sac.save(tmp_path / "a.zip")
    assert parameter_hash(SAC.load(tmp_path / "a.zip", device="cpu")) == digest
    model = tiny_sac()
    assert parameter_hash(model) == digest, "same seed, same parameters, same hash"
    with th.no_grad():
        next(model.policy.parameters())[0, 0] += 1e-6
    assert parameter_hash(model) != digest
    with pytest.raises(TypeError, match=r"torch\.nn\.Module"):
        parameter_hash(UniformRandomPolicy(ACTION_SPACE))


def test_loading_leaves_global_rngs(tmp_path):
    # A model saved with a seed re-seeds every global RNG when SB3 loads it.
    pool = CheckpointPool(tmp_path, "p0", ACTION_SPACE)
    pool.add(tiny_sac(seed=123), 1)
    random.seed(1)
    np.random.seed(1)
    th.manual_seed(1)
    states = random.getstate(), np.random.get_state()[1].copy(), th.random.get_rng_state()
    CheckpointPool.load(tmp_path).policy(1)
    assert random.getstate() == states[0]
    np.testing.assert_array_equal(np.random.get_state()[1], states[1])
    assert th.equal(th.random.get_rng_state(), states[2])


def test_same_iteration_replaces_latest(tmp_path, sac):
    pool = CheckpointPool(tmp_path, "p0", ACTION_SPACE)
    pool.add(sac, 1)
    first = pool.add(sac, 2)
    weights = pool.weights
    assert pool.add(sac, 2) == first, "re-adding the same model is idempotent"
    other = tiny_sac(seed=9)
    replaced = pool.add(other, 2)
    assert len(pool) == 3 and replaced.param_hash == parameter_hash(other) != first.param_hash
    np.testing.assert_array_equal(pool.weights, weights)
    assert parameter_hash(CheckpointPool.load(tmp_path).policy(2)) == parameter_hash(other)
    for iteration in (0, 1):
        with pytest.raises(ValueError, match="larger than the latest"):
            pool.add(sac, iteration)

    # A run killed after writing a checkpoint but before the manifest: the stray file is overwritten.
    (tmp_path / "iteration_0003.safetensors").write_bytes(b"half-written")
    pool.add(sac, 3)
    assert parameter_hash(CheckpointPool.load(tmp_path).policy(3)) == parameter_hash(sac)


def test_refusals(tmp_path, sac):
    CheckpointPool(tmp_path, "p0", ACTION_SPACE)
    with pytest.raises(FileExistsError, match=r"CheckpointPool\.load"):
        CheckpointPool(tmp_path, "p0", ACTION_SPACE)
    with pytest.raises(ValueError, match="finite bounds"):
        CheckpointPool(tmp_path / "b", "p0", spaces.Box(-np.inf, np.inf, shape=(1,)))
    pool = CheckpointPool.load(tmp_path)
    with pytest.raises(TypeError, match="BaseAlgorithm"):
        pool.add(sac.policy, 1)

    class LocalSAC(SAC):
        pass

    with pytest.raises(ValueError, match=r"could not load this best response back.*LocalSAC"):
        pool.add(LocalSAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), buffer_size=100), 1)
    with pytest.raises(IndexError):
        pool.policy(1)


@pytest.fixture
def saved_pool(tmp_path, sac):
    pool = CheckpointPool(tmp_path, "p0", ACTION_SPACE)
    pool.add(sac, 1)
    return tmp_path


def test_missing_checkpoint(saved_pool):
    (saved_pool / "iteration_0001.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match=r"iteration_0001\.safetensors"):
        CheckpointPool.load(saved_pool).policy(1)


def test_corrupt_checkpoint(saved_pool):
    path = saved_pool / "iteration_0001.safetensors"
    path.write_bytes(path.read_bytes()[:-8] + b"\x00" * 8)
    with pytest.raises(CheckpointIntegrityError, match=r"iteration_0001\.safetensors is not the file recorded"):
        CheckpointPool.load(saved_pool).policy(1)


def test_tampered_checkpoint(saved_pool):
    # Another model's files, with the manifest's digests rewritten to match: the parameter hash still refuses them.
    other = CheckpointPool(saved_pool / "other", "p0", ACTION_SPACE)
    other.add(tiny_sac(seed=5), 1)
    manifest = json.loads((saved_pool / "manifest.json").read_text())
    for name in ("iteration_0001.safetensors", "iteration_0001.json"):
        (saved_pool / name).write_bytes((saved_pool / "other" / name).read_bytes())
    for key in ("weights_sha256", "arguments_sha256"):
        manifest["members"][1][key] = other[1].files[key]
    (saved_pool / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointIntegrityError, match=r"iteration_0001\.safetensors.*parameter hash"):
        CheckpointPool.load(saved_pool).policy(1)


def test_corrupt_manifest(saved_pool):
    manifest = saved_pool / "manifest.json"
    good = json.loads(manifest.read_text())

    manifest.write_text('{"format": "sb3_difffp.CheckpointPool", "vers')
    with pytest.raises(ManifestError, match=r"manifest\.json.*not valid JSON"):
        CheckpointPool.load(saved_pool)

    broken = {**good, "members": [{**good["members"][0]}, {**good["members"][1]}]}
    del broken["members"][1]["param_hash"]
    manifest.write_text(json.dumps(broken))
    with pytest.raises(ManifestError, match=r"manifest\.json.*param_hash"):
        CheckpointPool.load(saved_pool)

    broken = {**good, "members": [{**good["members"][0], "weight": 0.5}, {**good["members"][1], "weight": -0.5}]}
    manifest.write_text(json.dumps(broken))
    with pytest.raises(ManifestError, match=r"manifest.json.*\[ 0.5, -0.5\].*negative"):
        CheckpointPool.load(saved_pool)

    manifest.write_text(json.dumps({**good, "format": "something else"}))
    with pytest.raises(ManifestError, match=r"manifest\.json"):
        CheckpointPool.load(saved_pool)

    manifest.unlink()
    with pytest.raises(FileNotFoundError, match=r"manifest\.json"):
        CheckpointPool.load(saved_pool)


def test_one_zero_weight_is_fine(saved_pool):
    pool = CheckpointPool.load(saved_pool)
    assert pool.weights.tolist() == [0.0, 1.0]
    assert pool.mixture(seed=0).member_ids.tolist() == [1]


@pytest.mark.parametrize("rule", ["fictitious", "linear", "self_play"])
def test_mixture_of_an_earlier_iteration(tmp_path, sac, rule):
    pool = CheckpointPool(tmp_path, "p0", ACTION_SPACE, weighting=rule)
    for iteration in (1, 2, 3):
        pool.add(sac, iteration)
    for k in range(4):
        mixture = CheckpointPool.load(tmp_path).mixture(n_best_responses=k)
        expected = fp_weights(rule, k)
        np.testing.assert_array_equal(mixture.member_ids, np.flatnonzero(expected > 0))
        np.testing.assert_allclose(mixture.weights, expected[expected > 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(pool.mixture(n_best_responses=3).weights, pool.mixture().weights, rtol=0, atol=0)
    with pytest.raises(ValueError, match="n_best_responses must be between 0 and 3"):
        pool.mixture(n_best_responses=4)
