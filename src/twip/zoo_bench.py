"""``twip bench zoo``: every zoo robot imported and run through station keeping in MuJoCo.

Each robot of [`twip.zoo`][twip.zoo] goes the way a user's robot goes, with every
default: [`import_robot`][twip.robot_import.import_robot] on its model file, then the
``station-keeping`` scenario on the imported MuJoCo plant of that very file (its own
collision geometry, MuJoCo's default contact), pushes scaled to the robot's weight,
the import's suggested sampling period. A robot **stands** when it does not fall,
recovers from every impulsive push within [`RECOVERY_LIMIT`][twip.zoo_bench.RECOVERY_LIMIT] of its
end
(|φ| < 0.05 rad, |v| < 0.15 m/s) and moves slower than [`HOLD_SPEED`][twip.zoo_bench.HOLD_SPEED]
over the
constant push's last second (issue 20's criteria).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twip.exceptions import TwipError
from twip.zoo import FAMILY_SIZE, zoo_entries

#: Longest recovery in [s] after an impulsive push's end for a robot to stand.
RECOVERY_LIMIT: float = 2.0
#: Largest |v| in [m/s] over the constant push's last second for a robot to stand.
HOLD_SPEED: float = 0.2


@dataclass
class ZooResult:
    """One robot's station keeping.

    Attributes:
        name: The robot.
        balances: Whether it stands without pushes (released at 0.1 rad, 5 s): a
            robot that falls here cannot balance at all with the defaults.
        total_mass: Its mass in [kg]; ``axle_to_com``, ``wheel_radius`` in [m].
        push_scale: Factor of the scenario's push forces.
        fell: Whether it fell; ``fall_time`` when, in [s].
        worst_recovery: Longest recovery from an impulsive push in [s] (None: one was
            not recovered).
        hold_speed: Largest |v| in [m/s] over the constant push's last second.
        stands: Whether all of issue 20's criteria hold.
        error: Why the robot could not be run (import or build), else empty.
        wall_time: Wall time of the run in [s].
    """

    name: str
    balances: bool = False
    total_mass: float = math.nan
    axle_to_com: float = math.nan
    wheel_radius: float = math.nan
    push_scale: float = math.nan
    fell: bool = True
    fall_time: float | None = None
    worst_recovery: float | None = None
    hold_speed: float | None = None
    stands: bool = False
    error: str = ""
    wall_time: float = 0.0


#: Simulated time in [s] of the run without pushes
#: ([`ZooResult.balances`][twip.zoo_bench.ZooResult]).
BALANCE_DURATION: float = 5.0


def _scenario(model: Path, options: Mapping[str, Any], result: ZooResult) -> Any:
    """Import ``model`` and return its station-keeping scenario on its own MuJoCo plant."""
    from twip.robot_import import import_robot
    from twip.scenarios import get_scenario

    imported = import_robot(model, **options)
    c, p = imported.conventions, imported.params
    result.total_mass, result.axle_to_com = p.total_mass, p.axle_to_com
    result.wheel_radius = p.wheel_radius
    settings: dict[str, Any] = {"model": str(model), "wheels": list(c.wheel_joints),
                                "body": c.body}
    if c.posture:
        settings["posture"] = dict(c.posture)
    return get_scenario("station-keeping").replace(
        robot=p.to_dict(), plant="mujoco", plant_settings={"mujoco": settings},
        controller_settings={"dmd-mpc": {"sampling_period": c.suggested_sampling_period}})


def _judge(run: Any, result: ZooResult) -> None:
    """Fill ``result`` from a station-keeping run: fall, recoveries, hold speed, verdict."""
    from twip.metrics import recovery_times

    log = run.log
    result.push_scale = run.push_scale
    result.fell = bool(log.fell)
    result.fall_time = float(log["t"][-1]) if log.fell else None
    impulsive = [push for push in run.pushes if push.duration <= 0.2]
    steady = [push for push in run.pushes if push.duration > 0.2]
    recoveries = recovery_times(log, impulsive)
    if recoveries and all(r is not None for r in recoveries):
        result.worst_recovery = max(r for r in recoveries if r is not None)
    if steady and not log.fell:
        end = steady[0].end
        window = (log["t"] >= end - 1.0) & (log["t"] < end)
        if np.any(window):
            result.hold_speed = float(np.max(np.abs(log["v"][window])))
    result.stands = (not result.fell
                     and (not impulsive or (result.worst_recovery is not None
                                            and result.worst_recovery <= RECOVERY_LIMIT))
                     and (result.hold_speed is None or result.hold_speed < HOLD_SPEED))


def run_zoo_robot(name: str, model: Path, options: Mapping[str, Any],
                  duration: float | None = None) -> ZooResult:
    """Import ``model``, run it without pushes, then station keeping; return the verdict.

    Args:
        name: The robot's name.
        model: Its URDF or MJCF file.
        options: Keyword arguments of the import (``max_motor_speed``, ...).
        duration: Simulated time of the station keeping in [s]; the scenario's 20 s if
            None.
    """
    from twip.scenarios import run_scenario

    started = time.perf_counter()
    result = ZooResult(name)
    try:
        scenario = _scenario(model, options, result)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            calm = run_scenario(scenario.replace(pushes=(),
                                                 duration=min(BALANCE_DURATION,
                                                              duration or BALANCE_DURATION)))
            result.balances = not calm.log.fell
            if duration is not None:
                scenario = scenario.replace(duration=duration)
            run = run_scenario(scenario)
    except (TwipError, ValueError) as exc:
        result.error = f"{type(exc).__name__}: {exc}"
        result.wall_time = time.perf_counter() - started
        return result
    _judge(run, result)
    result.wall_time = time.perf_counter() - started
    return result


def _cell(value: float | None, digits: str = ".3g") -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else (
        format(value, digits))


def format_zoo_table(results: Sequence[ZooResult]) -> str:
    """Return the results as a markdown table, a row per robot, and the count that stand."""
    lines = ["| robot | mass [kg] | L [m] | R [m] | balances | push scale | fell at [s] | "
             "worst recovery [s] | hold speed [m/s] | stands |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        verdict = "yes" if r.stands else ("error: " + r.error[:80] if r.error else "no")
        lines.append(f"| {r.name} | {_cell(r.total_mass)} | {_cell(r.axle_to_com)} | "
                     f"{_cell(r.wheel_radius)} | {'yes' if r.balances else 'no'} | "
                     f"{_cell(r.push_scale)} | {_cell(r.fall_time)} | "
                     f"{_cell(r.worst_recovery)} | {_cell(r.hold_speed)} | {verdict} |")
    standing = sum(r.stands for r in results)
    balancing = sum(r.balances for r in results)
    lines.append("")
    lines.append(f"{balancing} of {len(results)} robots balance without pushes (released "
                 f"at 0.1 rad, {BALANCE_DURATION:g} s); {standing} of {len(results)} stand "
                 f"(no fall, every impulsive push recovered within {RECOVERY_LIMIT:g} s, "
                 f"|v| < {HOLD_SPEED:g} m/s over the constant push's last second)")
    return "\n".join(lines)


def command_bench_zoo(args: argparse.Namespace) -> int:
    """Run ``twip bench zoo``: every zoo robot, a table printed and saved (JSON, markdown).

    Reads from ``args`` (all optional): ``out`` (directory, default
    ``runs/bench/zoo``), ``count`` (generated robots, default
    [`FAMILY_SIZE`][twip.zoo.FAMILY_SIZE]), ``seed`` (0), ``duration`` (s, the
    scenario's if None), ``models`` (further URDF/MJCF files) and ``only`` (robot names).
    """
    out = Path(getattr(args, "out", None) or Path("runs") / "bench" / "zoo")
    models_dir = out / "models"
    models_dir.mkdir(parents=True, exist_ok=True)
    entries = zoo_entries(int(getattr(args, "count", None) or FAMILY_SIZE),
                          int(getattr(args, "seed", None) or 0), models_dir,
                          getattr(args, "models", None) or ())
    only = set(getattr(args, "only", None) or ())
    results = []
    for name, path, options in entries:
        if only and name not in only:
            continue
        result = run_zoo_robot(name, path, options, getattr(args, "duration", None))
        results.append(result)
        print(f"{name}: {'stands' if result.stands else 'does not stand'} "
              f"({result.wall_time:.0f} s){' ' + result.error if result.error else ''}",
              flush=True)
    table = format_zoo_table(results)
    (out / "zoo.json").write_text(json.dumps([asdict(r) for r in results], indent=2) + "\n")
    (out / "zoo.md").write_text(table + "\n")
    print(table)
    print(f"results in {out}")
    return 0
