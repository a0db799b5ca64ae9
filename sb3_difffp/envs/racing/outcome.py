"""
Who wins a race of :class:`~sb3_difffp.envs.racing.env.RacingEnv`: the car to blame for a crash
(:func:`blamed_for_crash`), the car behind in the race (:func:`behind`), and each car's outcome (:func:`race_outcomes`).
"""

from typing import Any

from sb3_difffp.envs.racing.config import AGENTS, DRAW_TOLERANCE


def blamed_for_crash(cars: dict[str, Any], arclengths: dict[str, float]) -> set[str]:
    """
    Nobody without a crash; else the car behind in the race, laps counted, or both when level within the
    tolerance: on the same lap, the car behind along the track.

    :param cars: highway-env's vehicle of each car
    :param arclengths: each car's arclength across laps [m]
    """
    if not any(car.crashed for car in cars.values()):
        return set()
    # Laps count, as at the time limit. Blaming the car behind on the track instead let a car that crawls win
    # by being run into when the other car laps it: its slow-driving penalty cost less than the crash penalty
    # it earned the other car. A lapped car is to yield, as under blue flags.
    return behind(arclengths["defender"] - arclengths["attacker"])


def race_outcomes(losers: set[str]) -> dict[str, str]:
    """Each car's ``"win"``, ``"loss"`` or ``"draw"``: a single loser loses to the other car, otherwise a draw."""
    if len(losers) == 1:
        return {agent: "loss" if agent in losers else "win" for agent in AGENTS}
    return dict.fromkeys(AGENTS, "draw")


def behind(defender_ahead: float) -> set[str]:
    """The car behind, given how far the defender is ahead of the attacker [m]; both when level within the tolerance."""
    if defender_ahead > DRAW_TOLERANCE:
        return {"attacker"}
    if defender_ahead < -DRAW_TOLERANCE:
        return {"defender"}
    return set(AGENTS)
