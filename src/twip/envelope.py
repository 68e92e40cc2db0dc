"""Push envelope: the largest push each controller survives, and how fast it recovers.

For each controller and each push direction, the robot stands balanced, is pushed
once for 100 ms at the top of its body with a magnitude swept from 40 N to 300 N, and
is watched for a few seconds. A trial *survives* when the robot does not fall and
recovers (|φ| < 0.05 rad and |v| < 0.15 m/s for 0.5 s) before the trial ends. The
sweep runs on a plant by name ([`twip.plants`][twip.plants]): the built-in rolling model by
default, or MuJoCo. The plant's friction ratio |f|/n and the wheels' largest slip speed
are recorded: the built-in plant never slips, so there a ratio above μ_s marks a push
that a real contact could not hold; on MuJoCo the contact slips instead.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twip.closed_loop import run_closed_loop
from twip.controllers import build_controller
from twip.disturbances import Push
from twip.exceptions import ConfigError
from twip.metrics import recovery_times
from twip.params import RobotParams
from twip.plants import DEFAULT_PLANT, PLANTS, build_plant
from twip.references import CommandReference
from twip.simulation import make_state

#: Push directions of the sweep: name → (sign of the forward force, lateral offset [m]).
DIRECTIONS: dict[str, tuple[float, float]] = {
    "forward": (1.0, 0.0),
    "backward": (-1.0, 0.0),
    "off-centre": (1.0, 0.10),
}
#: Relative margin over μ_s before a friction ratio counts as a violation (MuJoCo's
#: friction cone holds |f| ≤ μ_s·n to solver precision).
FRICTION_TOLERANCE: float = 1e-6
#: Push magnitudes of the sweep in [N].
MAGNITUDES: tuple[float, ...] = tuple(float(m) for m in range(40, 301, 20))


@dataclass(frozen=True)
class EnvelopeCase:
    """A controller of the sweep.

    Attributes:
        label: Name in the report and the plot.
        controller: Registered controller name.
        settings: Its settings.
    """

    label: str
    controller: str
    settings: dict[str, Any] = field(default_factory=dict)


#: The controllers compared by default: the paper's MPC, two variants (the friction-limited
#: pitch reference, and a finer prediction step), the LQR and the whole-body MPC baselines.
DEFAULT_CASES: tuple[EnvelopeCase, ...] = (
    EnvelopeCase("dmd-mpc", "dmd-mpc"),
    EnvelopeCase("dmd-mpc, friction-limited (19)", "dmd-mpc",
                 {"pitch_reference_limit": "friction"}),
    # a finer prediction step, same 0.5 s look-ahead: with Δt = 0.1 s each planned torque
    # is held for 0.1 s in the model, so the motor-speed rows (23d) cut the torque about
    # 100 ms early at every tick (the plan is re-made every 10 ms) and the robot cannot
    # gain the pitch-back rate it needs to brake after pushes above 180 N
    EnvelopeCase("dmd-mpc, dt = 0.05 s (N = 11)", "dmd-mpc",
                 {"sampling_period": 0.05, "horizon": 11}),
    EnvelopeCase("lqr", "lqr"),
    EnvelopeCase("wholebody-mpc", "wholebody-mpc"),
)


@dataclass
class Trial:
    """One push of the sweep and its outcome.

    Attributes:
        case: The controller's label.
        direction: The push direction's name.
        magnitude: Push magnitude in [N].
        survived: Did not fall and recovered before the trial's end.
        fell: Fell (|φ| > limit or a wheel lifted off).
        recovery_time: From the push's end to recovery in [s], or None.
        max_pitch: Largest |φ| in [rad].
        max_friction_ratio: Largest |f_j|/n_j in the plant.
        friction_violation: Whether the ratio exceeded μ_s.
        max_slip_speed: Largest slip speed of a wheel's contact in [m/s] (0 on the
            built-in plant).
        plant: Name of the plant.
    """

    case: str
    direction: str
    magnitude: float
    survived: bool
    fell: bool
    recovery_time: float | None
    max_pitch: float
    max_friction_ratio: float
    friction_violation: bool
    max_slip_speed: float = 0.0
    plant: str = DEFAULT_PLANT


def run_trial(case: EnvelopeCase, direction: str, magnitude: float,
              params: RobotParams | None = None, *, settle: float = 0.5,
              watch: float = 4.0, plant: str = DEFAULT_PLANT,
              plant_settings: dict[str, Any] | None = None) -> Trial:
    """Push the balanced robot once and report the outcome.

    Args:
        case: The controller.
        direction: A key of [`DIRECTIONS`][twip.envelope.DIRECTIONS].
        magnitude: Push magnitude in [N], for 100 ms at the top of the body.
        params: Robot parameters of the plant and the controller.
        settle: Time before the push in [s].
        watch: Time after the push's end in [s].
        plant: Plant name, a key of [`twip.plants.PLANTS`][twip.plants.PLANTS].
        plant_settings: Keyword arguments of the plant's constructor.

    Raises:
        ConfigError: If ``plant`` is not registered.
        ImportError: If the plant needs a missing optional package (MuJoCo).
    """
    params = params or RobotParams()
    sign, offset = DIRECTIONS[direction]
    push = Push((sign * magnitude, 0.0, 0.0), (0.0, offset, 2.0 * params.axle_to_com),
                settle, 0.1)
    controller = build_controller(case.controller, params, dict(case.settings))
    simulated = build_plant(plant, params, plant_settings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        log = run_closed_loop(
            simulated, controller, CommandReference.for_robot(params),
            settle + 0.1 + watch, pushes=(push,), initial_state=make_state(0.0),
        )
    fell = bool(log.fell)
    recovery = None if fell else recovery_times(log, [push])[0]
    normal = np.stack([log["n_r"], log["n_l"]])
    tangential = np.abs(np.stack([log["f_r"], log["f_l"]]))
    with np.errstate(divide="ignore", invalid="ignore"):
        # a wheel off the floor (n = 0, as MuJoCo's contacts can be for an instant)
        # carries no friction and has no ratio; friction without a normal force is inf
        ratio = np.where(normal > 0, tangential / normal,
                         np.where(tangential > 0, np.inf, np.nan))
    finite = ratio[~np.isnan(ratio)]
    max_ratio = float(np.max(finite)) if finite.size else math.nan
    return Trial(
        case=case.label, direction=direction, magnitude=float(magnitude),
        survived=(not fell) and recovery is not None, fell=fell, recovery_time=recovery,
        max_pitch=float(np.max(np.abs(log["phi"]))), max_friction_ratio=max_ratio,
        friction_violation=max_ratio > params.friction_coefficient * (1.0 + FRICTION_TOLERANCE),
        max_slip_speed=float(np.nanmax(log.slip)) if log.slip.size else 0.0,
        plant=plant,
    )


def _run(arguments: tuple[EnvelopeCase, str, float, str]) -> Trial:
    case, direction, magnitude, plant = arguments
    return run_trial(case, direction, magnitude, plant=plant)


def push_envelope(cases: Sequence[EnvelopeCase] = DEFAULT_CASES,
                  magnitudes: Sequence[float] = MAGNITUDES,
                  directions: Sequence[str] = tuple(DIRECTIONS),
                  workers: int | None = None,
                  plant: str = DEFAULT_PLANT) -> dict[str, Any]:
    """Run the sweep and return the report (trials and the largest push survived).

    Args:
        cases: Controllers to compare.
        magnitudes: Push magnitudes in [N].
        directions: Push directions (keys of [`DIRECTIONS`][twip.envelope.DIRECTIONS]).
        workers: Processes to use (default: the machine's cores).
        plant: Plant name, a key of [`twip.plants.PLANTS`][twip.plants.PLANTS].

    Raises:
        ConfigError: If ``plant`` is not registered.
    """
    if plant not in PLANTS:
        raise ConfigError(
            f"unknown plant {plant!r}; valid choices are: {', '.join(sorted(PLANTS))}"
        )
    jobs = [(case, d, m, plant) for case in cases for d in directions for m in magnitudes]
    start = time.perf_counter()
    workers = workers or os.cpu_count() or 1
    from tqdm.auto import tqdm

    bar = tqdm(total=len(jobs), desc=f"push-envelope ({plant})", unit="trial", disable=None,
               leave=False)
    with bar:
        if workers > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                trials = []
                for trial in pool.map(_run, jobs, chunksize=2):
                    trials.append(trial)
                    bar.update()
        else:
            trials = []
            for job in jobs:
                trials.append(_run(job))
                bar.update()
    largest: dict[str, dict[str, float | None]] = {}
    for case in cases:
        largest[case.label] = {}
        for d in directions:
            largest[case.label][d] = _largest_contiguous(
                [t for t in trials if t.case == case.label and t.direction == d])
    return {
        "benchmark": "push-envelope",
        "plant": plant,
        "magnitudes": list(magnitudes),
        "directions": list(directions),
        "cases": [case.label for case in cases],
        "trials": [t.__dict__ for t in trials],
        "largest_survived": largest,
        "wall_time_s": time.perf_counter() - start,
    }


def _largest_contiguous(trials: Sequence[Trial]) -> float | None:
    """Return the largest magnitude up to which every push of the sweep was survived."""
    best = None
    for trial in sorted(trials, key=lambda t: t.magnitude):
        if not trial.survived:
            break
        best = trial.magnitude
    return best


def markdown_table(report: dict[str, Any]) -> str:
    """Return the largest survived push per controller and direction as markdown."""
    directions = report["directions"]
    lines = ["| controller | " + " | ".join(f"{d} [N]" for d in directions)
             + " | recovery at 120 N forward [s] | friction violations |",
             "|---|" + "---:|" * len(directions) + "---:|---:|"]
    for case in report["cases"]:
        trials = [t for t in report["trials"] if t["case"] == case]
        cells = [report["largest_survived"][case][d] for d in directions]
        rec = next((t["recovery_time"] for t in trials
                    if t["direction"] == "forward" and t["magnitude"] == 120.0), None)
        violations = sum(t["friction_violation"] for t in trials if t["survived"])
        lines.append(f"| {case} | " + " | ".join("—" if c is None else f"{c:.0f}" for c in cells)
                     + f" | {'—' if rec is None else f'{rec:.2f}'} | {violations} |")
    return "\n".join(lines)
