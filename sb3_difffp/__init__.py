"""sb3-difffp: fictitious play in continuous two-player games with diffusion best responses, on Stable-Baselines3."""

from importlib.metadata import PackageNotFoundError, version

# The learner table: importing it registers the classes a run folder may name (sb3_difffp.store.policy_files).
from sb3_difffp.algorithms import ALGORITHMS
from sb3_difffp.diffusion.buffers import DiffusionNStepReplayBuffer, DiffusionReplayBuffer
from sb3_difffp.diffusion_ql import DiffusionQL
from sb3_difffp.fictitious_play import CheckpointPool, FictitiousPlay, FPOpponentVecEnv, FPOpponentWrapper, MixturePolicy
from sb3_difffp.qsm import QSM

try:
    __version__ = version("sb3-difffp")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

__all__ = [
    "ALGORITHMS",
    "QSM",
    "CheckpointPool",
    "DiffusionNStepReplayBuffer",
    "DiffusionQL",
    "DiffusionReplayBuffer",
    "FPOpponentVecEnv",
    "FPOpponentWrapper",
    "FictitiousPlay",
    "MixturePolicy",
    "__version__",
]
