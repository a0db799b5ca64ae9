"""Environments: the two-peak bandit (and, later, the two-player games)."""

from sb3_difffp.envs.bandit import TwoPeakBandit

__all__ = ["TwoPeakBandit"]
