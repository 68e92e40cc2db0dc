"""``twip list``: the scenarios, one line each."""

from __future__ import annotations

import textwrap
from typing import Any, TextIO

from twip.scenarios import SCENARIOS


def add_list_parser(commands: Any) -> Any:
    """Add ``twip list`` and return its parser."""
    return commands.add_parser("list", help="list the scenarios, one line each")


def command_list(out: TextIO) -> int:
    """Print the scenarios, one line each."""
    width = max(len(name) for name in SCENARIOS)
    for name, scenario in SCENARIOS.items():
        text = textwrap.shorten(scenario.description, width=96 - width, placeholder=" …")
        out.write(f"{name:<{width}}  {scenario.duration:4.0f} s  {text}\n")
    return 0
