"""
What DiffusionQL and QSM share as SB3 off-policy algorithms: the replay buffer, target updates, saving. Their input
checks (arguments and action space) are in :mod:`~sb3_difffp.common.argument_checks`.
"""

import warnings
from collections import defaultdict
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.utils import get_parameters_by_name
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer
from torch.nn import functional as F

from sb3_difffp.common.argument_checks import (
    check_off_policy_arguments,
    check_positive_learning_rate,
    check_spaces,
    exploration_noise_range,
)
from sb3_difffp.common.validation import is_count, is_number
from sb3_difffp.diffusion.actor import DiffusionActor
from sb3_difffp.diffusion.buffers import (
    DiffusionDictReplayBuffer,
    DiffusionHerReplayBuffer,
    DiffusionNStepReplayBuffer,
    DiffusionReplayBuffer,
    DiffusionReplayBufferSamples,
    RefinedActionsMixin,
)
from sb3_difffp.diffusion.critics import StackedCritic
from sb3_difffp.diffusion.ddpm import check_diffusion_arguments
from sb3_difffp.diffusion.policies import DiffusionPolicy, repeat_rows

# train/policy_spread: measured every SPREAD_EVERY gradient steps on SPREAD_STATES states of the batch, SPREAD_SAMPLES
# chain samples each (one chain over 128 rows every 250 updates: a small share of the training time).
SPREAD_EVERY = 250
SPREAD_STATES = 16
SPREAD_SAMPLES = 8


SCHEDULE_KEYS = ("n_diffusion_steps", "beta_schedule")
"""The algorithm's arguments that its policy is built with (the actor's noise schedule)."""


def batch_rows(observations: th.Tensor | dict[str, th.Tensor], rows: int | th.Tensor) -> th.Tensor | dict[str, th.Tensor]:
    """Rows of a batch of observations (a tensor, or a dict of tensors): the first ``rows``, or those an index selects."""
    index = slice(rows) if isinstance(rows, int) else rows
    if isinstance(observations, dict):
        return {key: value[index] for key, value in observations.items()}
    return observations[index]


class DiffusionOffPolicyAlgorithm(OffPolicyAlgorithm):
    """
    Base of the diffusion actor-critic algorithms (DiffusionQL, QSM).

    Subclasses implement ``train()``. This class checks the action space (a bounded Box: the DDPM
    works in SB3's [-1, 1] scale), picks the replay buffer (:class:`~sb3_difffp.diffusion.buffers.DiffusionReplayBuffer`,
    its n-step variant when ``n_steps > 1``, which SB3 would not do for a custom buffer class, or
    :class:`~sb3_difffp.diffusion.buffers.DiffusionDictReplayBuffer` for Dict observations), replaces SB3's
    ``HerReplayBuffer`` by :class:`~sb3_difffp.diffusion.buffers.DiffusionHerReplayBuffer`, and saves every network and
    optimizer.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {}
    policy: DiffusionPolicy
    actor: DiffusionActor
    actor_target: DiffusionActor
    critic: StackedCritic
    critic_target: StackedCritic

    def __init__(
        self,
        policy: Any,
        env: GymEnv | str | None,
        learning_rate: Any,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        *args: Any,
        n_diffusion_steps: int,
        beta_schedule: str,
        exploration_noise_std: float | tuple[float, float],
        exploration_decay_steps: int = 0,
        max_grad_norm: float | None = None,
        policy_delay: int = 1,
        **kwargs: Any,
    ):
        # Bad arguments fail here, before any environment is built.
        check_diffusion_arguments(n_diffusion_steps, beta_schedule)
        check_positive_learning_rate(learning_rate)
        check_off_policy_arguments(
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
        )
        exploration_noise_range(exploration_noise_std, exploration_decay_steps)
        if max_grad_norm is not None and not (is_number(max_grad_norm) and max_grad_norm > 0):
            raise ValueError(f"max_grad_norm must be None (no clipping) or a number > 0, got {max_grad_norm!r}.")
        if not (is_count(policy_delay) and policy_delay >= 1):
            raise ValueError(f"policy_delay must be an integer >= 1 (1: the actor at every update), got {policy_delay!r}.")
        # SB3 asserts on an unbounded Box only later, with a message that does not say what to do: build the env here
        # and check it first (UnsupportedSpaceError is an AssertionError too, as SB3's supported_action_spaces raises).
        if env is not None:
            env = maybe_make_env(env, kwargs.get("verbose", 0))
            check_spaces(type(self).__name__, env.observation_space, env.action_space)
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            *args,
            sde_support=False,
            supported_action_spaces=None,  # checked by check_spaces, with a message that says what to do instead
            support_multi_env=True,
            **kwargs,
        )
        self.n_diffusion_steps = n_diffusion_steps
        self.beta_schedule = beta_schedule
        self.exploration_noise_std = exploration_noise_std
        self.exploration_decay_steps = int(exploration_decay_steps)
        self._owns_action_noise = False
        self.max_grad_norm = None if max_grad_norm is None else float(max_grad_norm)
        self.policy_delay = int(policy_delay)
        self._policy_spread = float("nan")
        for key in SCHEDULE_KEYS:
            if key in self.policy_kwargs and self.policy_kwargs[key] != getattr(self, key):
                raise ValueError(
                    f"{key} is an argument of {type(self).__name__} itself ({key}={getattr(self, key)!r}), not of its "
                    f"policy: give it as {type(self).__name__}(..., {key}={self.policy_kwargs[key]!r})."
                )

    def _setup_replay_buffer_class(self) -> None:
        """Choose the buffer class and its arguments before SB3 builds it."""
        dict_observations = isinstance(self.observation_space, spaces.Dict)
        if self.replay_buffer_class is None:
            if dict_observations:
                self.replay_buffer_class = DiffusionDictReplayBuffer
            else:
                self.replay_buffer_class = DiffusionNStepReplayBuffer if self.n_steps > 1 else DiffusionReplayBuffer
        if self.replay_buffer_class is HerReplayBuffer:
            # SB3's HER buffer samples in its own sample(), without the rows' indices: the subclass records them and
            # keeps its virtual (relabelled) rows from writing refined actions back.
            self.replay_buffer_class = DiffusionHerReplayBuffer
        if issubclass(self.replay_buffer_class, HerReplayBuffer) and not issubclass(
            self.replay_buffer_class, DiffusionHerReplayBuffer
        ):
            raise ValueError(
                f"{type(self).__name__} cannot use {self.replay_buffer_class.__name__}: a subclass of HerReplayBuffer must "
                "derive from DiffusionHerReplayBuffer, whose samples carry their indices and keep virtual rows from "
                "writing refined actions back. Use replay_buffer_class=HerReplayBuffer (replaced by DiffusionHerReplayBuffer)."
            )
        if not issubclass(self.replay_buffer_class, RefinedActionsMixin):
            raise ValueError(
                f"replay_buffer_class must be DiffusionReplayBuffer, DiffusionNStepReplayBuffer, DiffusionDictReplayBuffer, "
                f"HerReplayBuffer or another subclass of RefinedActionsMixin (samples must carry their indices), "
                f"got {self.replay_buffer_class.__name__}."
            )
        if issubclass(self.replay_buffer_class, DictReplayBuffer) != dict_observations:
            raise ValueError(
                f"replay_buffer_class {self.replay_buffer_class.__name__} "
                + ("stores Dict observations only" if not dict_observations else "does not store Dict observations")
                + f", but the observation space is {self.observation_space}"
                + (" (HerReplayBuffer needs a goal-conditioned env with Dict observations)." if not dict_observations else ".")
            )
        if dict_observations and self.n_steps > 1:
            raise ValueError(
                f"n_steps={self.n_steps} is not supported with Dict observations (SB3 has no n-step Dict buffer)."
            )
        if self.n_steps > 1:
            if not issubclass(self.replay_buffer_class, NStepReplayBuffer):
                raise ValueError(
                    f"n_steps={self.n_steps} needs an n-step buffer (DiffusionNStepReplayBuffer), "
                    f"got {self.replay_buffer_class.__name__}."
                )
            if self.optimize_memory_usage:
                raise ValueError(
                    "optimize_memory_usage=True cannot be combined with n_steps > 1 (SB3's n-step buffer does not support it)."
                )
            # SB3 passes n_steps to its own NStepReplayBuffer only; for ours we do it.
            self.replay_buffer_kwargs = {"n_steps": self.n_steps, "gamma": self.gamma, **self.replay_buffer_kwargs}

    def _setup_model(self) -> None:
        check_spaces(type(self).__name__, self.observation_space, self.action_space)
        self._setup_replay_buffer_class()
        # policy_kwargs itself stays the user's, as SB3's load compares it with the policy_kwargs a caller passes.
        user_policy_kwargs = self.policy_kwargs
        self.policy_kwargs = self.policy_constructor_kwargs
        try:
            with warnings.catch_warnings():
                # SB3 warns that n_steps is ignored with a custom buffer class; _setup_replay_buffer_class passed it on.
                warnings.filterwarnings("ignore", message=r"`n_steps=.*` is ignored")
                super()._setup_model()
        finally:
            self.policy_kwargs = user_policy_kwargs
        self._create_aliases()
        self._target_pairs = self._make_target_pairs()
        noise_range = exploration_noise_range(self.exploration_noise_std, self.exploration_decay_steps)
        if self.action_noise is None and max(noise_range) > 0:
            # Exploration: Gaussian noise on the chain's sample while collecting, in the policy's [-1, 1] scale (SB3 adds
            # action noise there and clips). Without it the diffusion policy's spread collapses within a few thousand
            # steps, as a noise-free TD3's would. predict() is left as the policy's own distribution.
            # The action's shape: SB3 adds the noise to the scaled action, of the space's shape (a Box may have several axes).
            shape = self.action_space.shape
            std = self.current_exploration_noise_std()
            self.action_noise = NormalActionNoise(np.zeros(shape), std * np.ones(shape))
            self._owns_action_noise = True

    @property
    def policy_constructor_kwargs(self) -> dict[str, Any]:
        """
        The keyword arguments the policy is built with: ``policy_kwargs`` and the noise schedule, an argument of the
        algorithm that the actor owns (a policy saved or rebuilt alone must sample the same way).
        """
        return {**self.policy_kwargs, **{key: getattr(self, key) for key in SCHEDULE_KEYS}}

    def current_exploration_noise_std(self) -> float:
        """
        The standard deviation of the acting noise at this point of training: ``exploration_noise_std`` if it is one
        number, else linear from its first to its second value over the first ``exploration_decay_steps`` environment
        steps (``num_timesteps``, counted from the start as SB3's DQN counts its exploration schedule), then the second.
        (A given ``action_noise`` is used as it is instead.)
        """
        # From the attributes (not a cached pair): load() restores them, and a model saved before the pair existed too.
        initial, final = exploration_noise_range(self.exploration_noise_std, self.exploration_decay_steps)
        if self.exploration_decay_steps == 0:
            return final
        return initial + (final - initial) * min(1.0, self.num_timesteps / self.exploration_decay_steps)

    def _update_exploration_noise(self) -> None:
        """Set the owned acting noise to :meth:`current_exploration_noise_std` (a given ``action_noise`` is left alone)."""
        if not self._owns_action_noise:
            return
        # With several envs SB3 has wrapped the noise, one copy per env.
        noises = self.action_noise.noises if isinstance(self.action_noise, VectorizedActionNoise) else [self.action_noise]
        std = self.current_exploration_noise_std()
        for noise in noises:
            noise._sigma[:] = std  # type: ignore[union-attr]

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        result = super()._setup_learn(*args, **kwargs)
        # learn() may have reset num_timesteps, and a loaded model's noise must match its step count.
        self._update_exploration_noise()
        return result

    def _on_step(self) -> None:
        """After each environment step: the acting noise of the next one. Counted in environment steps, a long
        uniform-random warm-up (a large ``learning_starts``) spends the early, large noise: the warm-up explores."""
        super()._on_step()
        # Past the anneal (or with a constant noise) the std no longer changes: the step that crossed its end (several
        # envs step n_envs at a time) or _setup_learn set its final value.
        if self.num_timesteps - self.n_envs < self.exploration_decay_steps:
            self._update_exploration_noise()

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """
        ``gradient_steps`` updates, each: the critics on the actions actually taken, then (every ``policy_delay``
        updates, as TD3's delayed policy updates) the actor on the loss of the subclass (:meth:`_actor_loss`) and the
        Polyak / EMA targets.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        logs: dict[str, list[float]] = defaultdict(list)
        for _ in range(gradient_steps):
            replay_data: DiffusionReplayBufferSamples = self.replay_buffer.sample(  # type: ignore[union-attr,assignment]
                batch_size, env=self._vec_normalize_env
            )
            self._train_critic(replay_data, logs)
            # TD3's delayed policy updates: the actor and the targets every policy_delay critic steps.
            if self._n_updates % self.policy_delay == 0:
                actor_loss = self._actor_loss(replay_data, logs)
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self._clip_gradients(self.actor.optimizer, logs, "actor_grad_norm")
                self.actor.optimizer.step()
                logs["actor_loss"].append(actor_loss.item())
                self._update_targets()
            if self._n_updates % SPREAD_EVERY == 0:
                self._policy_spread = self.policy_spread(batch_rows(replay_data.observations, SPREAD_STATES))
            self._n_updates += 1
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/policy_spread", self._policy_spread)
        if self._owns_action_noise:
            # A given action_noise is the user's: its size is theirs to log.
            self.logger.record("train/exploration_noise_std", self.current_exploration_noise_std())
        for key, values in logs.items():
            self.logger.record(f"train/{key}", np.mean(values))

    def _clip_gradients(self, optimizer: th.optim.Optimizer, logs: dict[str, list[float]], key: str) -> None:
        """Clip the gradient norm of the optimizer's parameters to ``max_grad_norm`` (if set) and log the norm before it."""
        if self.max_grad_norm is None:
            return
        parameters = [param for group in optimizer.param_groups for param in group["params"]]
        logs[key].append(th.nn.utils.clip_grad_norm_(parameters, self.max_grad_norm).item())

    def policy_spread(self, observations: th.Tensor, n_samples: int = SPREAD_SAMPLES) -> float:
        """
        The policy's per-state spread: the standard deviation of ``n_samples`` chain samples at each observation, in
        the [-1, 1] scale, averaged over the observations and the action dimensions (logged as ``train/policy_spread``;
        the exploration noise is not part of it).
        """
        with th.inference_mode():
            actions = self.actor.sample(repeat_rows(observations, n_samples))
            actions = actions.reshape(-1, n_samples, actions.shape[-1])
        return actions.std(dim=1).mean().item()

    def _target_actions(self, next_observations: th.Tensor) -> th.Tensor:
        """The actions ``a'`` of the critic target, sampled from the EMA target actor (called without grad)."""
        return self.actor_target.sample(next_observations)

    def _critic_target_actions(self, replay_data: DiffusionReplayBufferSamples) -> th.Tensor:
        """The actions ``a'`` of the batch's critic target (called without grad): :meth:`_target_actions` of ``s'``."""
        return self._target_actions(replay_data.next_observations)

    def _train_critic(self, replay_data: DiffusionReplayBufferSamples, logs: dict[str, list[float]]) -> None:
        """One step on ``sum_j (Q_j(s, a) - y)^2``, ``y = r + gamma (1 - d) min_j Q'_j(s', a')``, ``a`` the action taken."""
        # n-step buffers give gamma ** (steps actually taken) per row
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        with th.no_grad():
            next_actions = self._critic_target_actions(replay_data)
            next_q = self.critic_target.min_forward(replay_data.next_observations, next_actions)
            target_q = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q
        current_q = self.critic(replay_data.observations, replay_data.actions)
        critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)
        assert isinstance(critic_loss, th.Tensor)
        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self._clip_gradients(self.critic.optimizer, logs, "critic_grad_norm")
        self.critic.optimizer.step()
        logs["critic_loss"].append(critic_loss.item())
        logs["q_value"].append(current_q[0].mean().item())

    def _actor_loss(self, replay_data: DiffusionReplayBufferSamples, logs: dict[str, list[float]]) -> th.Tensor:
        """The loss the actor's optimizer minimises for this batch (after the critic step)."""
        raise NotImplementedError

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.actor_target = self.policy.actor_target
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target

    def _make_target_pairs(self) -> tuple[list[th.Tensor], list[th.Tensor], list[th.Tensor], list[th.Tensor]]:
        # With a shared features extractor its target copy is reached through both targets; list each tensor once.
        sources: list[th.Tensor] = []
        targets: list[th.Tensor] = []
        seen: set[int] = set()
        for online, target in ((self.critic, self.critic_target), (self.actor, self.actor_target)):
            for param, target_param in zip(online.parameters(), target.parameters()):
                if id(target_param) not in seen:
                    seen.add(id(target_param))
                    sources.append(param)
                    targets.append(target_param)
        stats = get_parameters_by_name(self.critic, ["running_"]) + get_parameters_by_name(self.actor, ["running_"])
        stats_target = get_parameters_by_name(self.critic_target, ["running_"]) + get_parameters_by_name(
            self.actor_target, ["running_"]
        )
        return sources, targets, stats, stats_target

    def _update_targets(self) -> None:
        """Polyak updates ``theta' <- (1 - tau) theta' + tau theta`` of the critic and of the EMA actor, in one fused call."""
        sources, targets, stats, stats_target = self._target_pairs
        with th.no_grad():
            th._foreach_lerp_(targets, sources, self.tau)
            for stat, stat_target in zip(stats, stats_target):  # batch-norm running statistics are copied, as in SB3
                stat_target.copy_(stat)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor", "actor_target", "critic", "critic_target", "_target_pairs"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer"], []
