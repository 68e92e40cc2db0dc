"""Measurements of docs/fidelity.md: station keeping, lean, incline limits, per-wheel cones.

Run ``python benchmarks/fidelity_study.py station [plant]`` (or ``lean``, ``incline``,
``cones``, ``limits``). Prints tables; pass/fail is not decided here (the numbers go to
the docs). Timings are not measured.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from twip.scenarios import SCENARIOS, Scenario, run_scenario

#: Recovery thresholds of issue 10: |φ| in [rad], |v| in [m/s].
PITCH_RECOVERED: float = 0.05
SPEED_RECOVERED: float = 0.15


def with_plant(scenario: Scenario, plant: str) -> Scenario:
    """Return ``scenario`` on ``plant`` (the built-in one compiled, for speed)."""
    settings = {k: dict(v) for k, v in scenario.plant_settings.items()}
    if plant == "builtin":
        settings.setdefault("builtin", {}).setdefault("method", "RK45-compiled")
    return scenario.replace(plant=plant, plant_settings=settings)


def with_controller(scenario: Scenario, **changes: Any) -> Scenario:
    """Return ``scenario`` with controller settings changed."""
    settings = {k: dict(v) for k, v in scenario.controller_settings.items()}
    settings.setdefault(scenario.controller, {}).update(changes)
    return scenario.replace(controller_settings=settings)


def station_metrics(run: Any) -> dict[str, Any]:
    """Return the recovery time of every short push and the speed under the long push."""
    log = run.log
    t, phi, v = log["t"], log["phi"], log["v"]
    starts = [p.start for p in run.pushes]
    out: dict[str, Any] = {"fell": log.fell, "recovery": []}
    for push, following in zip(run.pushes, [*starts[1:], run.scenario.duration], strict=True):
        if push.duration > 1.0:
            end = push.start + push.duration
            last = (t >= end - 1.0) & (t <= end)
            out["hold_speed"] = float(np.max(np.abs(v[last])))
            out["hold_drift"] = float(log["x"][last][-1] - log["x"][t >= push.start][0])
            continue
        window = (t >= push.start + push.duration) & (t < following)
        bad = (np.abs(phi[window]) >= PITCH_RECOVERED) | (np.abs(v[window]) >= SPEED_RECOVERED)
        times = t[window]
        if not bad.any():
            out["recovery"].append(0.0)
        elif bad[-1]:
            out["recovery"].append(math.inf)
        else:
            last_bad = times[np.nonzero(bad)[0][-1]]
            out["recovery"].append(float(last_bad - push.start))
    return out


def station(plant: str = "builtin", **controller: Any) -> dict[str, Any]:
    """Run station keeping on ``plant`` with controller settings; return its metrics."""
    scenario = with_plant(SCENARIOS["station-keeping"], plant)
    if controller:
        scenario = with_controller(scenario, **controller)
    return station_metrics(run_scenario(scenario))


def steady_lean(run: Any, start: float, end: float) -> tuple[float, float]:
    """Return the mean pitch in [rad] and speed in [m/s] over [start, end] s."""
    log = run.log
    window = (log["t"] >= start) & (log["t"] <= end)
    return float(np.mean(log["phi"][window])), float(np.mean(log["v"][window]))


def main(argv: list[str]) -> None:
    """Run the study named in ``argv``."""
    study = argv[0] if argv else "station"
    plant = argv[1] if len(argv) > 1 else "builtin"
    if study == "station":
        for label, settings in (
            ("paper controller, relative", {"controller": "dmd-mpc",
                                            "position_reference": "relative"}),
            ("paper controller, absolute", {"controller": "dmd-mpc",
                                            "position_reference": "absolute"}),
        ):
            print(label, station(plant, **{k: v for k, v in settings.items()
                                           if k != "controller"}))
    elif study == "lean":
        run = run_scenario(with_plant(SCENARIOS["velocity-tracking"], plant))
        phi, v = steady_lean(run, 7.0, 8.0)
        print(f"{plant}: mean pitch {phi:.5f} rad ({math.degrees(phi):.3f} deg) at {v:.3f} m/s")
    else:
        raise SystemExit(f"unknown study {study!r}")


if __name__ == "__main__":
    main(sys.argv[1:])
