"""``main``: parse the command line, run the command, turn errors into exit statuses."""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Sequence
from typing import TextIO

from twip.cli.bench import command_bench
from twip.cli.compare_plants import command_compare
from twip.cli.import_robot import command_import
from twip.cli.listing import command_list
from twip.cli.parser import build_parsers
from twip.cli.plot import command_plot
from twip.cli.run import command_run
from twip.cli.tune import command_tune
from twip.exceptions import TwipError

#: Exit status when the reader of the output went away (128 + SIGPIPE, as a shell reports).
EXIT_BROKEN_PIPE: int = 141



def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: TextIO | None = None, line: str | None = None) -> None:
    """Print a warning as one ``twip: warning: ...`` line on stderr (no source line)."""
    (file or sys.stderr).write(f"twip: warning: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``twip`` with ``argv`` (``sys.argv[1:]`` if None) and return the exit status.

    A reader that goes away (``twip list | head``) ends the command quietly with
    `EXIT_BROKEN_PIPE`; ``twip`` alone prints the help.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            status = _main(argv)
        # a buffered stdout (a pipe) is written here, not at exit, so that a reader that
        # went away raises its BrokenPipeError here, where it is handled
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        # Python flushes stdout again at exit: point it at /dev/null so that no second
        # BrokenPipeError is printed (the recipe of the Python docs, signal module)
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE


def _main(argv: list[str]) -> int:
    parser, commands = build_parsers()
    if not argv:
        parser.print_help(sys.stdout)
        return 0
    try:
        args = parser.parse_args(argv)
        if args.command == "list":
            return command_list(sys.stdout)
        try:
            if args.command == "import-robot":
                return command_import(args, sys.stdout)
            if args.command == "bench":
                return command_bench(args)
            if args.command == "compare-plants":
                return command_compare(args, sys.stdout, sys.stderr)
            if args.command == "tune":
                return command_tune(args, sys.stdout, sys.stderr)
            if args.command == "plot":
                return command_plot(args, sys.stdout)
            return command_run(args, sys.stdout, sys.stderr)
        except TwipError as exc:
            commands[args.command].error(str(exc))
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    return 0
