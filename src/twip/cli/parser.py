"""The argument parser of ``twip``: one sub-parser per command, each defined with its command."""

from __future__ import annotations

import argparse
import sys

from twip.cli.bench import add_bench_parser
from twip.cli.compare_plants import add_compare_parser
from twip.cli.import_robot import add_import_parser
from twip.cli.listing import add_list_parser
from twip.cli.plot import add_plot_parser
from twip.cli.run import add_run_parser
from twip.cli.tune import add_tune_parser


def version_text() -> str:
    """Return the ``twip --version`` line: version, distribution name, Python."""
    from twip import DISTRIBUTION, __version__

    return f"twip {__version__} (distribution {DISTRIBUTION}, Python {sys.version.split()[0]})"


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``twip``."""
    return build_parsers()[0]


def build_parsers() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """Return the parser of ``twip`` and its sub-command parsers by name."""
    parser = argparse.ArgumentParser(
        prog="twip",
        description="Simulate the two-wheeled inverted pendulum experiments of Shen & Hong.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True
    return parser, {"list": add_list_parser(commands), "run": add_run_parser(commands),
                    "compare-plants": add_compare_parser(commands),
                    "bench": add_bench_parser(commands), "plot": add_plot_parser(commands),
                    "import-robot": add_import_parser(commands),
                    "tune": add_tune_parser(commands)}
