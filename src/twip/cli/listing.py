"""``twip list``: the scenarios, one line each."""

from __future__ import annotations

import textwrap
from typing import Any, TextIO

from twip.scenarios import SCENARIOS


def add_list_parser(commands: Any) -> Any:
    """Add ``twip list`` and return its parser."""
    return commands.add_parser("list", help="list the scenarios, one line each")


#: Width of ``twip list``'s lines in characters (descriptions wrap, none is cut).
LIST_WIDTH: int = 100


def command_list(out: TextIO) -> int:
    """Print the scenarios: name, duration and the whole description, wrapped."""
    width = max(len(name) for name in SCENARIOS)
    indent = " " * (width + 10)
    for name, scenario in SCENARIOS.items():
        lines = textwrap.wrap(scenario.description, width=LIST_WIDTH - len(indent)) or [""]
        out.write(f"{name:<{width}}  {scenario.duration:4.0f} s  {lines[0]}\n")
        for line in lines[1:]:
            out.write(f"{indent}{line}\n")
    return 0
