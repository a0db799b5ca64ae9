"""The configurations the benchmarks compare: same network sizes (2 x 256) and budgets for every algorithm."""

from typing import Any

import torch as th
from stable_baselines3 import SAC, TD3

from sb3_difffp import QSM, DiffusionQL

NET_ARCH = [256, 256]

# name -> (algorithm class, keyword arguments). Everything not named takes the algorithm's default.
CONFIGS: dict[str, tuple[type, dict[str, Any]]] = {
    "SAC": (SAC, {}),
    "TD3": (TD3, {}),
    "DiffusionQL": (DiffusionQL, {}),
    "DiffusionQL noise=0": (DiffusionQL, {"exploration_noise_std": 0.0}),
    "DiffusionQL noise=0.2": (DiffusionQL, {"exploration_noise_std": 0.2}),
    "DiffusionQL radius=None": (DiffusionQL, {"refinement_radius": None}),
    "DiffusionQL radius=0.5": (DiffusionQL, {"refinement_radius": 0.5}),
    "DiffusionQL T=5": (DiffusionQL, {"n_diffusion_steps": 5}),
    # The defaults before exploration noise, the DDIM deterministic action and the refinement warm-up.
    "DiffusionQL previous defaults": (
        DiffusionQL,
        {"n_diffusion_steps": 5, "exploration_noise_std": 0.0, "refinement_starts": 0},
    ),
    "QSM official": (QSM, {"q_score_normalization": "none", "q_score_scale": 50.0, "n_diffusion_steps": 5}),
    "DiffusionQL action_gradient": (DiffusionQL, {"persist_refined_actions": True}),
    "DiffusionQL action_gradient no-persist": (DiffusionQL, {"persist_refined_actions": False}),
    "DiffusionQL action_gradient no-persist K=20": (
        DiffusionQL,
        {"persist_refined_actions": False, "action_gradient_steps": 20},
    ),
    "DiffusionQL q_loss": (DiffusionQL, {"policy_improvement": "q_loss"}),
    "QSM": (QSM, {}),
    "DiffusionQL T=10": (DiffusionQL, {"n_diffusion_steps": 10}),
    "DiffusionQL K=5": (DiffusionQL, {"action_gradient_steps": 5}),
    "DiffusionQL cosine": (DiffusionQL, {"beta_schedule": "cosine"}),
    "DiffusionQL Mish": (DiffusionQL, {"policy_kwargs": {"activation_fn": th.nn.Mish}}),
    # DIPO's published settings (arXiv 2305.13122, its released agent): T 100 cosine, K 20, Mish 3 x 256,
    # refinement that does not persist (its write-back has no effect).
    "DiffusionQL DIPO settings": (
        DiffusionQL,
        {
            "n_diffusion_steps": 100,
            "beta_schedule": "cosine",
            "action_gradient_steps": 20,
            "persist_refined_actions": False,
            "policy_kwargs": {"net_arch": [256, 256, 256], "activation_fn": th.nn.Mish},
        },
    ),
}


def make_model(name: str, env: Any, seed: int, **overrides: Any) -> Any:
    """A fresh model of configuration ``name``; 2 x 256 networks unless the configuration says otherwise."""
    cls, kwargs = CONFIGS[name]
    # SB3 writes into policy_kwargs (SAC adds use_sde): each model gets its own copy.
    policy_kwargs = {"net_arch": NET_ARCH, **kwargs.get("policy_kwargs", {})}
    return cls("MlpPolicy", env, seed=seed, **{**kwargs, **overrides, "policy_kwargs": policy_kwargs})
