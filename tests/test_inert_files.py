"""Run folders are safe to share: nothing in them is unpickled, every file is checked against its digest."""

import io
import json
import pickle
import zipfile
from typing import ClassVar

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import SAC, TD3

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.algorithms import ALGORITHMS as LEARNERS
from sb3_difffp.common.imports import class_path
from sb3_difffp.common.predict import seeded_predict
from sb3_difffp.fictitious_play import CheckpointPool
from sb3_difffp.fictitious_play.executors import BestResponseJob
from sb3_difffp.store import CheckpointIntegrityError, StoredPolicy, UntrustedClassError, parameter_hash, policy_files
from sb3_difffp.store.inert import file_digest
from sb3_difffp.store.policy_files import register_learner, registered_classes

ACTION_SPACE = spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)  # Pendulum-v1's
OBS = np.random.default_rng(0).uniform(-1, 1, size=(8, 3)).astype(np.float32)
ALGORITHMS = [DiffusionQL, QSM, SAC, TD3]


def tiny(algo, seed=0):
    return algo("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), buffer_size=100, seed=seed)


class Payload:
    """Unpickling it writes a marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (_write_marker, (self.marker,))


def _write_marker(path):
    with open(path, "w") as file:
        file.write("payload ran")
    return {}


@pytest.fixture
def pool_dir(tmp_path):
    pool = CheckpointPool(tmp_path / "pool", "p0", ACTION_SPACE)
    pool.add(tiny(SAC), 1)
    return tmp_path / "pool"


def rewrite_digest(pool_dir, key, data):
    manifest = json.loads((pool_dir / "manifest.json").read_text())
    manifest["members"][1][key] = file_digest(data)
    (pool_dir / "manifest.json").write_text(json.dumps(manifest))


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_round_trip_gives_the_same_actions(tmp_path, algo):
    model = tiny(algo, seed=3)
    pool = CheckpointPool(tmp_path, "p0", ACTION_SPACE)
    pool.add(model, 1)
    policy = CheckpointPool.load(tmp_path).policy(1)
    assert parameter_hash(policy) == parameter_hash(model)
    for deterministic in (True, False):
        for seed in (0, 7):
            expected, _ = seeded_predict(model, OBS, seed, deterministic=deterministic)
            actions, _ = seeded_predict(policy, OBS, seed, deterministic=deterministic)
            np.testing.assert_array_equal(actions, expected)
            # a single observation as well as a batch
            single, _ = seeded_predict(model, OBS[0], seed, deterministic=deterministic)
            np.testing.assert_array_equal(seeded_predict(policy, OBS[0], seed, deterministic)[0], single)


def test_pickle_payload_in_place_of_the_weights_is_refused(pool_dir, tmp_path):
    marker = tmp_path / "marker"
    weights = pool_dir / "iteration_0001.safetensors"
    for data in (pickle.dumps(Payload(marker)), _zip_with_payload(marker)):
        weights.write_bytes(data)
        rewrite_digest(pool_dir, "weights_sha256", data)
        with pytest.raises(CheckpointIntegrityError, match=r"iteration_0001\.safetensors is not a safetensors file"):
            CheckpointPool.load(pool_dir).policy(1)
        assert not marker.exists()


def _zip_with_payload(marker):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("data", pickle.dumps(Payload(marker)))
    return buffer.getvalue()


@pytest.mark.parametrize(
    "where, name",
    [("policy_class", "os:system"), ("algorithm", "builtins:eval"), ("activation_fn", "subprocess:Popen")],
)
def test_a_class_outside_the_allowlist_is_not_imported(pool_dir, where, name):
    path = pool_dir / "iteration_0001.json"
    arguments = json.loads(path.read_text())
    if where == "activation_fn":
        arguments["policy_kwargs"]["activation_fn"] = {"__class__": name}
    else:
        arguments[where] = name
    data = json.dumps(arguments).encode()
    path.write_bytes(data)
    rewrite_digest(pool_dir, "arguments_sha256", data)
    with pytest.raises(UntrustedClassError, match=rf"iteration_0001\.json.*{name}.*trust_classes"):
        CheckpointPool.load(pool_dir).policy(1)


def test_trust_classes_accepts_a_named_class(pool_dir):
    path = pool_dir / "iteration_0001.json"
    arguments = json.loads(path.read_text())
    arguments["policy_kwargs"]["activation_fn"] = {"__class__": "torch.nn.modules.activation:Hardswish"}
    data = json.dumps(arguments).encode()
    path.write_bytes(data)
    rewrite_digest(pool_dir, "arguments_sha256", data)
    with pytest.raises(UntrustedClassError):
        CheckpointPool.load(pool_dir).policy(1)
    # Accepted, then refused by the parameter hash check only if the tensors differ: here they are the same.
    policy = CheckpointPool.load(pool_dir, trust_classes=["torch.nn.modules.activation:Hardswish"]).policy(1)
    assert type(policy.policy.actor.latent_pi[1]).__name__ == "Hardswish"


class OwnSACPolicy(SAC.policy_aliases["MlpPolicy"]):
    """A learner's own policy class, outside the package's table."""


class OwnSAC(SAC):
    policy_aliases: ClassVar[dict[str, type]] = {"MlpPolicy": OwnSACPolicy}


def test_every_learner_of_the_table_is_registered_with_its_policies():
    policies, algorithms = registered_classes()
    for learner in LEARNERS.values():
        assert class_path(learner) in algorithms
        assert {class_path(policy) for policy in learner.policy_aliases.values()} <= policies
    assert "sb3_difffp.diffusion.policies:DiffusionPolicy" in policies  # the diffusion learners' common base
    assert "sb3_contrib.tqc.tqc:TQC" in algorithms  # named in records without being imported
    assert class_path(OwnSACPolicy) not in policies


def test_a_learner_registered_by_its_package_is_read_without_trust(tmp_path, monkeypatch):
    pool = CheckpointPool(tmp_path / "own", "p0", ACTION_SPACE, trust_classes=[class_path(OwnSAC), class_path(OwnSACPolicy)])
    model = tiny(OwnSAC)
    pool.add(model, 1)
    with pytest.raises(UntrustedClassError, match="OwnSACPolicy"):
        CheckpointPool.load(tmp_path / "own").policy(1)
    # A package registers its learner beside its policies; the registry is put back as it was after the test.
    monkeypatch.setattr(policy_files, "_POLICY_CLASSES", set(policy_files._POLICY_CLASSES))
    monkeypatch.setattr(policy_files, "_ALGORITHM_CLASSES", set(policy_files._ALGORITHM_CLASSES))
    register_learner(OwnSAC, [OwnSACPolicy])
    policy = CheckpointPool.load(tmp_path / "own").policy(1)
    expected, _ = seeded_predict(model, OBS, 3, deterministic=True)
    np.testing.assert_array_equal(seeded_predict(policy, OBS, 3, deterministic=True)[0], expected)


def test_corrupted_file_is_named(pool_dir):
    for name in ("iteration_0001.safetensors", "iteration_0001.json"):
        path = pool_dir / name
        good = path.read_bytes()
        path.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))
        with pytest.raises(CheckpointIntegrityError, match=rf"{name} is not the file recorded in .*manifest\.json"):
            CheckpointPool.load(pool_dir).policy(1)
        path.write_bytes(good)
    CheckpointPool.load(pool_dir).policy(1)


def job(tmp_path, pool_dir, name="iteration_0001_p1", seed=11):
    return BestResponseJob(
        env_fn=None,  # type: ignore[arg-type]
        agent="p1",
        algo=SAC,
        policy="MlpPolicy",
        algo_kwargs={},
        seed=seed,
        timesteps=10,
        opponent_pool=pool_dir,
        n_envs=1,
        path=tmp_path / "staging" / name,
        iteration=1,
    )


def test_staged_best_response_needs_its_record(tmp_path, pool_dir):
    (tmp_path / "staging").mkdir()
    mine = job(tmp_path, pool_dir)
    model = tiny(SAC, seed=2)
    assert not mine.is_saved()
    # Files dropped into staging/ without a record are never read: the job trains again.
    StoredPolicy.of(model).save(tmp_path / "staging", "iteration_0001_p1")
    (tmp_path / "staging" / "iteration_0001_p1.zip").write_bytes(_zip_with_payload(tmp_path / "marker"))
    assert not mine.is_saved()

    mine.save_trained(model, mine._opponent_hashes())
    assert mine.is_saved()
    assert parameter_hash(mine.load_trained()) == parameter_hash(model)

    # Another run's best response (another seed), record and all: refused.
    other_root = tmp_path / "other"
    (other_root / "staging").mkdir(parents=True)
    theirs = job(other_root, pool_dir, seed=12)
    theirs.save_trained(tiny(SAC, seed=9), theirs._opponent_hashes())
    for path in (other_root / "staging").iterdir():
        (tmp_path / "staging" / path.name).write_bytes(path.read_bytes())
    with pytest.raises(CheckpointIntegrityError, match=r"not this run's best response.*seed=12"):
        mine.load_trained()

    # Its files under our record: the digests refuse them.
    mine.save_trained(model, mine._opponent_hashes())
    weights = tmp_path / "staging" / "iteration_0001_p1.safetensors"
    weights.write_bytes((other_root / "staging" / "iteration_0001_p1.safetensors").read_bytes())
    with pytest.raises(CheckpointIntegrityError, match=r"iteration_0001_p1\.safetensors is not the file recorded"):
        mine.load_trained()
    assert not (tmp_path / "marker").exists()


@pytest.mark.parametrize("algo", ["DiffusionQL", "QSM"])
def test_image_policy_members_round_trip(tmp_path, algo):
    # CnnPolicy (NatureCNN features) is on the allowlist: a pool member of it is rebuilt and acts as the model did.
    from stable_baselines3.common.envs import FakeImageEnv

    env = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=False)
    kwargs = dict(net_arch=[8], features_extractor_kwargs=dict(features_dim=8))
    model = {"DiffusionQL": DiffusionQL, "QSM": QSM}[algo](
        "CnnPolicy", env, learning_starts=10, buffer_size=100, batch_size=4, policy_kwargs=kwargs, seed=0
    ).learn(20)
    pool = CheckpointPool(tmp_path / "pool", "a", env.action_space)
    pool.add(model, iteration=1)
    member = CheckpointPool.load(tmp_path / "pool").mixture().policies[-1]
    observation = env.observation_space.sample()[None]
    np.testing.assert_allclose(
        member.predict(observation, deterministic=True)[0], model.predict(observation, deterministic=True)[0]
    )
