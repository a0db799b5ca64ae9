from typing import Any, ClassVar, TypeVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from torch.nn import functional as F

from sb3_difffp.common.validation import is_number
from sb3_difffp.diffusion.buffers import DiffusionReplayBufferSamples
from sb3_difffp.diffusion.ddpm import DEFAULT_DIFFUSION_STEPS
from sb3_difffp.diffusion.off_policy import DiffusionOffPolicyAlgorithm
from sb3_difffp.qsm.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, QSMPolicy

SelfQSM = TypeVar("SelfQSM", bound="QSM")

Q_SCORE_NORMALIZATIONS = ("batch", "none")


class QSM(DiffusionOffPolicyAlgorithm):
    """
    Q-Score Matching (Psenka et al. 2023, arXiv 2312.11752; official code Alescontrela/score_matching_rl),
    a baseline of the DiffFP paper.

    The denoiser is trained to match the action-gradient field of the critics at noised replay actions:
    with ``a_t = sqrt(abar_t) a + sqrt(1 - abar_t) eps`` (t uniform) and ``J = mean_j grad_a Q_j(s, a_t)``
    (no gradient through J), the actor loss is ``|| -M_q J - eps_theta(a_t, t, s) ||^2`` in the official
    code (``q_score_normalization="none"``, with ``q_score_scale=50`` and ``n_diffusion_steps=5``). That
    target grows with the critic's scale, and the chain, a gradient ascent of gain ``c_t M_q |Q''|`` per
    step, overshoots to the bounds: with M_q = 50 nearly every sample sits at +-1. The default
    (``"batch"``) is scale-free: ``|| -M_q sigma_t J / mean_batch ||J|| - eps_theta ||^2`` with
    ``sigma_t = sqrt(1 - abar_t)``, the DDPM relation ``eps = -sigma_t * score`` for a Boltzmann policy
    over ``Q / mean ||J||``. Since
    ``eps_theta`` estimates ``-sqrt(1 - abar_t)`` times the score, the sampler then climbs ``Q``: this is the
    sign of the official code (its README writes it reversed). Twin critics learn from the actions taken,
    with a target ``y = r + gamma (1 - d) min_j Q'_j(s', a')`` where ``a'`` is the EMA target actor's sample
    plus clipped Gaussian noise. Acting adds N(0, ``exploration_noise_std``) to the sampled action, as the
    official agent does (unless an ``action_noise`` is given).

    :param policy: the policy model to use ("MlpPolicy", "CnnPolicy" for images, "MultiInputPolicy" for Dict
        observations, or a QSMPolicy subclass)
    :param env: the environment to learn from (if registered in Gymnasium, can be str)
    :param learning_rate: learning rate of the actor and critic Adam optimizers, or a schedule of the
        remaining progress (1 to 0)
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many uniform-random steps to collect before learning starts
    :param batch_size: minibatch size of each gradient step
    :param tau: Polyak coefficient of the critic targets and of the EMA target actor
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps, or a tuple such as ``(5, "step")``
    :param gradient_steps: gradient steps after each rollout (-1: as many as environment steps)
    :param action_noise: exploration noise added to the sampled action; default
        N(0, ``exploration_noise_std``) on every action dimension
    :param replay_buffer_class: a subclass of :class:`~sb3_difffp.diffusion.buffers.RefinedActionsMixin`
    :param replay_buffer_kwargs: keyword arguments of the replay buffer
    :param optimize_memory_usage: SB3's memory-efficient replay buffer
    :param n_steps: n-step returns for the critic target
    :param n_diffusion_steps: number of diffusion steps T (the package's default, 10; official: 5)
    :param beta_schedule: noise schedule: ``"vp"`` (the official code's, and the default), ``"cosine"``, ``"linear"`` or
        ``"geometric"``
    :param q_score_scale: M_q, the scale of the critic's action gradient the denoiser matches (official: 50, with
        ``q_score_normalization="none"``)
    :param q_score_normalization: ``"batch"`` (scale-free, the default) or ``"none"`` (the official target)
    :param target_policy_noise: standard deviation of the Gaussian noise on the critic target's actions
    :param target_noise_clip: the noise is clipped to [-target_noise_clip, target_noise_clip] before the
        actions are clamped to [-1, 1]
    :param exploration_noise_std: standard deviation of the acting noise when ``action_noise`` is None
        (official: 0.1; 0 disables it), a pair (initial, final) annealed over ``exploration_decay_steps``, or
        ``"auto"``: tuned so that the acting distribution's entropy meets ``target_entropy``, as SAC tunes its entropy
        coefficient (logged as ``train/exploration_noise_std`` and ``train/policy_entropy``)
    :param exploration_decay_steps: environment steps (from the start, warm-up included) over which a pair
        ``exploration_noise_std`` goes linearly from its initial to its final value
    :param target_entropy: with ``exploration_noise_std="auto"``, the entropy (nats) of the acting distribution that
        the noise is tuned to; ``"auto"``: SAC's ``-dim(A)``
    :param entropy_estimator: with ``exploration_noise_std="auto"``, how that entropy is estimated from chain samples:
        ``"knn"`` (Kozachenko-Leonenko), ``"gmm"`` (a Gaussian mixture, DACER's) or ``"gaussian"``
        (:mod:`~sb3_difffp.diffusion.exploration`)
    :param max_grad_norm: if given, the gradient norms of the critics and of the actor are clipped to it before
        each optimizer step (logged as ``train/critic_grad_norm`` and ``train/actor_grad_norm``); None: no clipping
    :param policy_delay: the actor (and the targets) are updated once every ``policy_delay`` critic updates (TD3's
        delayed policy updates, Fujimoto et al. 2018); 1, the default, updates them at every gradient step
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments of the policy (``net_arch``, ``activation_fn``, ``sample_clip``, ...)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: device of the networks ("auto", "cpu", "cuda")
    :param _init_setup_model: whether to build the networks on creation
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: QSMPolicy

    def __init__(
        self,
        policy: str | type[QSMPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        n_diffusion_steps: int = DEFAULT_DIFFUSION_STEPS,
        beta_schedule: str = "vp",
        q_score_scale: float = 3.0,
        q_score_normalization: str = "batch",
        target_policy_noise: float = 0.1,
        target_noise_clip: float = 0.5,
        exploration_noise_std: float | tuple[float, float] | str = 0.1,
        exploration_decay_steps: int = 0,
        target_entropy: float | str = "auto",
        entropy_estimator: str = "knn",
        max_grad_norm: float | None = None,
        policy_delay: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        if not (is_number(q_score_scale) and q_score_scale > 0):
            raise ValueError(f"q_score_scale (M_q) must be > 0, got {q_score_scale!r}.")
        if q_score_normalization not in Q_SCORE_NORMALIZATIONS:
            allowed = ", ".join(map(repr, Q_SCORE_NORMALIZATIONS))
            raise ValueError(f"Unknown q_score_normalization {q_score_normalization!r}: choose one of {allowed}.")
        for name, value in (("target_policy_noise", target_policy_noise), ("target_noise_clip", target_noise_clip)):
            if not (is_number(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value!r}.")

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
            action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            n_diffusion_steps=n_diffusion_steps,
            beta_schedule=beta_schedule,
            exploration_noise_std=exploration_noise_std,
            exploration_decay_steps=exploration_decay_steps,
            target_entropy=target_entropy,
            entropy_estimator=entropy_estimator,
            max_grad_norm=max_grad_norm,
            policy_delay=policy_delay,
        )
        self.q_score_scale = q_score_scale
        self.q_score_normalization = q_score_normalization
        self.target_policy_noise = target_policy_noise
        self.target_noise_clip = target_noise_clip

        if _init_setup_model:
            self._setup_model()

    def _target_actions(self, next_observations: th.Tensor) -> th.Tensor:
        actions = self.actor_target.sample(next_observations)
        noise = (th.randn_like(actions) * self.target_policy_noise).clamp(-self.target_noise_clip, self.target_noise_clip)
        return (actions + noise).clamp(-1.0, 1.0)

    def _actor_loss(self, replay_data: DiffusionReplayBufferSamples, logs: dict[str, list[float]]) -> th.Tensor:
        return self.q_score_matching_loss(replay_data.observations, replay_data.actions)

    def q_score_matching_loss(self, observations: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        ``|| -M_q mean_j grad_a Q_j(s, a_t) - eps_theta(a_t, t, s) ||^2`` at ``a_t = sqrt(abar_t) a + sqrt(1 - abar_t) eps``,
        averaged over the batch and the action dimensions (QSM, arXiv 2312.11752, Eq. 8 with the official sign).
        """
        schedule = self.actor.schedule
        t = schedule.sample_timesteps(actions.shape[0], actions.device)
        noisy_actions = schedule.q_sample(actions, t, th.randn_like(actions)).requires_grad_(True)
        q_values = th.cat(self.critic(observations, noisy_actions), dim=1)
        # Gradient with respect to the actions only, and none flows back through it: J is a fixed target.
        (q_grad,) = th.autograd.grad(q_values.mean(dim=1).sum(), noisy_actions)
        if self.q_score_normalization == "batch":
            # Scale-free: dividing by the batch's mean gradient norm makes the target the same for Q and c * Q, so the
            # chain's gain no longer grows with the critic's scale (with M_q = 50 and a raw gradient it overshoots to
            # the bounds). The factor sigma_t = sqrt(1 - abar_t) is the DDPM relation eps = -sigma_t * score for the
            # Boltzmann policy pi ~ exp(M_q Q / scale): steps near the end of the chain are small, so it settles.
            q_grad = q_grad / (q_grad.norm(dim=1).mean() + 1e-8)
            q_grad = q_grad * schedule.sqrt_one_minus_alphas_cumprod[t].unsqueeze(-1)
        eps_pred = self.actor.noise_prediction(observations, noisy_actions.detach(), t)
        return F.mse_loss(eps_pred, -self.q_score_scale * q_grad)

    def learn(
        self: SelfQSM,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "QSM",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfQSM:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
