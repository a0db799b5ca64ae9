"""Environments: the two-peak bandit and the continuous one-shot zero-sum games."""

from sb3_difffp.envs.bandit import TwoPeakBandit
from sb3_difffp.envs.one_shot import OneShotZeroSumGame, hide_and_seek, saddle_game, sum_game_2d

__all__ = ["OneShotZeroSumGame", "TwoPeakBandit", "hide_and_seek", "saddle_game", "sum_game_2d"]
