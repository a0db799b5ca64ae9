"""Argument types and options that several verbs of ``sb3-difffp`` share."""

import argparse
from typing import Any

from sb3_difffp.common.io import DamagedFileError, parse_yaml, quote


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
        help="import a learner 'module:Class' or a game 'module:factory' outside the installed packages (runs that "
        "module's code: only for configs and runs you trust)",
    )
