"""
The checks of a distilled average's fit (``distill_kwargs`` of :class:`~sb3_difffp.fictitious_play.FictitiousPlay`):
its keys and bounds alone, and with each player's policy built once on its spaces, before anything is written.
"""

import difflib
from typing import Any

from gymnasium import spaces

from sb3_difffp.common.argument_checks import MAX_LEARNING_RATE
from sb3_difffp.common.io import quote
from sb3_difffp.common.validation import (
    BUILD_ERRORS,
    MAX_BATCH_SIZE,
    MAX_EPISODES,
    MAX_TIMESTEPS,
    SettingError,
    is_int,
    is_number,
)
from sb3_difffp.fictitious_play.distillation import DISTILL_DEFAULTS, DISTILLED_POLICIES, new_policy, policy_kwargs
from sb3_difffp.store.policy_files import encode_value


def check_distill_kwargs(distill_kwargs: Any) -> dict[str, Any]:
    """
    Refuse bad ``distill_kwargs`` (an unknown key named with the closest one, a value of the wrong kind or past its
    bound), without building anything.

    :raises SettingError: naming ``distill_kwargs`` and what in it is wrong

    :return: ``distill_kwargs`` with every default filled in (the fingerprint's form)
    """
    given = {} if distill_kwargs is None else distill_kwargs
    if not isinstance(given, dict):
        raise SettingError("distill_kwargs", f"must be a dict (keys {', '.join(DISTILL_DEFAULTS)}), got {quote(given)}.")
    for key in given:
        if key not in DISTILL_DEFAULTS:
            close = difflib.get_close_matches(str(key), list(DISTILL_DEFAULTS), n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"the keys are {', '.join(DISTILL_DEFAULTS)}."
            raise SettingError("distill_kwargs", f"key {quote(key)} is unknown: {hint}")
    settings = {**DISTILL_DEFAULTS, **given}
    if not isinstance(settings["policy"], str) or settings["policy"] not in DISTILLED_POLICIES:
        choices = ", ".join(map(repr, DISTILLED_POLICIES))
        raise SettingError("distill_kwargs", f"policy is {quote(settings['policy'])}: choose one of {choices}.")
    # Bounded as the run's own budgets are: past them a fit runs for years, or its batch or steps overflow.
    for key, limit in (("episodes", MAX_EPISODES), ("gradient_steps", MAX_TIMESTEPS), ("batch_size", MAX_BATCH_SIZE)):
        if not is_int(settings[key], 1) or settings[key] > limit:
            raise SettingError("distill_kwargs", f"{key} must be an integer >= 1 and <= {limit}, got {quote(settings[key])}.")
        settings[key] = int(settings[key])
    rate = settings["learning_rate"]
    if not (is_number(rate) and 0 < rate <= MAX_LEARNING_RATE):
        raise SettingError(
            "distill_kwargs", f"learning_rate must be a number > 0 and <= {MAX_LEARNING_RATE}, got {quote(rate)}."
        )
    tau = settings["tau"]
    if not (is_number(tau) and 0 < tau <= 1):
        raise SettingError("distill_kwargs", f"tau must be a number in (0, 1] (1: the last step's weights), got {quote(tau)}.")
    settings["tau"] = float(tau)
    if not isinstance(settings["policy_kwargs"], dict):
        raise SettingError("distill_kwargs", f"policy_kwargs must be a dict, got {quote(settings['policy_kwargs'])}.")
    settings["learning_rate"] = float(rate)
    settings["policy_kwargs"] = dict(settings["policy_kwargs"])
    return settings


def check_distillation(
    average: str,
    distill_kwargs: Any,
    observation_spaces: dict[str, spaces.Space],
    action_spaces: dict[str, spaces.Space],
) -> dict[str, Any] | None:
    """
    The fit of a distilled average (:func:`check_distill_kwargs`), with each player's policy built once on its
    spaces, so that a bad ``policy_kwargs`` fails now, before anything is written.

    :return: ``distill_kwargs`` with every default filled in, None for ``average="mixture"``
    """
    if average == "mixture":
        return None
    settings = check_distill_kwargs(distill_kwargs)
    encode_value(policy_kwargs(settings), "distill_kwargs policy_kwargs")  # a policy file must be able to hold them
    for agent, space in observation_spaces.items():
        try:
            new_policy(settings, space, action_spaces[agent], seed=0)
        except BUILD_ERRORS as error:
            reason = " ".join(str(error).split()) or type(error).__name__
            kind = settings["policy"]
            raise ValueError(
                f"distill_kwargs policy_kwargs are refused by the {kind} policy of {agent!r}: {reason}."
            ) from None
    return settings
