"""SB3's continuous identity test (``tests/test_identity.py::test_continuous``, the settings it gives TD3) for the
diffusion learners, each model scored with both deterministic actions: the best of 8 chains (the default) and one.

    OMP_NUM_THREADS=1 python benchmarks/identity.py --seeds 0 1 2 3 4 --out benchmarks/logs/identity.json

``IdentityEnvBox(eps=0.5)``, 400 steps, ``[64, 64]`` networks, learning rate 1e-3, gamma 0.95, seed k; QSM with SB3's
action noise 0.1 (as the test gives TD3), DiffusionQL with its own exploration (``--td3-noise``: with TD3's noise too,
as ``benchmarks/sb3_suite.py`` runs the test). Mean reward over 20 episodes (100 is
perfect, the test asks for 90). The deterministic action draws nothing from torch's generator, so both scores are of
one training.
"""

import json

import harness
import numpy as np


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--algos", nargs="*", default=["QSM", "DiffusionQL"], choices=["QSM", "DiffusionQL"])
    harness.seeds_argument(parser, default=range(5))
    parser.add_argument(
        "--td3-noise", action="store_true", help="DiffusionQL also gets SB3's action noise 0.1, as SB3's suite gives it TD3's"
    )
    parser.add_argument("--kwargs", type=json.loads, default={}, help="arguments beside the test's, as JSON")
    parser.add_argument("--out", default=str(harness.LOGS / "identity.json"))
    args = parser.parse_args()

    from stable_baselines3.common.envs import IdentityEnvBox
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_difffp import QSM, DiffusionQL

    harness.one_thread()
    results = {}
    for name in args.algos:
        for seed in args.seeds:
            env = IdentityEnvBox(eps=0.5)
            kwargs = dict(policy_kwargs=dict(net_arch=[64, 64]), seed=seed, gamma=0.95, learning_rate=1e-3, **args.kwargs)
            if name == "QSM" or args.td3_noise:
                kwargs["action_noise"] = NormalActionNoise(mean=np.zeros(1), sigma=0.1 * np.ones(1))
            model = {"QSM": QSM, "DiffusionQL": DiffusionQL}[name]("MlpPolicy", env, **kwargs).learn(400)
            row = {}
            for candidates in (8, 1):
                model.policy.deterministic_candidates = candidates
                env.reset(seed=0)
                row[f"best_of_{candidates}"] = float(evaluate_policy(model, env, n_eval_episodes=20, warn=False)[0])
            results[f"{name} seed {seed}"] = row
            print(name, seed, row, flush=True)
    harness.write_record(args.out, results, indent=1, newline=True)


if __name__ == "__main__":
    main()
