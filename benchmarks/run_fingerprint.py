"""A hash of a short seeded DiffusionQL run: to tell whether two checkouts compute the same numbers to the bit.

A speed change that should not change a number (the layers called as functions, say) is checked by running this in
both checkouts: the same hashes mean the same weights, critics, EMA targets, refined-action store and deterministic
actions after ``--steps`` environment steps, refinement and write-back included (the small runs of the behaviour
record end before the refinement starts).

    OMP_NUM_THREADS=1 python benchmarks/run_fingerprint.py            # in each checkout, then compare the lines
"""

import hashlib

import harness
import numpy as np

from sb3_difffp import DiffusionQL


def fingerprint(net_arch: list[int], steps: int, seed: int) -> str:
    """SHA-256 of the policy's state, the refined-action store and four deterministic actions after ``steps`` steps."""
    model = DiffusionQL(
        "MlpPolicy", "Pendulum-v1", learning_starts=100, refinement_starts=200, persistence_starts=400, seed=seed,
        policy_kwargs=dict(net_arch=net_arch),
    )  # fmt: skip
    model.learn(steps)
    digest = hashlib.sha256()
    for value in model.policy.state_dict().values():
        digest.update(value.detach().cpu().numpy().tobytes())
    digest.update(model.replay_buffer.refined_actions.tobytes())
    observations = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    digest.update(model.predict(observations, deterministic=True)[0].tobytes())
    return digest.hexdigest()


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    harness.one_thread()
    for net_arch in ([256, 256], [64, 64]):  # Pendulum's networks and Table 1's
        print(f"2 x {net_arch[0]}: {fingerprint(net_arch, args.steps, args.seed)}")


if __name__ == "__main__":
    main()
