from sb3_difffp.qsm.policies import MlpPolicy, QSMPolicy
from sb3_difffp.qsm.qsm import QSM

__all__ = ["QSM", "MlpPolicy", "QSMPolicy"]
