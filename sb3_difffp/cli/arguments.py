"""Argument types and options that several verbs of ``sb3-difffp`` share."""

import argparse
from collections.abc import Callable
from typing import Any

from sb3_difffp.common.io import DamagedFileError, quote
from sb3_difffp.common.validation import MAX_ITERATIONS
from sb3_difffp.common.yaml_files import parse_yaml

# The ranges of the integer options: wide enough that no real use reaches them, narrow enough that a typo with many
# digits is refused at once, naming the option, rather than failing later inside numpy or torch.
MAX_THREADS = 1024
"""The most torch CPU threads (``--threads``)."""
MAX_SEED = 2**31 - 1
"""The largest seed (``--seed``, ``--seeds``): the offsets added to it per game or episode stay below 2**32, numpy's limit."""
MAX_TIMESTEPS = 10**9
"""The most training steps of one learner (``--timesteps``)."""
MAX_EPISODES = 10**6
"""The most evaluation episodes (``--eval-episodes``)."""
MAX_GAMES = 10**7
"""The most games per pairing and role (``--games``)."""
MAX_RESAMPLES = 10**6
"""The most bootstrap resamples (``--resamples``)."""
MAX_VERBOSE = 2
"""SB3's verbosity levels: 0 none, 1 info, 2 debug."""


def bounded_int(low: int, high: int) -> Callable[[str], int]:
    """
    An argparse ``type``: an integer from ``low`` to ``high``. argparse puts the option's name before the error, and
    the command's parser (``OneLineParser``) turns it into one line such as ``--threads must be >= 1 and <= 1024, got
    0``.

    :param low: the smallest value allowed
    :param high: the largest value allowed
    :return: the function argparse calls on the option's text
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:  # not an integer, or one of more digits than Python converts (4300)
            raise argparse.ArgumentTypeError(f"must be an integer >= {low} and <= {high}, got {quote(text)}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be >= {low} and <= {high}, got {quote(value)}")
        return value

    parse.__name__ = f"integer from {low} to {high}"
    return parse


THREADS = bounded_int(1, MAX_THREADS)
SEED = bounded_int(0, MAX_SEED)
TIMESTEPS = bounded_int(1, MAX_TIMESTEPS)
EPISODES = bounded_int(1, MAX_EPISODES)
GAMES = bounded_int(1, MAX_GAMES)
RESAMPLES = bounded_int(1, MAX_RESAMPLES)
VERBOSE = bounded_int(0, MAX_VERBOSE)
ITERATION = bounded_int(0, MAX_ITERATIONS)
"""An iteration of a run: 0 (the uniform initial members) to :data:`~sb3_difffp.common.validation.MAX_ITERATIONS`."""


def yaml_mapping(flag: str, check: Callable[[Any], Any]) -> Callable[[str], Any]:
    """
    An argparse ``type``: a YAML mapping (``'{episodes: 20, gradient_steps: 100}'``) or ``null``, read as safe YAML
    (bounded, no aliases, nothing in it run), then checked by ``check`` (a setting's own), whose refusal is the
    option's error.

    :param flag: the option, for messages
    """
    import yaml

    def parse(text: str) -> Any:
        try:
            value = parse_yaml(text, f"the value of {flag}")
        except DamagedFileError as error:
            raise argparse.ArgumentTypeError(str(error)) from error
        except yaml.YAMLError as error:
            raise argparse.ArgumentTypeError(f"must be YAML such as '{{key: value}}', got {quote(text)}") from error
        if value is not None and not isinstance(value, dict):
            raise argparse.ArgumentTypeError(f"must be a YAML mapping such as '{{key: value}}', or null, got {quote(text)}")
        try:
            return check(value)
        except ValueError as error:  # SettingError: what is wrong, and what is allowed (the option names the setting)
            raise argparse.ArgumentTypeError(getattr(error, "reason", str(error))) from error

    parse.__name__ = "YAML mapping"
    return parse


def _key_value(text: str) -> tuple[str, Any]:
    """``key:value`` as rl-zoo3 writes env kwargs, the value read as YAML (``oval``, ``400``, ``0.2``, ``true``)."""
    import yaml

    key, colon, value = text.partition(":")
    if not colon or not key:
        raise argparse.ArgumentTypeError(f"expected KEY:VALUE (e.g. track:oval), got {quote(text)}")
    try:
        return key, parse_yaml(value, f"the value of {key!r}")
    except DamagedFileError as error:
        raise argparse.ArgumentTypeError(str(error)) from error
    except yaml.YAMLError as error:
        raise argparse.ArgumentTypeError(f"the value of {key!r} is not valid YAML: {quote(value)}") from error


class _MergeKeyValues(argparse.Action):
    """Collects ``KEY:VALUE`` items into one dict."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None
    ) -> None:
        setattr(namespace, self.dest, {**(getattr(namespace, self.dest) or {}), **dict(values)})


def _add_key_values(parser: argparse.ArgumentParser, flag: str, help: str) -> None:
    """An option of ``KEY:VALUE`` items, merged into one dict (None when not given)."""
    parser.add_argument(
        flag,
        type=_key_value,
        nargs="+",
        action=_MergeKeyValues,
        default=None,
        metavar="KEY:VALUE",
        help=help + " (YAML values)",
    )


def _add_trust_code(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trust-code",
        action="store_true",
        help="import a learner 'module:Class' or a game 'module:factory' that no package registered (runs that "
        "module's code: only for configs and runs you trust)",
    )
