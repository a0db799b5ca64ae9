"""Which deterministic action scores best? Four ways to act, on saved DiffusionQL Pendulum models.

- ``ddim, observation start`` (the default of ``predict(deterministic=True)``): the DDIM chain from noise computed
  from the observation;
- ``ancestral, no noise, observation start``: the ancestral chain from the same start, without its noise;
- ``ancestral, no noise, zero start``: the chain from a_T = 0 without noise;
- ``one fixed draw``: the previous release's action, one noise sequence of torch seed 0 for every state and step;
- ``stochastic``: ``predict(deterministic=False)``.

Each is evaluated on the same 10 seeded episodes of Pendulum-v1 per model.

    python benchmarks/deterministic_actions.py benchmarks/logs/pendulum/models/DiffusionQL__seed*.zip
"""

from pathlib import Path

import gymnasium as gym
import harness
import numpy as np
import torch as th

from sb3_difffp import DiffusionQL
from sb3_difffp.diffusion.ddpm import ddpm_sample


def acting(model: DiffusionQL, mode: str):
    actor = model.actor
    steps, action_dim = actor.n_diffusion_steps, actor.denoiser.action_dim

    def act(obs: np.ndarray) -> np.ndarray:
        if mode == "stochastic":
            return model.predict(obs, deterministic=False)[0]
        if mode == "ddim, observation start":
            return model.predict(obs, deterministic=True)[0]
        with th.inference_mode():
            obs_tensor = th.as_tensor(obs[None], dtype=th.float32)
            if mode == "one fixed draw":
                noise = th.randn((steps + 1, 1, action_dim), generator=th.Generator().manual_seed(0))
            else:
                noise = actor.deterministic_noise(obs_tensor)
                if mode == "ancestral, no noise, zero start":
                    noise = th.zeros_like(noise)
            features = actor.extract_features(obs_tensor, actor.features_extractor)
            action = ddpm_sample(actor.denoiser, actor.schedule, features, noise=noise, clip=actor.sample_clip)[0].numpy()
        return model.policy.unscale_action(action)

    return act


MODES = [
    "ddim, observation start",
    "ancestral, no noise, observation start",
    "ancestral, no noise, zero start",
    "one fixed draw",
    "stochastic",
]


def evaluate(act, seed: int, episodes: int) -> float:
    env = gym.make("Pendulum-v1")
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 + 100 * seed + episode)
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=harness.LOGS / "deterministic_actions.json")
    args = parser.parse_args()
    harness.one_thread()
    results = {}
    for path in args.models:
        model = DiffusionQL.load(path, device="cpu")
        seed = int(path.stem.rsplit("seed", 1)[1])
        th.manual_seed(seed)
        results[path.stem] = {mode: evaluate(acting(model, mode), seed, args.episodes) for mode in MODES}
        print(path.stem, {mode: round(value) for mode, value in results[path.stem].items()}, flush=True)
    harness.write_record(args.out, results)
    harness.print_table(["model", *MODES], ([name, *(f"{row[mode]:.0f}" for mode in MODES)] for name, row in results.items()))


if __name__ == "__main__":
    main()
