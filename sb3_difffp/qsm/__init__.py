from sb3_difffp.qsm.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, QSMPolicy
from sb3_difffp.qsm.qsm import QSM

__all__ = ["QSM", "CnnPolicy", "MlpPolicy", "MultiInputPolicy", "QSMPolicy"]
