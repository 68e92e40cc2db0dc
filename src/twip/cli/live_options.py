"""``twip run --realtime`` and ``--show``: the wall clock and the live view of the loop."""

from __future__ import annotations

import argparse
from typing import Any, TextIO

from twip.scenarios import Scenario


def add_live_arguments(run: argparse.ArgumentParser) -> None:
    """Add ``--realtime`` and ``--show`` to the ``run`` parser."""
    run.add_argument("--realtime", action="store_true",
                     help="run against the wall clock at the control rate (twip.realtime); "
                          "the summary shows the loop rate, jitter and missed deadlines")
    run.add_argument("--show", action="store_true",
                     help="live view: MuJoCo's viewer (MuJoCo plant) and a live figure of "
                          "pitch, speed and torques (needs a display)")


def build_live_options(args: argparse.Namespace, scenario: Scenario, plant: Any,
                       err: TextIO) -> tuple[dict[str, Any], Any]:
    """Return the loop options of ``--realtime``/``--show`` and the opened live view.

    Without a display, ``--show`` prints one line and the run goes on without it.
    """
    options: dict[str, Any] = {}
    if getattr(args, "realtime", False):
        from twip.realtime import WallClock

        _warm_up_pushes(scenario, plant)
        options["clock"] = WallClock()
    live = None
    if getattr(args, "show", False):
        from twip.live import DisplayError, LiveView

        params = scenario.build_params()
        view = LiveView(params.max_torque, scenario.duration, plant=plant,
                        title=f"{scenario.name} ({scenario.controller}, {scenario.plant})")
        try:
            live = view.start()
        except DisplayError as exc:
            err.write(f"twip: --show: {exc}; running without the live view\n")
        else:
            options["observers"] = (live,)
    return options, live


def _warm_up_pushes(scenario: Scenario, plant: Any) -> None:
    """Step the plant once under each of the scenario's pushes before a real-time run.

    The first step under a push loads the compiled kernels for push rows (about 10 ms
    from numba's cache), which would make the tick at the first push miss its deadline.
    The run resets the plant, so this leaves no trace in the results.
    """
    pushes = scenario.build_pushes(scenario.build_params())
    if not pushes:
        return
    state = scenario.initial_state()
    first = min(pushes, key=lambda push: push.start)
    plant.reset(state, first.start)
    plant.step([0.0, 0.0], min(0.01, first.duration), [first])
    plant.reset(state, 0.0)
