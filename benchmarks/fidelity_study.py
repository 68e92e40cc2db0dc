"""Measurements of docs/fidelity.md: station keeping, lean, incline limits, per-wheel cones.

Run ``python benchmarks/fidelity_study.py station [plant]`` (or ``lean``, ``incline``,
``cones``, ``limits``, ``unloaded``). Prints tables; pass/fail is not decided here (the
numbers go to the docs). Timings are not measured.
"""

from __future__ import annotations

import dataclasses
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
    """Return the recovery times of the short pushes and the speed under the long push.

    ``recovery``: time from the push's start after which |φ| and |v| stay below the
    thresholds until the next push (inf if they do not); ``first_recovered``: the time
    they are first both below them.
    """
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
        good = np.nonzero(~bad)[0]
        out.setdefault("first_recovered", []).append(
            float(times[good[0]] - push.start) if len(good) else math.inf)
        if not bad.any():
            out["recovery"].append(0.0)
        elif bad[-1]:
            out["recovery"].append(math.inf)
        else:
            last_bad = times[np.nonzero(bad)[0][-1]]
            out["recovery"].append(float(last_bad - push.start))
    return out


def station(plant: str = "builtin", design: str = "offset-free") -> dict[str, Any]:
    """Run station keeping on ``plant`` with one of :data:`STATION_DESIGNS`; its metrics."""
    return station_metrics(run_scenario(STATION_DESIGNS[design](with_plant(
        SCENARIOS["station-keeping"], plant))))


def _absolute_with_feedforward(scenario: Scenario) -> Scenario:
    reference = dataclasses.replace(scenario.reference, position_reference="absolute")
    return with_controller(scenario.replace(disturbance_observer=False, reference=reference),
                           friction_feedforward=True)


#: Station-keeping designs compared in docs/fidelity.md: name -> scenario change.
STATION_DESIGNS: dict[str, Any] = {
    "offset-free": lambda s: s,  # the scenario's own (observer, lean target, relative)
    "absolute + feedforward": _absolute_with_feedforward,  # the design before it
    "relative, no observer": lambda s: s.replace(disturbance_observer=False),  # the paper's
}


def unloaded_wheels(name: str, plant: str) -> dict[str, Any]:
    """Planned first-step wheel forces against the plant's normal forces, tick by tick.

    Returns the ticks with a wheel unloaded by the plant (n_j <= 0), the largest planned
    tangential force on such a wheel, and the ticks where a planned |f_j| exceeds μ_s
    times the plant's n_j (the free load split's single cone, issue 10).
    """
    records: list[tuple[float, ...]] = []

    def watch(loop: Any, k: int) -> None:
        last = getattr(loop.controller, "last", None)
        if last is not None and getattr(last, "success", False):
            obs = loop._observation
            records.append((obs.time, *last.ground_forces[0], *obs.ground.normal))

    run_scenario(with_plant(SCENARIOS[name], plant), observers=[watch])
    t, f_r, f_l, _, _, n_r, n_l = np.array(records).T
    planned, normal = np.c_[f_r, f_l], np.c_[n_r, n_l]
    unloaded = normal <= 0.0
    mu = SCENARIOS[name].build_params().friction_coefficient
    return {
        "ticks": len(t),
        "unloaded_ticks": unloaded.sum(axis=0).tolist(),
        "largest_force_on_unloaded": float(np.max(np.abs(planned[unloaded]), initial=0.0)),
        "beyond_own_cone_ticks": int(np.sum(np.any(
            np.abs(planned) > mu * np.maximum(normal, 0.0), axis=1))),
    }


def steady_lean(run: Any, start: float, end: float) -> tuple[float, float]:
    """Return the mean pitch in [rad] and speed in [m/s] over [start, end] s."""
    log = run.log
    window = (log["t"] >= start) & (log["t"] <= end)
    return float(np.mean(log["phi"][window])), float(np.mean(log["v"][window]))


def friction_exceedance(run: Any) -> tuple[float, float]:
    """Return the share of ticks in [%] where a wheel's |f|/n exceeds μ_s, and the max ratio."""
    log = run.log
    mu = run.params.friction_coefficient
    ratios = []
    for f, n in (("f_r", "n_r"), ("f_l", "n_l")):
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios.append(np.where(log[n] > 0.0, np.abs(log[f]) / log[n], np.inf))
    worst = np.maximum(*ratios)
    return 100.0 * float(np.mean(worst > mu)), float(np.max(worst))


def fast_turn() -> Scenario:
    """Return a harder case (not in the paper): 1.35 m/s, then a 2 rad/s turn for 3 s."""
    from twip.references import Profile
    from twip.scenarios import ReferenceSpec

    return SCENARIOS["velocity-tracking"].replace(
        name="fast-turn", duration=9.0,
        reference=ReferenceSpec(
            kind="command",
            forward_velocity=Profile((0.0, 1.0, 2.0, 8.0, 9.0), (0.0, 0.0, 1.35, 1.35, 0.0)),
            yaw_rate=Profile((0.0, 4.0, 4.0, 7.0, 7.0), (0.0, 0.0, 2.0, 2.0, 0.0)),
        ),
    )


def cones(plant: str, names: list[str]) -> None:
    """Print the friction-cone table rows for the scenarios ``names``."""
    for name in names:
        base = fast_turn() if name == "fast-turn" else SCENARIOS[name]
        for split in ("free", "centripetal"):
            scenario = with_controller(with_plant(base, plant), load_split=split)
            run = run_scenario(scenario)
            share, worst = friction_exceedance(run)
            print(f"| {name} | {plant} | {split} | {share:.1f} % | {worst:.2f} | "
                  f"{'fell' if run.log.fell else 'ok'} |", flush=True)


def hold_and_climb(plant: str, degrees: float, speed: float) -> dict[str, Any]:
    """Run the incline scenario's controller on a slope: hold at rest, or climb at ``speed``."""
    from twip.references import Profile

    slope = math.radians(degrees)
    base = SCENARIOS["incline"]
    # the scenario's reference (absolute positions) with the hold or climb command
    command = Profile() if speed == 0.0 else Profile((0.0, 1.0, 2.0), (0.0, 0.0, speed))
    reference = dataclasses.replace(base.reference, kind="command", forward_velocity=command)
    scenario = base.replace(
        duration=8.0, initial_pitch=slope, reference=reference,
        plant_settings={"builtin": {"incline": slope}, "mujoco": {"incline": slope}},
    )
    run = run_scenario(with_plant(scenario, plant))
    log = run.log
    t = log["t"]
    last = t >= t[-1] - 2.0
    share, worst = friction_exceedance(run)
    torques = np.column_stack([log["tau_r"], log["tau_l"]])
    return {
        "slope_deg": degrees, "fell": bool(log.fell),
        "speed_last_2s": float(np.mean(log["v"][last])) if len(t) else math.nan,
        "max_abs_torque": float(np.nanmax(np.abs(torques))),
        "final_torque": float(np.mean(torques[last])) if len(t) else math.nan,
        "final_friction_ratio": float(np.mean(np.abs(log["f_r"][last]) / log["n_r"][last])),
        "max_friction_ratio": worst, "exceed_share_pct": share,
        "max_pitch": float(np.nanmax(np.abs(log["phi"]))),
    }


def main(argv: list[str]) -> None:
    """Run the study named in ``argv``."""
    study = argv[0] if argv else "station"
    plant = argv[1] if len(argv) > 1 else "builtin"
    if study == "station":
        for design in STATION_DESIGNS:
            print(design, station(plant, design), flush=True)
    elif study == "lean":
        run = run_scenario(with_plant(SCENARIOS["velocity-tracking"], plant))
        phi, v = steady_lean(run, 7.0, 8.0)
        print(f"{plant}: mean pitch {phi:.5f} rad ({math.degrees(phi):.3f} deg) at {v:.3f} m/s")
    elif study == "unloaded":
        for name in argv[2:] or ["station-keeping"]:
            print(name, plant, unloaded_wheels(name, plant), flush=True)
    elif study == "cones":
        cones(plant, argv[2:] or ["velocity-tracking", "path-following"])
    elif study == "limits":
        speed = float(argv[2]) if len(argv) > 2 else 0.0
        for degrees in [float(a) for a in argv[3:]] or [5.0, 10.0, 15.0, 20.0]:
            print(hold_and_climb(plant, degrees, speed), flush=True)
    else:
        raise SystemExit(f"unknown study {study!r}")


if __name__ == "__main__":
    main(sys.argv[1:])
