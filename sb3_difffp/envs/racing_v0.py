"""Two-car racing, PettingZoo's way: ``from sb3_difffp.envs import racing_v0; racing_v0.parallel_env(track="oval")``."""

from sb3_difffp.envs.racing import RacingEnv, parallel_env

__all__ = ["RacingEnv", "parallel_env"]
