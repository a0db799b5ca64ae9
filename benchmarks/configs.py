"""The configurations the benchmarks compare: same network sizes (2 x 256) and budgets for every algorithm."""

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC, TD3

from sb3_difffp import QSM, DiffusionQL

NET_ARCH = [256, 256]


class OnlineTargetDiffusionQL(DiffusionQL):
    """Screening variant: the critic target's a' from the online actor (as SAC), not the EMA actor."""

    def _target_actions(self, next_observations):
        return self.actor.sample(next_observations)


class AnnealedDiffusionQL(DiffusionQL):
    """Acting noise annealed linearly from 0.6 to 0.1 over the first 5000 gradient steps: the screening variant, and
    the default of DiffusionQL before the anneal counted environment steps (a long warm-up did not spend it)."""

    def train(self, gradient_steps, batch_size=256):
        std = 0.1 + 0.5 * max(0.0, 1.0 - self._n_updates / 5000)
        self.action_noise._sigma[:] = std
        super().train(gradient_steps, batch_size)


class PolicyStoreDiffusionQL(DiffusionQL):
    """Screening variant: the refined store starts at the policy's own action (before the noise), not the taken one."""

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        action, buffer_action = super()._sample_action(learning_starts, None, n_envs)
        self._policy_buffer_action = buffer_action.copy()
        if action_noise is not None:
            buffer_action = np.clip(buffer_action + action_noise(), -1, 1)
            action = self.policy.unscale_action(buffer_action)
        return action, buffer_action

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        pos = replay_buffer.pos
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        replay_buffer.refined_actions[pos] = self._policy_buffer_action.reshape(replay_buffer.refined_actions[pos].shape)


class JitteredDiffusionQL(DiffusionQL):
    """Screening variant: the actor fits the refined actions plus N(0, 0.2) (exploration inside the policy)."""

    def _actor_loss(self, replay_data, logs):
        if self._n_updates < self.refinement_starts:
            return self.actor.loss(replay_data.observations, replay_data.actions)
        refined = self._refine_actions(replay_data.observations, replay_data.refined_actions, replay_data.actions)
        self.replay_buffer.set_refined_actions(replay_data.batch_indices, replay_data.env_indices, refined.cpu().numpy())
        jittered = (refined + 0.2 * th.randn_like(refined)).clamp(-1, 1)
        return self.actor.loss(replay_data.observations, jittered)


# Per task, what every configuration gets: rl-zoo3's SAC hyperparameters of the task (its files name the -v4 ids),
# applied to every learner where they apply. Pendulum-v1 takes each algorithm's defaults.
ENV_KWARGS: dict[str, dict[str, Any]] = {
    "HalfCheetah-v5": {"learning_starts": 10_000},
    "Hopper-v5": {"learning_starts": 10_000},
}

# name -> (algorithm class, keyword arguments). Everything not named takes the algorithm's default.
CONFIGS: dict[str, tuple[type, dict[str, Any]]] = {
    "SAC": (SAC, {}),
    "TD3": (TD3, {}),
    "DiffusionQL": (DiffusionQL, {}),
    "DiffusionQL noise=0": (DiffusionQL, {"exploration_noise_std": 0.0}),
    # The default of the previous release: a constant noise of 0.1.
    "DiffusionQL noise=0.1": (DiffusionQL, {"exploration_noise_std": 0.1}),
    "DiffusionQL noise=0.2": (DiffusionQL, {"exploration_noise_std": 0.2}),
    "DiffusionQL clip=1": (DiffusionQL, {"max_grad_norm": 1.0}),
    "DiffusionQL policy store": (PolicyStoreDiffusionQL, {}),
    "DiffusionQL online target": (OnlineTargetDiffusionQL, {}),
    "DiffusionQL jitter=0.2": (JitteredDiffusionQL, {}),
    "DiffusionQL noise=0.5": (DiffusionQL, {"exploration_noise_std": 0.5}),
    "DiffusionQL anneal 0.6-0.1 5k": (AnnealedDiffusionQL, {}),
    "DiffusionQL noise=0.3": (DiffusionQL, {"exploration_noise_std": 0.3}),
    "DiffusionQL clip=1 noise=0.3": (DiffusionQL, {"max_grad_norm": 1.0, "exploration_noise_std": 0.3}),
    "DiffusionQL learning_starts=1000": (DiffusionQL, {"learning_starts": 1000}),
    "DiffusionQL clip=1 noise=0.2": (DiffusionQL, {"max_grad_norm": 1.0, "exploration_noise_std": 0.2}),
    "DiffusionQL radius=None": (DiffusionQL, {"refinement_radius": None}),
    "DiffusionQL radius=0.5": (DiffusionQL, {"refinement_radius": 0.5}),
    "DiffusionQL T=5": (DiffusionQL, {"n_diffusion_steps": 5}),
    "DiffusionQL lr=1e-3": (DiffusionQL, {"learning_rate": 1e-3}),
    # Same training as "DiffusionQL"; the deterministic action is the best of 8 observation-keyed samples by the critics.
    "DiffusionQL best-of-8": (DiffusionQL, {"policy_kwargs": {"deterministic_candidates": 8}}),
    # Noise levels spaced geometrically from 0.05 (vp's finest is 0.24 at T = 10), with and without refined actions
    # written back only after 1,000 gradient steps (the critic's maximum before then moves the whole store).
    "DiffusionQL geometric": (DiffusionQL, {"beta_schedule": "geometric", "policy_kwargs": {"deterministic_candidates": 8}}),
    "DiffusionQL geometric late persistence": (
        DiffusionQL,
        {"beta_schedule": "geometric", "persistence_starts": 1000, "policy_kwargs": {"deterministic_candidates": 8}},
    ),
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
    # The critic target's a' from a k-step DDIM chain of the EMA actor instead of its full 10-step ancestral chain (the
    # default; "DiffusionQL full target chain" names it for the speed runs of 2026-12-21).
    "DiffusionQL target k=1": (DiffusionQL, {"target_diffusion_steps": 1}),
    "DiffusionQL target k=2": (DiffusionQL, {"target_diffusion_steps": 2}),
    "DiffusionQL target k=3": (DiffusionQL, {"target_diffusion_steps": 3}),
    "DiffusionQL full target chain": (DiffusionQL, {"target_diffusion_steps": None}),
    # TD3's delayed policy updates: the actor's refinement and fit, and the targets, every second critic update.
    "DiffusionQL policy_delay=2": (DiffusionQL, {"policy_delay": 2}),
    "DiffusionQL policy_delay=2 target k=2": (DiffusionQL, {"policy_delay": 2, "target_diffusion_steps": 2}),
    "DiffusionQL K=5": (DiffusionQL, {"action_gradient_steps": 5}),
    # One refinement step at twice the rate: Adam's first step from a fresh state moves each coordinate by about the
    # rate times the gradient's sign, so while the sign holds this is the default's two steps for one critic pass.
    "DiffusionQL K=1 lr=0.06": (DiffusionQL, {"action_gradient_steps": 1, "action_lr": 0.06}),
    "DiffusionQL K=1 lr=0.06 target k=1": (
        DiffusionQL,
        {"action_gradient_steps": 1, "action_lr": 0.06, "target_diffusion_steps": 1},
    ),
    "DiffusionQL K=1 lr=0.06 target k=2": (
        DiffusionQL,
        {"action_gradient_steps": 1, "action_lr": 0.06, "target_diffusion_steps": 2},
    ),
    # The critic target's a' from the refined action the buffer holds for s' (no denoiser pass), alone and with the
    # single refinement step.
    "DiffusionQL replay target": (DiffusionQL, {"target_action_source": "replay"}),
    "DiffusionQL K=1 lr=0.06 replay target": (
        DiffusionQL,
        {"action_gradient_steps": 1, "action_lr": 0.06, "target_action_source": "replay"},
    ),
    # and TD3's target policy smoothing (noise 0.2 clipped at 0.5) on a': a refined action chased the critics' errors
    "DiffusionQL replay target smoothed": (DiffusionQL, {"target_action_source": "replay", "target_policy_noise": 0.2}),
    "DiffusionQL K=1 lr=0.06 replay target smoothed": (
        DiffusionQL,
        {"action_gradient_steps": 1, "action_lr": 0.06, "target_action_source": "replay", "target_policy_noise": 0.2},
    ),
    # and the rows the buffer holds no a' for (truncated episode ends, the newest row) through a 1-pass DDIM chain
    "DiffusionQL K=1 lr=0.06 replay target 1-pass rest": (
        DiffusionQL,
        {"action_gradient_steps": 1, "action_lr": 0.06, "target_action_source": "replay", "target_diffusion_steps": 1},
    ),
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
