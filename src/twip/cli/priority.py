"""``twip run --realtime``: the real-time scheduling policy of the loop."""

from __future__ import annotations

import argparse
from typing import Any, TextIO


def realtime_priority(args: argparse.Namespace, err: TextIO) -> Any:
    """Return the context of the run: the real-time scheduler with ``--realtime``.

    Prints one line saying which scheduling policy the loop got.
    """
    import contextlib

    if not getattr(args, "realtime", False):
        return contextlib.nullcontext()
    from twip.realtime import RealtimePriority

    class _Reporting(RealtimePriority):
        def __enter__(self) -> RealtimePriority:
            super().__enter__()
            if not args.quiet:
                err.write(f"twip: --realtime: loop scheduled {self.policy}\n")
            return self

    return _Reporting()
