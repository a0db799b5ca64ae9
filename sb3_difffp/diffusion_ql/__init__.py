from sb3_difffp.diffusion_ql.diffusion_ql import DiffusionQL
from sb3_difffp.diffusion_ql.policies import DiffusionQLPolicy, MlpPolicy

__all__ = ["DiffusionQL", "DiffusionQLPolicy", "MlpPolicy"]
