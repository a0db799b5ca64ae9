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

Ctrl-C (SIGINT) and SIGTERM stop a verb with one line on stderr that says how to resume it (the same command), exit
status 130 and 143.
"""

import argparse
import contextlib
import difflib
import json
import re
import shlex
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence
from types import FrameType
from typing import NoReturn

from sb3_difffp.cli import exploitability, fp, plot, tournament, train
from sb3_difffp.store.run_directory import RunFolderInUseError


def plain_text(text: str) -> str:
    """
    reST as a terminal shows it: a literal in double backquotes becomes its text, and a cross-reference (a role such
    as ``:class:``) the name it shows, so that help taken from a docstring reads as prose.
    """
    text = re.sub(r":[\w:]+:`~?(?:[^`<]*<)?([^`>]+)>?`", lambda found: found[1].rsplit(".", 1)[-1], text)
    return re.sub(r"``(.+?)``", r"\1", text, flags=re.DOTALL)


def suggestion(given: str, allowed: Sequence[str], quoted: bool = False) -> str:
    """
    ``"; did you mean --timesteps?"`` for the allowed word closest to ``given`` (in quotes, for a choice), or nothing
    if none is close.
    """
    close = difflib.get_close_matches(given, allowed, n=1, cutoff=0.6)
    return f"; did you mean {repr(close[0]) if quoted else close[0]}?" if close else ""


class OneLineParser(argparse.ArgumentParser):
    """
    argparse's parser whose errors are one line on stderr (the error and where the help is), exit status 2, with the
    closest choice to a mistyped one.
    """

    def error(self, message: str) -> NoReturn:
        # A range refused by an option's type (cli.arguments.bounded_int) reads "--threads must be >= 1 ...", not
        # argparse's "argument --threads: must be >= 1 ...".
        message = re.sub(r"^argument (\S+): (must be )", r"\1 \2", message)
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if choice:
            message += suggestion(choice[1], re.findall(r"'([^']*)'", choice[2]), quoted=True)
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")

    def refuse_unknown(self, extras: list[str], before: Sequence[str] = ()) -> NoReturn:
        """
        Refuse what this parser (a verb's) did not recognise, naming the closest option of its own: a mistyped flag
        is the verb's, not the top-level command's (argparse blames the latter, and suggests nothing).

        :param before: options that belong before the verb (``--debug``)
        """
        unknown = extras[0]
        flag = unknown.split("=", 1)[0]
        if flag in before:
            self.error(f"{flag} goes before the command: sb3-difffp {flag} {self.prog.split()[-1]} ...")
        options = [option for action in self._actions for option in action.option_strings]
        what = "argument" if flag.startswith("-") else "extra argument"
        self.error(f"unrecognized {what} {unknown}{suggestion(flag, options) if flag.startswith('-') else ''}")


class Terminated(KeyboardInterrupt):
    """
    SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt: a run unwinds the same way (its locks
    released, its temporary files removed by the writes they belong to), and whatever handles Ctrl-C handles it.
    """


# Verbs that, stopped and started again with the same command, go on where they stopped (their folders keep every
# finished step); the others start over.
RESUMING_VERBS = ("fp", "sweep", "exploitability")
# The exit statuses of a process stopped by a signal, as a shell reports them: 128 + the signal's number.
EXIT_STATUS = {"SIGINT": 128 + signal.SIGINT, "SIGTERM": 128 + signal.SIGTERM}


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """
    Within the block, SIGTERM raises :class:`Terminated` in the main thread (and writes nothing); the previous handler
    is put back on exit. Off the main thread, where Python cannot install handlers, it changes nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def stopped_line(command: str, argv: Sequence[str], interrupt: KeyboardInterrupt) -> tuple[str, int]:
    """
    The line a verb stopped by a signal prints, and its exit status.

    :param command: the verb
    :param argv: the command's arguments, to be given again
    :param interrupt: the KeyboardInterrupt (SIGINT) or :class:`Terminated` (SIGTERM) that stopped it
    :return: the line (without the newline) and the exit status, 130 or 143
    """
    name = "SIGTERM" if isinstance(interrupt, Terminated) else "SIGINT"
    again = "resume it" if command in RESUMING_VERBS else "start it again"
    line = f"sb3-difffp {command}: stopped by {name}; to {again}, run the same command: {shlex.join(['sb3-difffp', *argv])}"
    return line, EXIT_STATUS[name]


def build_parser() -> argparse.ArgumentParser:
    """The command's parser: each verb's module adds its subcommand, in the order the help lists them."""
    parser = OneLineParser(
        prog="sb3-difffp", description=plain_text(__doc__ or ""), formatter_class=argparse.RawDescriptionHelpFormatter
    )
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
    argv = list(sys.argv[1:] if argv is None else argv)
    args, extras = parser.parse_known_args(argv)
    if extras:  # said by the verb they were given to, with the closest of its options
        verbs = next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction))
        verb = verbs.choices.get(args.command) if args.command is not None else None
        (verb if isinstance(verb, OneLineParser) else parser).refuse_unknown(extras, ("--debug",))
    if args.command is None:
        parser.print_help()
        return 2
    try:
        with sigterm_raises():
            return args.handler(args)
    # Ctrl-C or SIGTERM: the run has unwound (locks released, no write left half done); one line says how to go on.
    except KeyboardInterrupt as interrupt:
        if args.debug:
            traceback.print_exc()
        line, status = stopped_line(args.command, argv, interrupt)
        print(line, file=sys.stderr)
        return status
    # Bad input (ValueError: ConfigError, ManifestError, CheckpointIntegrityError, invalid JSON ...), files that
    # cannot be read or written, an optional dependency missing, a run folder another process writes: one line, exit
    # status 2; --debug re-raises.
    except (ValueError, OSError, ImportError, RunFolderInUseError) as error:
        if args.debug:
            raise
        print(f"sb3-difffp {args.command}: {error_line(error)}", file=sys.stderr)
        return 2
