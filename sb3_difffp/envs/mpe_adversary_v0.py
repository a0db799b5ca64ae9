"""MPE-adversary, PettingZoo's way: ``from sb3_difffp.envs import mpe_adversary_v0; mpe_adversary_v0.parallel_env()``."""

from sb3_difffp.envs.mpe_adversary import MPEAdversaryEnv, parallel_env

__all__ = ["MPEAdversaryEnv", "parallel_env"]
