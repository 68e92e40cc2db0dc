"""A zoo robot's push envelope: the largest single push each design survives, by bisection.

The push is the station-keeping scenario's impulsive one, alone: at the top of the body
(2L), at [`PUSH_TIME`][twip.zoo_envelope.PUSH_TIME] after an upright release, for
100 ms, scaled to the robot as every scenario push is
([`default_tuning`][twip.tuning.default_tuning]: its force by the weight ratio, its
duration by T/T_p), with no sideways offset; its force is given and reported in
**paper-equivalent newtons** (the force on the paper's 20 kg robot; 120 N is the
scenario's push). A push is **survived** when the robot does not fall and recovers within
[`RECOVERY_LIMIT`][twip.zoo_envelope.RECOVERY_LIMIT] of the push's end (|φ| < 0.05 rad,
|v| < 0.15 m/s held 0.5 s: the zoo's criteria). The envelope in a direction is found
by bisection over [0, [`HIGHEST_PUSH`][twip.zoo_envelope.HIGHEST_PUSH]] (survival is
taken as monotone in the force), to [`RESOLUTION`][twip.zoo_envelope.RESOLUTION].

Designs: ``"default"`` is the scenario's (the offset-free station keeping: the
disturbance observer and the lean of (19)), ``"plain"`` the DMD-MPC alone, and a
controller given as a factory (e.g. [`UpkieBalancer`][twip.zoo_upkie.UpkieBalancer])
runs alone on the same plant and pushes.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

from twip.control import Controller
from twip.params import RobotParams
from twip.scenarios import PushSpec, Scenario, run_scenario

#: Longest recovery in [s] after an impulsive push's end for it to count as survived
#: (and for a zoo robot to stand).
RECOVERY_LIMIT: float = 2.0

#: When the push starts, in [s] after the release.
PUSH_TIME: float = 1.0
#: Simulated time after the push's start in [s].
WATCH_TIME: float = 3.5
#: Upper end of the bisection in paper-equivalent [N] (2.4 weights).
HIGHEST_PUSH: float = 480.0
#: Width of the bisection's last bracket in paper-equivalent [N].
RESOLUTION: float = 7.5
#: Paper-equivalent force of the scenario's impulsive push in [N].
SCENARIO_PUSH: float = 120.0

#: A factory of a controller for a robot (used instead of the scenario's design).
ControllerFactory = Callable[[RobotParams], Controller]


def push_survived(scenario: Scenario, force: float, direction: str, design: str = "default",
                  controller: ControllerFactory | None = None) -> bool:
    """Return whether the robot of ``scenario`` survives one push of ``force``.

    Args:
        scenario: The robot's station-keeping scenario (its plant and tuning).
        force: Paper-equivalent force in [N] (scaled to the robot by the run).
        direction: ``"forward"`` or ``"backward"``.
        design: ``"default"`` (with the disturbance observer) or ``"plain"``; ignored
            with ``controller``.
        controller: Builds the controller instead (it runs without the observer).
    """
    from twip.metrics import recovery_times

    trial = scenario.replace(
        duration=PUSH_TIME + WATCH_TIME, initial_pitch=0.0,
        pushes=(PushSpec(times=(PUSH_TIME,), force=force, duration=0.1,
                         direction=direction),),
        disturbance_observer=controller is None and design == "default")
    params = trial.build_params()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run = run_scenario(trial, controller=None if controller is None else controller(params))
    if run.log.fell:
        return False
    recovery = recovery_times(run.log, list(run.pushes))[0]
    return recovery is not None and recovery <= RECOVERY_LIMIT


def largest_push(scenario: Scenario, direction: str, design: str = "default",
                 controller: ControllerFactory | None = None, *,
                 high: float = HIGHEST_PUSH, resolution: float = RESOLUTION) -> float:
    """Return the largest survived push in paper-equivalent [N] (bisection; 0: none).

    ``high`` itself is tried last: the envelope is ``high`` when it is survived.
    Arguments as for [`push_survived`][twip.zoo_envelope.push_survived].
    """
    low, top = 0.0, high
    while top - low > resolution:
        middle = 0.5 * (low + top)
        if push_survived(scenario, middle, direction, design, controller):
            low = middle
        else:
            top = middle
    if top == high and push_survived(scenario, high, direction, design, controller):
        return high
    return low


def envelope(scenario: Scenario, controller: ControllerFactory | None = None,
             designs: tuple[str, ...] = ("plain", "default")) -> dict[str, Any]:
    """Return ``{design: {"forward": N, "backward": N}}`` for the designs (and controller).

    With ``controller`` the result has one entry, ``"own"``, its envelope.
    """
    if controller is not None:
        return {"own": {d: largest_push(scenario, d, controller=controller)
                        for d in ("forward", "backward")}}
    return {design: {d: largest_push(scenario, d, design) for d in ("forward", "backward")}
            for design in designs}


def envelope_ratio(result: dict[str, Any]) -> float:
    """Return min over directions of default / plain (nan without both designs)."""
    try:
        ratios = [result["default"][d] / result["plain"][d] if result["plain"][d] > 0
                  else (math.inf if result["default"][d] > 0 else 1.0)
                  for d in ("forward", "backward")]
    except KeyError:
        return math.nan
    return min(ratios)
