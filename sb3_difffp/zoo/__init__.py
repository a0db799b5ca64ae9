"""
rl-zoo3 integration: DiffusionQL and QSM as rl-zoo3 algorithms, with hyperparameter files and optuna samplers.

``python -m sb3_difffp.zoo train --algo diffusion_ql --env Pendulum-v1 [any rl-zoo3 train flag]`` runs rl-zoo3's
own train script, and ``python -m sb3_difffp.zoo enjoy ...`` its enjoy script, after :func:`register` has added:

- ``"diffusion_ql"`` and ``"qsm"`` to ``rl_zoo3.ALGOS``;
- their optuna samplers (``-optimize``) to ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER``, and the conversion of
  a stored trial's parameters (``--storage ... --trial-id``) to ``HYPERPARAMS_CONVERTER``;
- the single-agent views of the two-player games (``sb3_difffp/Saddle-v0``, ...) to Gymnasium's registry
  (:mod:`sb3_difffp.registration`).

Without ``--conf-file`` the hyperparameters come from this package's ``zoo_configs/<algo>.yml``
(:func:`config_path`); for SAC and TD3 only on the ids listed there, other ids keep rl-zoo3's own tuned files.

rl-zoo3 evaluates as Python the strings of a hyperparameter file's ``policy_kwargs``, ``replay_buffer_class``,
``replay_buffer_kwargs``, ``monitor_kwargs`` and ``normalize``; ``train`` reads them as data (:func:`read_as_data`), as
a fictitious-play config's ``policy_kwargs`` are, except in the files rl-zoo3 itself ships, which are part of its code.

rl-zoo3 is an optional dependency: ``pip install 'sb3-difffp[zoo]'``. Neither ``import sb3_difffp`` nor this module
imports it: :func:`config_path` and :func:`default_config` work without it, the rest imports it when first used.
"""

import functools
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from sb3_difffp.algorithms import ALGORITHMS, HYPERPARAMS_DIR, OUR_ALGORITHMS, hyperparams_path
from sb3_difffp.registration import register_envs

if TYPE_CHECKING:
    import optuna

CONFIG_DIR = HYPERPARAMS_DIR
"""The hyperparameter files (:data:`sb3_difffp.algorithms.HYPERPARAMS_DIR`)."""

ZOO_ALGOS = {name: ALGORITHMS[name] for name in OUR_ALGORITHMS}
"""The algorithms this package adds to rl-zoo3, by rl-zoo3 name."""

CONFIG_ALGOS = tuple(ALGORITHMS)
"""The algorithms with a hyperparameter file in :data:`CONFIG_DIR`."""

config_path = hyperparams_path


def default_config(algo: str, env_id: str) -> str | None:
    """
    The hyperparameter file rl-zoo3 reads for ``algo`` on ``env_id`` when no ``--conf-file`` is given.

    Our own algorithms always read ours (rl-zoo3 has none for them). SAC and TD3 read ours for the ids it lists
    (Pendulum-v1 as in the benchmarks, the game ids), and rl-zoo3's own file otherwise: its ``default`` entry
    would hide rl-zoo3's tuned entries (HalfCheetah, ...) that a zoo user expects.

    :param algo: the rl-zoo3 algorithm name
    :param env_id: the Gymnasium id
    :return: a path, or None for rl-zoo3's own file
    """
    if algo in ZOO_ALGOS:
        return str(config_path(algo))
    if algo in CONFIG_ALGOS:
        path = config_path(algo)
        if env_id in yaml.safe_load(path.read_text()):
            return str(path)
    return None


# The keys whose strings rl-zoo3 evaluates as Python expressions of dicts, read as data here instead.
DATA_KEYS = ("policy_kwargs", "replay_buffer_kwargs", "monitor_kwargs", "normalize")
# The replay buffers a ``replay_buffer_class`` string may name (rl-zoo3's files name HerReplayBuffer).
REPLAY_BUFFER_CLASSES = ("ReplayBuffer", "DictReplayBuffer", "HerReplayBuffer")


def read_as_data(hyperparams: dict[str, Any], where: str) -> dict[str, Any]:
    """
    ``hyperparams`` with the strings rl-zoo3 would evaluate read as data: those of :data:`DATA_KEYS` by
    :func:`~sb3_difffp.experiments.hyperparams.parse_policy_kwargs` (literals, ``dict(...)``, torch activations and
    optimizers; never evaluated), a ``replay_buffer_class`` by its name among :data:`REPLAY_BUFFER_CLASSES`. Other
    values are kept as they are.

    :param hyperparams: one entry of a hyperparameter file, as rl-zoo3 has read it (with ``-params`` and a stored
        trial's parameters merged in)
    :param where: the file and entry, for the error message
    :return: a new dict
    :raises ConfigError: naming ``where``, the key and what is allowed, for a string that is not such data
    """
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

    from sb3_difffp.experiments.hyperparams import ConfigError, parse_policy_kwargs

    buffers = {"ReplayBuffer": ReplayBuffer, "DictReplayBuffer": DictReplayBuffer, "HerReplayBuffer": HerReplayBuffer}

    data = dict(hyperparams)
    for key in DATA_KEYS:
        text = data.get(key)
        if not isinstance(text, str):
            continue
        try:
            data[key] = parse_policy_kwargs(text, where)
        except ConfigError as error:
            if key == "policy_kwargs":
                raise
            # parse_policy_kwargs names the key policy_kwargs; the same rules hold for the others.
            raise ConfigError(str(error).replace(f"{where}: policy_kwargs ", f"{where}: {key} ", 1)) from error
    name = data.get("replay_buffer_class")
    if isinstance(name, str):
        if name not in REPLAY_BUFFER_CLASSES:
            raise ConfigError(
                f"{where}: replay_buffer_class {name!r} is not allowed; it may name {', '.join(REPLAY_BUFFER_CLASSES)}."
            )
        data["replay_buffer_class"] = buffers[name]
    return data


def shipped_with_rl_zoo3(config: str) -> bool:
    """Whether the hyperparameter file ``config`` is one of rl-zoo3's own (inside the installed rl_zoo3 package)."""
    import rl_zoo3

    return Path(config).resolve().is_relative_to(Path(rl_zoo3.__file__).resolve().parent)


def _require_rl_zoo3() -> None:
    """Import the parts of rl-zoo3 used here, or say which extra brings it."""
    try:
        import rl_zoo3.exp_manager
        import rl_zoo3.hyperparams_opt
        import rl_zoo3.train
        import rl_zoo3.utils  # noqa: F401
    except ImportError as error:
        raise ImportError(
            f"sb3_difffp.zoo needs rl-zoo3, the 'zoo' extra: pip install 'sb3-difffp[zoo]' (importing it failed: {error})."
        ) from error


@functools.cache
def _zoo_experiment_manager() -> type:
    _require_rl_zoo3()
    from rl_zoo3.exp_manager import ExperimentManager

    class ZooExperimentManager(ExperimentManager):
        """rl-zoo3's ExperimentManager, whose hyperparameter file defaults to :func:`default_config`."""

        def __init__(self, args: Any, algo: str, env_id: str, *positional: Any, config: str | None = None, **kwargs: Any):
            super().__init__(args, algo, env_id, *positional, config=config or default_config(algo, env_id), **kwargs)

        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
            # Before rl-zoo3 evaluates the strings (and before it creates the log folder): read them as data.
            if not shipped_with_rl_zoo3(self.config):
                hyperparams = read_as_data(hyperparams, f"{self.config} ({self.env_name.gym_id})")
            return super()._preprocess_hyperparams(hyperparams)

    ZooExperimentManager.__module__, ZooExperimentManager.__qualname__ = __name__, "ZooExperimentManager"
    return ZooExperimentManager


def __getattr__(name: str) -> Any:
    # ZooExperimentManager subclasses rl-zoo3's class: it is built on first access, so that importing this module
    # (for config_path) does not import rl-zoo3.
    if name == "ZooExperimentManager":
        return _zoo_experiment_manager()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _sample_off_policy_params(trial: "optuna.Trial") -> dict[str, Any]:
    """The off-policy parameters, named and ranged as rl-zoo3's SAC sampler does, plus the buffer size."""
    one_minus_gamma = trial.suggest_float("one_minus_gamma", 0.0001, 0.03, log=True)
    # From 2**5 = 32 to 2**10 = 1024 (rl-zoo3's SAC sampler: 4 to 2048): each row of the denoiser's loss draws one
    # noise level, so a batch of 4 leaves most of the chain's levels out of every update.
    batch_size_pow = trial.suggest_int("batch_size_pow", 5, 10)
    learning_rate = trial.suggest_float("learning_rate", 1e-5, 0.002, log=True)
    buffer_size = trial.suggest_categorical("buffer_size", [10_000, 100_000, 1_000_000])
    train_freq = trial.suggest_int("train_freq", 1, 10)
    # Polyak coefficient of the critic targets and of the EMA target actor
    tau = trial.suggest_float("tau", 0.001, 0.08, log=True)
    net_arch = trial.suggest_categorical("net_arch", ["small", "medium", "big"])
    # As rl-zoo3 does: the values passed to the model, next to the sampled ones they derive from.
    trial.set_user_attr("gamma", 1 - one_minus_gamma)
    trial.set_user_attr("batch_size", 2**batch_size_pow)
    return {
        "one_minus_gamma": one_minus_gamma,
        "learning_rate": learning_rate,
        "batch_size_pow": batch_size_pow,
        "buffer_size": buffer_size,
        "train_freq": train_freq,
        "tau": tau,
        "net_arch": net_arch,
    }


def sample_diffusion_ql_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for DiffusionQL hyperparameters: the off-policy ones, the chain length and the action refinement.

    :param trial: an optuna trial
    :param n_actions: the action dimension (unused: the chain samples, no action noise)
    :param n_envs: the number of environments (unused)
    :param additional_args: rl-zoo3's extra arguments (HER settings; unused, the replay buffer is our own)
    :return: keyword arguments of DiffusionQL, with ``policy_kwargs`` as a dict
    """
    sampled = _sample_off_policy_params(trial)
    sampled["n_diffusion_steps"] = trial.suggest_int("n_diffusion_steps", 2, 20, log=True)
    sampled["action_lr"] = trial.suggest_float("action_lr", 0.003, 0.3, log=True)
    # Each refinement step is one more critic forward and backward pass per update (default K = 2, DIPO's 20).
    sampled["action_gradient_steps"] = trial.suggest_int("action_gradient_steps", 1, 10)
    from rl_zoo3.hyperparams_opt import convert_offpolicy_params

    return convert_offpolicy_params(sampled)


def sample_qsm_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for QSM hyperparameters: the off-policy ones, the chain length and the score scale M_q.

    :param trial: an optuna trial
    :param n_actions: the action dimension (unused: QSM adds its own exploration noise)
    :param n_envs: the number of environments (unused)
    :param additional_args: rl-zoo3's extra arguments (HER settings; unused, the replay buffer is our own)
    :return: keyword arguments of QSM, with ``policy_kwargs`` as a dict
    """
    sampled = _sample_off_policy_params(trial)
    sampled["n_diffusion_steps"] = trial.suggest_int("n_diffusion_steps", 2, 20, log=True)
    sampled["q_score_scale"] = trial.suggest_float("q_score_scale", 1.0, 200.0, log=True)
    from rl_zoo3.hyperparams_opt import convert_offpolicy_params

    return convert_offpolicy_params(sampled)


SAMPLERS = {"diffusion_ql": sample_diffusion_ql_params, "qsm": sample_qsm_params}


def register() -> None:
    """
    Add DiffusionQL and QSM, their samplers and the game ids to rl-zoo3 and Gymnasium; calling it again changes
    nothing.

    rl-zoo3's scripts build ``--algo``'s choices from ``ALGOS`` when they parse their arguments, so this must run
    before them: rl-zoo3's ``--gym-packages`` is imported too late for that, hence ``python -m sb3_difffp.zoo``.
    """
    _require_rl_zoo3()
    from rl_zoo3 import hyperparams_opt
    from rl_zoo3.utils import ALGOS

    # In place: rl-zoo3's modules each hold these very dicts (``from rl_zoo3.utils import ALGOS``).
    ALGOS.update(ZOO_ALGOS)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    # The samplers' parameter names are rl-zoo3's off-policy ones; the extra knobs pass through unchanged.
    hyperparams_opt.HYPERPARAMS_CONVERTER.update(dict.fromkeys(ZOO_ALGOS, hyperparams_opt.convert_offpolicy_params))
    register_envs()


def train(argv: Sequence[str]) -> None:
    """
    rl-zoo3's train script on ``argv`` (its own flags), with :func:`register` done and our configs the default.

    :param argv: the arguments after ``train``, e.g. ``["--algo", "qsm", "--env", "Pendulum-v1", "-n", "1000"]``
    """
    register()
    import rl_zoo3.train

    # train() parses sys.argv and builds rl_zoo3.train.ExperimentManager: both are swapped for the call only.
    saved = sys.argv, rl_zoo3.train.ExperimentManager
    sys.argv = ["python -m sb3_difffp.zoo train", *argv]
    rl_zoo3.train.ExperimentManager = _zoo_experiment_manager()
    try:
        rl_zoo3.train.train()
    finally:
        sys.argv, rl_zoo3.train.ExperimentManager = saved


def enjoy(argv: Sequence[str]) -> None:
    """
    rl-zoo3's enjoy script on ``argv`` (its own flags), with :func:`register` done.

    :param argv: the arguments after ``enjoy``, e.g. ``["--algo", "diffusion_ql", "--env", "Pendulum-v1", "-f", "logs"]``
    """
    _require_rl_zoo3()
    try:
        from rl_zoo3.enjoy import enjoy as rl_zoo3_enjoy
    except ModuleNotFoundError as error:
        # rl-zoo3's enjoy imports its Hugging Face download code, which needs requests without declaring it.
        raise ImportError(
            f"rl-zoo3's enjoy script needs {error.name!r}, which rl-zoo3 does not install: pip install {error.name}."
        ) from error
    register()
    saved = sys.argv
    sys.argv = ["python -m sb3_difffp.zoo enjoy", *argv]
    try:
        rl_zoo3_enjoy()
    finally:
        sys.argv = saved


__all__ = [
    "CONFIG_ALGOS",
    "CONFIG_DIR",
    "ZOO_ALGOS",
    "ZooExperimentManager",
    "config_path",
    "default_config",
    "enjoy",
    "read_as_data",
    "register",
    "sample_diffusion_ql_params",
    "sample_qsm_params",
    "train",
]
