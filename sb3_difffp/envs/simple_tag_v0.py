"""MPE simple_tag, PettingZoo's way: ``from sb3_difffp.envs import simple_tag_v0; simple_tag_v0.parallel_env()``."""

from sb3_difffp.envs.simple_tag import SimpleTagEnv, parallel_env

__all__ = ["SimpleTagEnv", "parallel_env"]
