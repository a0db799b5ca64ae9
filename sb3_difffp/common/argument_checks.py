"""
The checks DiffusionQL and QSM make on their input before SB3's constructor sees it, with messages that say what is
allowed: the SB3 off-policy arguments, the noise schedule, the exploration noise, and the environment's action space
(:class:`UnsupportedSpaceError`). Fictitious play and the experiments check every learner's keyword arguments with
:func:`check_learner_kwargs` before anything is built or written.
"""

import difflib
import inspect
import os
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import TrainFrequencyUnit

from sb3_difffp.common.io import one_line, quote
from sb3_difffp.common.validation import (
    MAX_BATCH_SIZE,
    MAX_BUFFER_SIZE,
    MAX_TIMESTEPS,
    is_bounded,
    is_count,
    is_finite_number,
    is_int,
    is_number,
)


def check_positive_learning_rate(learning_rate: Any) -> None:
    """
    Refuse a learning rate that is not > 0. A schedule must start > 0 and never be negative: SB3's linear
    schedule (rl-zoo3's ``lin_3e-4``) reaches 0 at the end of training, which is allowed.
    """

    start, end = (learning_rate(1.0), learning_rate(0.0)) if callable(learning_rate) else (learning_rate, learning_rate)
    if not (is_number(start) and start > 0 and is_number(end) and end >= 0):
        shown = start if not (is_number(start) and start > 0) else end
        raise ValueError(f"learning_rate must be a positive number or a schedule of positive numbers, got {shown!r}.")


TRAIN_FREQ_UNITS = ("step", "episode")


def check_off_policy_arguments(**arguments: Any) -> None:
    """
    Refuse the SB3 off-policy arguments among ``arguments`` (learning_rate, buffer_size, learning_starts, batch_size,
    tau, gamma, train_freq, gradient_steps, and the others SB3's constructors store unchecked: n_steps, action_noise,
    the replay buffer's class and arguments, tensorboard_log, verbose, the gSDE options, SAC's target_update_interval,
    TD3's policy_delay and target noise) that no learner can train with, and the sizes past what memory holds
    (:data:`~sb3_difffp.common.validation.MAX_BUFFER_SIZE`, ...); the others are left to the learner. DiffusionQL and
    QSM check theirs on creation; the experiments check every learner's with this before a run starts.
    """
    checks = {
        # inf, or a number past float32's range, makes every weight NaN at the first step.
        "learning_rate": (lambda v: callable(v) or (_is_float32(v) and v > 0), "a number > 0 or a schedule"),
        "buffer_size": (lambda v: is_int(v, 1), "an integer >= 1 (transitions)"),
        "learning_starts": (is_count, "an integer >= 0 (environment steps)"),
        "batch_size": (lambda v: is_int(v, 1), "an integer >= 1"),
        "tau": (lambda v: is_number(v) and 0 <= v <= 1, "a number in [0, 1]"),
        "gamma": (lambda v: is_number(v) and 0 <= v <= 1, "a number in [0, 1]"),
        "train_freq": (
            _is_train_freq,
            "an integer >= 1 (environment steps) or a tuple (integer >= 1, 'step' or 'episode'), e.g. (2, 'episode')",
        ),
        # 0 collects without training, as in SB3.
        "gradient_steps": (lambda v: is_int(v, 0) or (is_int(v) and v == -1), "an integer >= 0, or -1 (as many as steps)"),
        # The other arguments of SB3's off-policy learners: SB3 stores them as given and uses them only once the run
        # has started (a tensorboard folder at the first learn, the noise at the first action, n-step returns at the
        # first batch), where a value of another kind fails inside SB3 or torch with a traceback.
        "n_steps": (
            lambda v: is_int(v, 1) and v <= MAX_RETURN_STEPS,
            f"an integer from 1 to {MAX_RETURN_STEPS} (n-step returns)",
        ),
        "action_noise": (lambda v: v is None or isinstance(v, ActionNoise), "None or an SB3 ActionNoise"),
        "replay_buffer_class": (
            lambda v: v is None or (isinstance(v, type) and issubclass(v, ReplayBuffer)),
            "None or a ReplayBuffer class",
        ),
        "replay_buffer_kwargs": (lambda v: v is None or isinstance(v, dict), "None or a dict of the buffer's arguments"),
        "optimize_memory_usage": (lambda v: isinstance(v, bool), "true or false"),
        "stats_window_size": (
            lambda v: is_int(v, 1) and v <= MAX_EPISODE_WINDOW,
            f"an integer from 1 to {MAX_EPISODE_WINDOW}",
        ),
        "tensorboard_log": (lambda v: v is None or isinstance(v, (str, os.PathLike)), "None or a folder (a string)"),
        "verbose": (lambda v: is_int(v, 0) and v <= 2, "0, 1 or 2"),
        "use_sde": (lambda v: isinstance(v, bool), "true or false"),
        "use_sde_at_warmup": (lambda v: isinstance(v, bool), "true or false"),
        "sde_sample_freq": (lambda v: is_int(v, -1) and v <= MAX_TIMESTEPS, "an integer >= -1 (-1: once per rollout)"),
        "target_update_interval": (lambda v: is_int(v, 1) and v <= MAX_TIMESTEPS, "an integer >= 1 (gradient steps)"),
        "policy_delay": (lambda v: is_int(v, 1) and v <= MAX_TIMESTEPS, "an integer >= 1 (gradient steps)"),
        "target_policy_noise": (lambda v: _is_float32(v) and v >= 0, "a number >= 0 (a standard deviation)"),
        "target_noise_clip": (lambda v: _is_float32(v) and v >= 0, "a number >= 0"),
        # SAC's: NaN here makes NaN actions at the first gradient step.
        "ent_coef": (
            lambda v: (isinstance(v, str) and v.startswith("auto")) or (_is_float32(v) and v >= 0),
            "'auto', 'auto_<initial value>' or a number >= 0",
        ),
        "target_entropy": (lambda v: v == "auto" or _is_float32(v), "'auto' or a number"),
    }
    # What SB3 allocates at once (the buffer when it builds the learner, a batch at each step): a typo of many digits
    # fails there as a MemoryError, or numpy's "Maximum allowed dimension exceeded", once the run has started.
    limits = {
        "buffer_size": (MAX_BUFFER_SIZE, "transitions, allocated when the learner is built"),
        "batch_size": (MAX_BATCH_SIZE, "transitions per gradient step"),
        "learning_starts": (MAX_TIMESTEPS, "environment steps"),
        "gradient_steps": (MAX_TIMESTEPS, "gradient steps per rollout"),
        # Beyond 1 a step moves a weight by more than its own scale: the networks diverge to NaN actions within the
        # first best response (SAC at 2.5 on the racing game).
        "learning_rate": (MAX_LEARNING_RATE, "a larger step moves each weight past its own scale"),
        # QSM's M_q, which scales the critic's action gradient (the official code's is 50): QSM checks that it is a
        # number > 0, and at 2**40 the denoiser's target overflows to NaN actions.
        "q_score_scale": (MAX_SCORE_SCALE, "it scales the critic's action gradient; the official code's is 50"),
    }
    for name, value in arguments.items():
        if name in checks and not checks[name][0](value):
            raise ValueError(f"{name} must be {checks[name][1]}, got {quote(value)}.")
        if name in limits and is_number(value) and value > limits[name][0]:
            raise ValueError(f"{name} must be at most {limits[name][0]} ({limits[name][1]}), got {quote(value)}.")


MAX_RETURN_STEPS = 10_000
"""The most steps of an n-step return (``n_steps``): each batch gathers that many transitions per row."""
MAX_EPISODE_WINDOW = 10**6
"""The most episodes of SB3's statistics window (``stats_window_size``)."""
MAX_LEARNING_RATE = 1.0
"""The largest learning rate (``learning_rate``): beyond it a step moves each weight by more than its scale."""
MAX_SCORE_SCALE = 1e6
"""The largest ``q_score_scale`` of QSM (the official code's is 50)."""
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_INT64_MAX = 2**63 - 1


def _is_float32(value: Any) -> bool:
    """
    A finite number that torch takes in an operation on float32 tensors: within float32's range, and an integer
    within int64's (torch converts a Python int to a C integer first).
    """
    if isinstance(value, (int, np.integer)) and abs(int(value)) > _INT64_MAX:
        return False
    return is_finite_number(value) and abs(value) <= _FLOAT32_MAX


def _is_train_freq(value: Any) -> bool:
    if isinstance(value, tuple):  # SB3 reads a list as a frequency
        if len(value) != 2:
            return False
        frequency, unit = value
        return is_int(frequency, 1) and (isinstance(unit, TrainFrequencyUnit) or unit in TRAIN_FREQ_UNITS)
    return is_int(value, 1)


class UnsupportedSpaceError(ValueError, AssertionError):
    """
    A space the algorithm cannot handle. A ``ValueError`` with a message that says what to do instead, and an
    ``AssertionError`` too: SB3's algorithms refuse an unsupported action space with an ``AssertionError``
    (``supported_action_spaces``), and code written against SB3 expects that.
    """


def check_spaces(name: str, observation_space: spaces.Space | None, action_space: spaces.Space | None) -> None:
    """
    Refuse the action spaces a diffusion actor-critic cannot handle, with what to do instead
    (:class:`UnsupportedSpaceError`). Observations are SB3's business: Box, Discrete, MultiBinary and images with
    ``MlpPolicy`` or ``CnnPolicy``, Dict observations with ``MultiInputPolicy`` (SB3 refuses the others).
    """
    if action_space is not None:
        if not isinstance(action_space, spaces.Box):
            raise UnsupportedSpaceError(
                f"{name} supports only continuous Box action spaces (its DDPM denoises real-valued actions), "
                f"but the environment has {action_space}. For discrete actions use an algorithm such as DQN or PPO."
            )
        if not is_bounded(action_space):
            raise UnsupportedSpaceError(
                f"{name} needs a Box action space with finite bounds (actions are sampled in [-1, 1] and rescaled), "
                f"got low={action_space.low}, high={action_space.high}. "
                "Wrap the environment with gymnasium.wrappers.RescaleAction or ClipAction."
            )


def exploration_noise_range(exploration_noise_std: Any, decay_steps: Any) -> tuple[float, float]:
    """
    The (initial, final) standard deviations of the acting noise: one number for a constant noise, or a pair annealed
    linearly from the first to the second over the first ``decay_steps`` environment steps. Refuses anything else.
    """

    if is_number(exploration_noise_std):
        stds = (float(exploration_noise_std), float(exploration_noise_std))
    elif isinstance(exploration_noise_std, (tuple, list)) and len(exploration_noise_std) == 2:
        stds = tuple(float(std) if is_number(std) else float("nan") for std in exploration_noise_std)  # type: ignore[assignment]
    else:
        stds = (float("nan"), float("nan"))
    if not all(0 <= std < float("inf") for std in stds):  # NaN fails too; an infinite noise makes every action NaN
        raise ValueError(
            "exploration_noise_std must be a finite number >= 0 (a constant noise) or a pair (initial, final) of them "
            f"(annealed over exploration_decay_steps environment steps), got {exploration_noise_std!r}."
        )
    if not is_count(decay_steps):
        raise ValueError(f"exploration_decay_steps must be an integer >= 0 (environment steps), got {decay_steps!r}.")
    return stds


def learner_parameters(algo_class: type) -> set[str] | None:
    """
    The keyword arguments a learner class takes, from the signatures of its constructors (following ``**kwargs`` up
    to the class that spells them out); None if every constructor takes ``**kwargs``.
    """
    names: set[str] = set()
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    for cls in algo_class.__mro__:
        if "__init__" not in vars(cls):
            continue
        parameters = list(inspect.signature(cls.__init__).parameters.values())[1:]  # without self
        names |= {parameter.name for parameter in parameters if parameter.kind in named}
        if not any(parameter.kind is inspect.Parameter.VAR_KEYWORD for parameter in parameters):
            return names
    return None


def check_net_arch(net_arch: Any) -> None:
    """Refuse a ``net_arch`` with a layer that is not a positive integer (a list, or a dict of lists as SB3 takes)."""
    if net_arch is None:
        return
    parts = list(net_arch.values()) if isinstance(net_arch, dict) else [net_arch]
    layers = [layer for part in parts if isinstance(part, (list, tuple)) for layer in part]
    if not all(isinstance(part, (list, tuple)) for part in parts) or not all(is_int(n, 1) for n in layers):
        raise ValueError(f"policy_kwargs net_arch {quote(net_arch)} must list layer widths, integers >= 1 (e.g. [64, 64]).")


def check_device(device: Any) -> None:
    """Refuse a device torch does not know, before a learner is built on it (torch's own error is a traceback)."""
    if isinstance(device, th.device) or device == "auto":
        return
    try:
        th.device(device)
    except (RuntimeError, TypeError) as error:  # torch's TypeError lists its signatures, one a line
        raise ValueError(
            f"device {quote(device)} is not a torch device: give 'auto', 'cpu', 'cuda' or 'cuda:<index>' "
            f"({quote(one_line(error))})."
        ) from error


def check_learner_kwargs(algo_class: type, kwargs: dict[str, Any]) -> None:
    """
    Refuse keyword arguments of ``algo_class`` that its constructor does not take (naming the closest one it does),
    the SB3 off-policy arguments no learner can train with (:func:`check_off_policy_arguments`), layer widths below 1
    and an unknown device, before anything is built. The arguments the caller sets itself (policy, env, seed) are
    not among them.
    """
    allowed = learner_parameters(algo_class)
    if allowed is not None:
        allowed -= {"policy", "env", "seed", "_init_setup_model"}
        for key in kwargs:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
                hint = f"did you mean {close[0]!r}?" if close else f"it takes {', '.join(sorted(allowed))}."
                raise ValueError(f"{quote(key)} is not a hyperparameter of {algo_class.__name__}: {hint}")
    check_off_policy_arguments(**{str(key): value for key, value in kwargs.items()})
    policy_kwargs = kwargs.get("policy_kwargs") or {}
    if not isinstance(policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a dict of the policy's arguments, got {quote(policy_kwargs)}.")
    check_net_arch(policy_kwargs.get("net_arch"))
    if "device" in kwargs:
        check_device(kwargs["device"])


def check_trains(kwargs: dict[str, Any], timesteps: int | None = None) -> None:
    """
    Refuse the learner's arguments of a best response that would never take a gradient step: ``gradient_steps`` 0,
    or (given its budget of ``timesteps`` environment steps) a ``train_freq`` in steps beyond the budget.
    """
    if kwargs.get("gradient_steps") == 0:
        raise ValueError("gradient_steps 0 never trains the best response: give an integer >= 1, or -1.")
    train_freq = kwargs.get("train_freq", 1)
    frequency, unit = train_freq if isinstance(train_freq, tuple) else (train_freq, "step")
    if timesteps is not None and getattr(unit, "value", unit) == "step" and is_int(frequency) and frequency > timesteps:
        raise ValueError(
            f"train_freq {frequency} steps is more than the best response's {timesteps} steps: it would never train; "
            f"give a train_freq of at most {timesteps} steps."
        )
