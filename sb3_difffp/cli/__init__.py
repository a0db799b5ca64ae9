"""The ``sb3-difffp`` command.

- ``sb3-difffp fp [CONFIG]`` runs (or resumes) a fictitious-play experiment from a YAML config into a results
  folder; with no config, a small DiffusionQL experiment on hide-and-seek that takes a few minutes on 2 CPU cores.
- ``sb3-difffp sweep CONFIG`` runs seeds x algorithms x games of a config as Ray tasks, into the same folders.
- ``sb3-difffp tournament RUN RUN... [--env-kwargs track:oval]`` plays the runs' average policies against each other
  in both roles, on their own game or a variant of it.
- ``sb3-difffp exploitability RUN... [--learner sac]`` scores saved average profiles with one learner, the same for
  every run.
- ``sb3-difffp plot RUN...`` draws exploitability and normalised returns per iteration.
- ``sb3-difffp train`` trains one algorithm on one Gymnasium environment, with its progress, and prints its evaluation
  return.
"""

import argparse
import json
import sys
from collections.abc import Sequence
from typing import NoReturn

from sb3_difffp.cli import exploitability, fp, plot, tournament, train
from sb3_difffp.store.run_directory import RunFolderInUseError


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser whose errors are one line on stderr (the error and where the help is), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The command's parser: each verb's module adds its subcommand, in the order the help lists them."""
    parser = OneLineParser(prog="sb3-difffp", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", parser_class=OneLineParser)
    for verbs in (train, fp, tournament, exploitability, plot):
        verbs.add_parser(commands)
    return parser


def error_line(error: BaseException) -> str:
    """
    An error a user can fix, in one line: the message of our checks (ConfigError, ManifestError, ... all name the file
    and the key), an OSError with the file it concerns, invalid JSON with where it is invalid.
    """
    if isinstance(error, OSError) and error.filename is not None:
        files = f"{error.filename}" + (f" -> {error.filename2}" if error.filename2 is not None else "")
        return f"{error.strerror or error}: {files}"
    if isinstance(error, json.JSONDecodeError):
        return f"a file is not valid JSON ({error}); run with --debug to see which"
    return " ".join(str(error).split()) or type(error).__name__


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, its full traceback, not one line (give it first: sb3-difffp --debug fp ...)",
    )
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    verbs = next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction))
    for name in ("timesteps", "threads", "games", "eval_episodes"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            verbs.choices[args.command].error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    try:
        return args.handler(args)
    # Bad input (ValueError: ConfigError, ManifestError, CheckpointIntegrityError, invalid JSON ...), files that
    # cannot be read or written, an optional dependency missing, a run folder another process writes: one line, exit
    # status 2; --debug re-raises.
    except (ValueError, OSError, ImportError, RunFolderInUseError) as error:
        if args.debug:
            raise
        print(f"sb3-difffp {args.command}: {error_line(error)}", file=sys.stderr)
        return 2
