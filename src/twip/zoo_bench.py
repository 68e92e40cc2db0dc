"""``twip bench zoo``: every zoo robot imported and run through station keeping in MuJoCo.

Each robot of [`twip.zoo`][twip.zoo] goes the way a user's robot goes, with every
default: [`import_robot`][twip.robot_import.import_robot] on its model file, then the
``station-keeping`` scenario on the imported MuJoCo plant of that very file (its own
collision geometry, MuJoCo's default contact), pushes scaled to the robot's weight,
the import's suggested sampling period; the paper's robot
([`PAPER_ROBOT`][twip.zoo_bench.PAPER_ROBOT]) runs on twip's own MuJoCo model of it. The
table counts the tuning set (the even-numbered generated robots, the named ones and the
paper's) and the held-out odd-numbered robots apart
([`held_out`][twip.zoo_bench.held_out]). A robot **stands** when it does not fall,
recovers from every impulsive push within
[`RECOVERY_LIMIT`][twip.zoo_envelope.RECOVERY_LIMIT] of its end (|φ| < 0.05 rad,
|v| < 0.15 m/s) and moves slower than [`HOLD_SPEED`][twip.zoo_bench.HOLD_SPEED] over
the constant push's last second (issue 20's criteria). Beside it, each robot's push envelope
([`twip.zoo_envelope`][twip.zoo_envelope]): the largest single push survived by the plain
DMD-MPC and by the default (offset-free) design, forward and backward, and by the
robot's own balancer where its package ships one
([`PublicModel.balancer`][twip.zoo.PublicModel]).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twip.exceptions import TwipError
from twip.zoo import FAMILY_SIZE, PUBLIC_MODELS, load_balancer, zoo_entries
from twip.zoo_envelope import RECOVERY_LIMIT, ControllerFactory, envelope, envelope_ratio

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
        recoveries: Each impulsive push's recovery time in [s] (None: not recovered).
        envelope: Largest survived push per design and direction, in paper-equivalent
            [N]: ``{"plain": {"forward": .., "backward": ..}, "default": {...}}``, and
            ``"own"`` for the robot's own balancer (empty when not measured).
        envelope_ratio: min over directions of default / plain (nan: not measured).
        balancer: The robot's own balancer's name, or empty.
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
    recoveries: list[float | None] = field(default_factory=list)
    envelope: dict[str, dict[str, float]] = field(default_factory=dict)
    envelope_ratio: float = math.nan
    balancer: str = ""
    error: str = ""
    wall_time: float = 0.0


#: The envelope rule of issue 20: default design's envelope over the plain one's, at least.
ENVELOPE_RULE: float = 0.9

#: Simulated time in [s] of the run without pushes
#: ([`ZooResult.balances`][twip.zoo_bench.ZooResult]).
BALANCE_DURATION: float = 5.0


#: Simulated time in [s] the zoo's station keeping runs past the end of its last push's
#: recovery window (the last push's end + [`RECOVERY_LIMIT`][twip.zoo_envelope.RECOVERY_LIMIT]),
#: so that a fall after the steady push's release shows in the verdict
#: ([`station_keeping_duration`][twip.zoo_bench.station_keeping_duration]).
LATE_FALL_MARGIN: float = 2.0


def station_keeping_duration(scenario: Any) -> float:
    """Return the zoo's station-keeping run time in [s] for ``scenario``.

    The scenario's own duration, or longer: its last push's end, plus the recovery
    window [`RECOVERY_LIMIT`][twip.zoo_envelope.RECOVERY_LIMIT] in which that push is
    judged, plus [`LATE_FALL_MARGIN`][twip.zoo_bench.LATE_FALL_MARGIN]. The
    ``station-keeping`` scenario releases its constant push at 18 s and ends at 20 s,
    the end of the release's recovery window: a robot that falls just after it (zoo-01
    fell at 20.02 s with the former tuning) stood in a 20 s run. The zoo runs it 22 s.
    The push ends are the scenario's own; only the impulsive pushes' durations scale
    with the robot ([`push_duration_scale`][twip.tuning.Tuning]), and the constant push
    is the last.
    """
    ends = [start + spec.duration for spec in scenario.pushes for start in spec.times]
    last = max(ends, default=0.0)
    return max(float(scenario.duration), last + RECOVERY_LIMIT + LATE_FALL_MARGIN)


#: The zoo's name for the paper's robot, which has no model file: it runs on twip's own
#: MuJoCo model of it (``twip run station-keeping --plant mujoco``).
PAPER_ROBOT: str = "paper"


def held_out(name: str) -> bool:
    """Return whether the robot ``name`` is in the held-out set: the odd-numbered ``zoo-NN``.

    The tuning set, on which rule choices are made, is the rest: the even-numbered
    generated robots, the named ones and the paper's robot.
    """
    prefix, _, number = name.partition("-")
    return prefix == "zoo" and number.isdigit() and int(number) % 2 == 1


def _scenario(model: Path | None, options: Mapping[str, Any], result: ZooResult) -> Any:
    """Import ``model`` and return its station-keeping scenario on its own MuJoCo plant.

    ``model`` None is the paper's robot on twip's own MuJoCo model.
    """
    from twip.params import RobotParams
    from twip.robot_import import import_robot
    from twip.scenarios import get_scenario

    if model is None:
        p = RobotParams()
        result.total_mass, result.axle_to_com = p.total_mass, p.axle_to_com
        result.wheel_radius = p.wheel_radius
        return get_scenario("station-keeping").replace(plant="mujoco")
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


def judge_station_keeping(run: Any, result: ZooResult) -> None:
    """Fill ``result`` from a station-keeping run: fall, recoveries, hold speed, verdict.

    Each impulsive push's recovery is looked for from its end up to the start of the
    next push, the constant one included ([`recovery_times`][twip.metrics.recovery_times],
    as the run's summary does): the last impulsive push is judged like the others, not
    across the constant push (before, zoo-21's sixth push "recovered" 7.3 s late, after
    the constant push, where it was still settling when that push began).
    """
    from twip.metrics import recovery_times

    log = run.log
    result.push_scale = run.push_scale
    result.fell = bool(log.fell)
    result.fall_time = float(log["t"][-1]) if log.fell else None
    pushes = list(run.pushes)
    impulsive = [push for push in pushes if push.duration <= 0.2]
    steady = [push for push in pushes if push.duration > 0.2]
    # every push bounds the search of the one before (as twip.metrics.build_summary):
    # the last impulsive push's recovery is looked for up to the constant push, like
    # each other's up to the next impulsive one
    recoveries = [r for push, r in zip(pushes, recovery_times(log, pushes), strict=True)
                  if push.duration <= 0.2]
    result.recoveries = list(recoveries)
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


def run_zoo_robot(name: str, model: Path | None, options: Mapping[str, Any],
                  duration: float | None = None, *, push_envelope: bool = False,
                  balancer: ControllerFactory | None = None) -> ZooResult:
    """Import ``model``, run it without pushes, then station keeping; return the verdict.

    Args:
        name: The robot's name.
        model: Its URDF or MJCF file; None for the paper's robot on twip's own MuJoCo
            model of it.
        options: Keyword arguments of the import (``max_motor_speed``, ...).
        duration: Simulated time of the station keeping in [s]; None for
            [`station_keeping_duration`][twip.zoo_bench.station_keeping_duration] (22 s:
            2 s past the steady push's recovery window).
        push_envelope: Also measure the push envelope of the plain and default designs
            (and of ``balancer``).
        balancer: The robot's own balancer, a factory of a controller from the robot's
            parameters.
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
            run = run_scenario(scenario.replace(
                duration=station_keeping_duration(scenario) if duration is None
                else duration))
        judge_station_keeping(run, result)
        if push_envelope:
            result.envelope = envelope(scenario)
            result.envelope_ratio = envelope_ratio(result.envelope)
            if balancer is not None:
                result.balancer = getattr(balancer, "name", type(balancer).__name__)
                result.envelope.update(envelope(scenario, controller=balancer))
    except (TwipError, ValueError) as exc:
        result.error = f"{type(exc).__name__}: {exc}"
    result.wall_time = time.perf_counter() - started
    return result


def _cell(value: float | None, digits: str = ".3g") -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else (
        format(value, digits))


def _pair(result: ZooResult, design: str) -> str:
    got = result.envelope.get(design)
    return "-" if not got else f"{got['forward']:.0f} / {got['backward']:.0f}"


def envelope_rule(result: ZooResult) -> bool | None:
    """Return whether default ≥ 0.9 × plain in both directions (None: not measured)."""
    if math.isnan(result.envelope_ratio):
        return None
    return result.envelope_ratio >= ENVELOPE_RULE


def beats_own(result: ZooResult) -> bool | None:
    """Return whether the default design beats the robot's own balancer.

    True when it survives larger pushes in both directions; None without an own
    balancer.
    """
    own, default = result.envelope.get("own"), result.envelope.get("default")
    if not own or not default:
        return None
    return all(default[d] > own[d] for d in ("forward", "backward"))


def _flag(value: bool | None) -> str:
    return "-" if value is None else ("yes" if value else "**no**")


def format_zoo_table(results: Sequence[ZooResult]) -> str:
    """Return the results as a markdown table, a row per robot, and the counts."""
    lines = ["| robot | mass [kg] | L [m] | R [m] | push scale | fell at [s] | "
             "worst recovery [s] | hold speed [m/s] | stands | plain fwd / bwd [N] | "
             "default fwd / bwd [N] | default / plain | own fwd / bwd [N] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        verdict = "yes" if r.stands else ("error: " + r.error[:80] if r.error else "no")
        if not r.balances and not r.error:
            verdict += " (falls unpushed)"
        own = _pair(r, "own") + (f" ({'beaten' if beats_own(r) else 'not beaten'})"
                                 if beats_own(r) is not None else "")
        lines.append(f"| {r.name} | {_cell(r.total_mass)} | {_cell(r.axle_to_com)} | "
                     f"{_cell(r.wheel_radius)} | {_cell(r.push_scale)} | "
                     f"{_cell(r.fall_time)} | {_cell(r.worst_recovery)} | "
                     f"{_cell(r.hold_speed)} | {verdict} | {_pair(r, 'plain')} | "
                     f"{_pair(r, 'default')} | {_cell(r.envelope_ratio, '.2f')} "
                     f"{'' if envelope_rule(r) is None else '(' + _flag(envelope_rule(r)) + ')'}"
                     f" | {own} |")
    standing = sum(r.stands for r in results)
    balancing = sum(r.balances for r in results)
    rule = [bool(envelope_rule(r)) for r in results if envelope_rule(r) is not None]
    lines.append("")
    lines.append(f"{balancing} of {len(results)} robots balance without pushes (released "
                 f"at 0.1 rad, {BALANCE_DURATION:g} s); {standing} of {len(results)} stand "
                 f"(no fall, every impulsive push recovered within {RECOVERY_LIMIT:g} s, "
                 f"|v| < {HOLD_SPEED:g} m/s over the constant push's last second)")
    if rule:
        lines.append(f"envelope rule (default >= {ENVELOPE_RULE:g} x plain, both "
                     f"directions): {sum(rule)} of {len(rule)}; pushes in paper-equivalent "
                     "newtons (120 N is the scenario's)")
    for label, members in (("tuning set (even-numbered, named, paper)",
                            [r for r in results if not held_out(r.name)]),
                           ("held out (odd-numbered)", [r for r in results if held_out(r.name)])):
        if members:
            ruled = [bool(rule) for rule in map(envelope_rule, members) if rule is not None]
            lines.append(f"{label}: {sum(r.stands for r in members)} of {len(members)} stand"
                         + (f", envelope rule {sum(ruled)} of {len(ruled)}" if ruled else ""))
    return "\n".join(lines)


def _run_entry(job: tuple[str, Path | None, dict[str, Any], float | None, bool, str]
               ) -> ZooResult:
    name, path, options, duration, push_envelope, balancer = job
    return run_zoo_robot(name, path, options, duration, push_envelope=push_envelope,
                         balancer=load_balancer(balancer) if balancer else None)


def command_bench_zoo(args: argparse.Namespace) -> int:
    """Run ``twip bench zoo``: every zoo robot, a table printed and saved (JSON, markdown).

    Reads from ``args`` (all optional): ``out`` (directory, default
    ``runs/bench/zoo``), ``count`` (generated robots, default
    [`FAMILY_SIZE`][twip.zoo.FAMILY_SIZE]), ``seed`` (0), ``duration`` (s;
    [`station_keeping_duration`][twip.zoo_bench.station_keeping_duration] if None),
    ``models`` (further URDF/MJCF files), ``only`` (robot names), ``envelope``
    (measure the push envelopes, default True), ``paper`` (also the paper's robot on
    twip's own MuJoCo model, default True) and ``workers`` (processes, default 1).
    """
    out = Path(getattr(args, "out", None) or Path("runs") / "bench" / "zoo")
    models_dir = out / "models"
    models_dir.mkdir(parents=True, exist_ok=True)
    entries = zoo_entries(int(getattr(args, "count", None) or FAMILY_SIZE),
                          int(getattr(args, "seed", None) or 0), models_dir,
                          getattr(args, "models", None) or ())
    only = set(getattr(args, "only", None) or ())
    balancers = {m.name: m.balancer for m in PUBLIC_MODELS}
    push_envelope = bool(getattr(args, "envelope", True))
    listed: list[tuple[str, Path | None, dict[str, Any]]] = [*entries]
    if getattr(args, "paper", True):
        listed.append((PAPER_ROBOT, None, {}))
    jobs = [(name, path, options, getattr(args, "duration", None), push_envelope,
             balancers.get(name, "")) for name, path, options in listed
            if not only or name in only]
    workers = max(1, int(getattr(args, "workers", None) or 1))
    results = []
    with ProcessPoolExecutor(max_workers=workers) if workers > 1 else _Serial() as pool:
        for result in pool.map(_run_entry, jobs):
            results.append(result)
            print(f"{result.name}: {'stands' if result.stands else 'does not stand'} "
                  f"({result.wall_time:.0f} s){' ' + result.error if result.error else ''}",
                  flush=True)
    table = format_zoo_table(results)
    (out / "zoo.json").write_text(json.dumps([asdict(r) for r in results], indent=2) + "\n")
    (out / "zoo.md").write_text(table + "\n")
    print(table)
    print(f"results in {out}")
    return 0


class _Serial:
    """A stand-in for a process pool that maps in this process."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map(self, function: Any, jobs: Sequence[Any]) -> Any:
        return map(function, jobs)
