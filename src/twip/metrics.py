"""Summary statistics of a closed-loop run (the content of ``summary.json``).

[`compute_metrics`][twip.metrics.compute_metrics] reduces a [`RunLog`][twip.closed_loop.RunLog] to
numbers: the
fall, the largest pitch, the recovery after each push, the RMS tracking errors, the
actuator and friction margins, the wheels' slip, the QP failures and the timing.
[`run_metadata`][twip.metrics.run_metadata] records what is needed to trust and reproduce it: the
configuration, the seed, the package version, the git commit and the solver versions.
All values are plain Python (float, int, bool, str, None, lists, dicts), ready for JSON.
"""

from __future__ import annotations

import importlib.metadata
import math
import platform
import re
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.closed_loop import SLIP_COLUMNS, RunLog
from twip.disturbances import Push

FloatArray = NDArray[np.float64]

#: Recovery thresholds: |φ| below this pitch in [rad] ...
RECOVERY_PITCH: float = 0.05
#: ... and |v| below this forward speed in [m/s] ...
RECOVERY_SPEED: float = 0.15
#: ... for at least this long in [s].
RECOVERY_HOLD: float = 0.5
#: Velocity-error windows around each change of the velocity reference: from this
#: long before [s] ...
TRANSIENT_BEFORE: float = 0.5
#: ... to this long after [s].
TRANSIENT_AFTER: float = 1.0
#: Packages whose versions are recorded (the QP solvers and the numerics).
RECORDED_PACKAGES: tuple[str, ...] = (
    "daqp",
    "osqp",
    "piqp",
    "clarabel",
    "quadprog",
    "numpy",
    "scipy",
    "mujoco",
    "twip-mpc",  # this package, by its distribution name
)


def _float(value: float) -> float | None:
    """Return ``value`` as a float, or None if it is NaN (JSON has no NaN)."""
    value = float(value)
    return value if math.isfinite(value) else None


def rms(values: FloatArray) -> float | None:
    """Return the root mean square of the finite entries, or None if there are none."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    return float(np.sqrt(np.mean(values**2)))


def _max_abs(values: FloatArray) -> float | None:
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    return float(np.max(np.abs(values))) if values.size else None


def recovery_times(
    log: RunLog,
    pushes: Sequence[Push],
    *,
    pitch: float = RECOVERY_PITCH,
    speed: float = RECOVERY_SPEED,
    hold: float = RECOVERY_HOLD,
) -> list[float | None]:
    r"""Return the recovery time after the end of each push, in [s].

    The robot has recovered at the first tick after the push's end from which
    $|\phi| <$ ``pitch`` and $|v| <$ ``speed`` hold for ``hold`` seconds. The
    search stops at the start of the next push; a hold cut short by the next push or
    by the end of the log counts if the conditions held until then.

    Args:
        log: The run's log.
        pushes: The pushes of the run (in any order).
        pitch: Pitch threshold in [rad].
        speed: Forward-speed threshold in [m/s].
        hold: Hold time in [s].

    Returns:
        One entry per push, in the order given: the time from the push's end to the
        recovery in [s], or None if the robot did not recover (or fell) before the
        next push or the end of the log.
    """
    t = log["t"]
    ok = (np.abs(log["phi"]) < pitch) & (np.abs(log["v"]) < speed)
    starts = sorted(p.start for p in pushes)
    out: list[float | None] = []
    end_of_log = float(t[-1]) if len(t) else 0.0
    for push in pushes:
        later = [s for s in starts if s >= push.end]
        horizon = min(later) if later else math.inf
        candidates = np.flatnonzero((t >= push.end - 1e-9) & (t < horizon))
        found: float | None = None
        # a tick i recovers if every tick in [t_i, min(t_i + hold, horizon, end)] is ok
        bad = np.flatnonzero(~ok)
        for i in candidates:
            if not ok[i]:
                continue
            until = min(t[i] + hold, horizon, end_of_log)
            next_bad = bad[bad > i]
            if next_bad.size == 0 or t[next_bad[0]] > until + 1e-9:
                found = float(t[i] - push.end)
                break
        out.append(max(found, 0.0) if found is not None else None)
    return out


def velocity_change_times(log: RunLog, tolerance: float = 1e-9) -> FloatArray:
    """Return the times in [s] at which the forward-velocity reference changes."""
    v_ref = log["v_ref"]
    changed = np.flatnonzero(np.abs(np.diff(v_ref)) > tolerance) + 1
    return log["t"][changed]


def steady_velocity_mask(
    log: RunLog, before: float = TRANSIENT_BEFORE, after: float = TRANSIENT_AFTER
) -> NDArray[np.bool_]:
    """Return the rows outside ``[t_c − before, t_c + after]`` of every reference change t_c."""
    t = log["t"]
    mask = np.ones(len(t), dtype=bool)
    for t_c in velocity_change_times(log):
        mask &= ~((t >= t_c - before) & (t <= t_c + after))
    return mask


def compute_metrics(log: RunLog, pushes: Sequence[Push] = (),
                    thresholds: Mapping[str, float] | None = None) -> dict[str, Any]:
    r"""Return the run's summary statistics as a JSON-ready dict.

    ``thresholds`` are the recovery's (``pitch`` [rad], ``speed`` [m/s], ``hold`` [s]:
    keyword arguments of [`recovery_times`][twip.metrics.recovery_times], e.g. a robot's
    [`Tuning.recovery_thresholds`][twip.tuning.Tuning.recovery_thresholds]); None: the
    paper robot's, [`RECOVERY_PITCH`][twip.metrics.RECOVERY_PITCH],
    [`RECOVERY_SPEED`][twip.metrics.RECOVERY_SPEED], [`RECOVERY_HOLD`][twip.metrics.RECOVERY_HOLD].

    Keys (units in the names' docs): ``fell``, ``fall_time`` [s], ``fall_reason``,
    ``simulated_time`` [s], ``max_abs_pitch`` [rad], ``recovery_times`` [s] (one per
    push that started within the log, in start order; None if never),
    ``max_recovery_time`` [s], ``rms_velocity_error`` [m/s],
    ``rms_velocity_error_steady`` [m/s] (outside 0.5 s before to 1 s after each
    change of the velocity reference), ``rms_yaw_rate_error`` [rad/s],
    ``rms_yaw_error`` [rad], ``rms_path_error`` [m] and ``max_path_error`` [m]
    (distance to the path; None without a path), ``max_abs_torque`` [N·m],
    ``max_motor_speed`` [rad/s] ($|\dot\theta_j - \dot\phi|$),
    ``max_friction_ratio`` ($|f_j|/n_j$), ``max_slip_speed`` [m/s] (largest
    slip speed of a wheel's contact; 0 on the rolling model, None if the log has no
    slip columns), ``qp_failures`` (ticks whose
    optimization failed), ``fallback_ticks``, ``step_time_median_us`` and
    ``step_time_p99_us`` [µs] (build + solve), ``wall_time`` [s] and
    ``real_time_factor`` (simulated over wall time; > 1 is faster than real time),
    ``error`` (why the run ended early other than by a fall, or None),
    ``measurement_rejected_ticks`` (ticks whose measurement was non-finite and held),
    ``airborne_ticks`` (ticks with a wheel off the ground) and ``lift_off_events``
    (times a wheel left the ground).
    """
    phi = log["phi"]
    controlled = np.isfinite(log["tau_r"])  # the fall row has no control
    motor = np.concatenate(
        [np.abs(log["dtheta_r"] - log["dphi"]), np.abs(log["dtheta_l"] - log["dphi"])]
    )
    tangential = np.concatenate([log["f_r"], log["f_l"]])
    normal = np.concatenate([log["n_r"], log["n_l"]])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(normal > 0.0, np.abs(tangential) / normal, np.nan)
    step_time = (log["build_time_us"] + log["solve_time_us"])[controlled]
    step_time = step_time[np.isfinite(step_time)]
    t_end = float(log["t"][-1]) if len(log) else 0.0
    pushes = [p for p in pushes if p.start <= t_end]
    recoveries = recovery_times(log, pushes, **dict(thresholds or {}))
    finite_recoveries = [r for r in recoveries if r is not None]
    steady = steady_velocity_mask(log)
    path_error = log["path_error"]
    simulated = log.simulated_time
    has_slip = all(name in log.columns for name in SLIP_COLUMNS)
    slip = np.concatenate([log[name] for name in SLIP_COLUMNS]) if has_slip else np.zeros(0)
    contact = np.stack([log["contact_r"], log["contact_l"]])
    airborne = np.any(contact == 0.0, axis=0)
    return {
        "fell": bool(log.fell),
        "fall_time": log.fall_time,
        "fall_reason": log.fall_reason,
        "simulated_time": simulated,
        "max_abs_pitch": _max_abs(phi),
        "recovery_times": recoveries,
        "max_recovery_time": max(finite_recoveries) if finite_recoveries else None,
        "rms_velocity_error": rms(log["v"] - log["v_ref"]),
        "rms_velocity_error_steady": rms((log["v"] - log["v_ref"])[steady]),
        "rms_yaw_rate_error": rms(log["dpsi"] - log["dpsi_ref"]),
        "rms_yaw_error": rms(log["psi"] - log["psi_ref"]),
        "rms_path_error": rms(path_error),
        "max_path_error": _max_abs(path_error),
        "max_abs_torque": _max_abs(np.concatenate([log["tau_r"], log["tau_l"]])),
        "max_motor_speed": _max_abs(motor),
        "max_friction_ratio": _max_abs(ratio),
        "max_slip_speed": _max_abs(slip) if has_slip else None,
        "qp_failures": int(np.sum(log["qp_success"][controlled] == 0.0)),
        "fallback_ticks": int(np.sum(log["fallback"][controlled] == 1.0)),
        "step_time_median_us": _float(np.median(step_time)) if step_time.size else None,
        "step_time_p99_us": _float(np.percentile(step_time, 99)) if step_time.size else None,
        "wall_time": float(log.wall_time),
        "error": log.error,
        "measurement_rejected_ticks": int(np.nansum(log["measurement_rejected"])),
        "airborne_ticks": int(np.sum(airborne)),
        "lift_off_events": int(np.sum(airborne[1:] & ~airborne[:-1])) + int(airborne[:1].sum()),
        "real_time_factor": simulated / log.wall_time if log.wall_time > 0 else None,
    }


def git_commit(directory: str | Path | None = None) -> str | None:
    """Return the git commit of the source tree holding ``directory``, or None."""
    directory = Path(directory) if directory is not None else Path(__file__).resolve().parent
    try:
        result = subprocess.run(
            ["git", "-C", str(directory), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = result.stdout.strip()
    return commit if result.returncode == 0 and commit else None


def package_versions(names: Sequence[str] = RECORDED_PACKAGES) -> dict[str, str]:
    """Return the installed version of each package in ``names`` (missing ones left out)."""
    out: dict[str, str] = {}
    for name in names:
        try:
            distribution = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            continue
        version = _header_version(distribution)
        out[name] = version if version is not None else distribution.version
    return out


def _header_version(distribution: importlib.metadata.Distribution) -> str | None:
    """Return the ``Version:`` of a distribution's metadata header, or None if not found.

    The header's line, read without parsing the whole file as e-mail (which
    ``Distribution.version`` does: ten times slower, and a run records a dozen).
    """
    text = (distribution.read_text("METADATA") or distribution.read_text("PKG-INFO")
            or distribution.read_text(""))
    if not text:
        return None
    header = text.split("\n\n", 1)[0]
    match = re.search(r"^Version:[ \t]*(\S.*?)\s*$", header, re.MULTILINE)
    return match.group(1) if match else None


def run_metadata(
    config: Mapping[str, Any], seed: int, *, plant: str | None = None
) -> dict[str, Any]:
    """Return the metadata of a run: configuration, seed, plant and software versions.

    Args:
        config: The full run configuration (what ``config.toml`` holds).
        seed: The random seed of the run.
        plant: Name of the plant; None to read it from ``config["scenario"]["plant"]``
            (``"builtin"`` if absent).
    """
    from twip import __version__

    if plant is None:
        scenario = config.get("scenario", {})
        plant = scenario.get("plant", "builtin") if isinstance(scenario, Mapping) else "builtin"
    return {
        "config": dict(config),
        "seed": int(seed),
        "plant": plant,
        "twip_version": __version__,
        "git_commit": git_commit(),
        "python_version": platform.python_version(),
        "package_versions": package_versions(),
    }


def build_summary(
    log: RunLog,
    pushes: Sequence[Push],
    config: Mapping[str, Any],
    seed: int,
    *,
    scenario: str = "",
    plant: str | None = None,
) -> dict[str, Any]:
    """Return the content of ``summary.json``: metrics, pushes and metadata.

    ``plant`` is the plant's name (see [`run_metadata`][twip.metrics.run_metadata]); it is written
    at the top
    level and in the metadata. The recovery thresholds are the tuning of the robot of
    ``config`` (its ``[robot]`` table and ``[scenario]``'s ``tuning``; see
    [`config_tuning`][twip.tuning.config_tuning]).
    """
    from twip.tuning import config_tuning

    metadata = run_metadata(config, seed, plant=plant)
    thresholds = config_tuning(config).recovery_thresholds()
    return {
        "scenario": scenario,
        "controller": log.controller,
        "plant": metadata["plant"],
        "metrics": {**compute_metrics(log, pushes, thresholds), **compute_loop_metrics(log)},
        "pushes": [
            {
                "start": p.start,
                "duration": p.duration,
                "force": list(p.force),
                "point": list(p.point),
            }
            for p in pushes
        ],
        "metadata": metadata,
    }


def compute_loop_metrics(log: RunLog) -> dict[str, Any]:
    """Return the loop statistics of a run from its ``lateness_us`` column.

    Keys: ``loop_rate_hz`` (ticks per wall second), ``lateness_median_us`` and
    ``lateness_p99_us`` (jitter of the tick start times, [µs]), ``lateness_max_us``
    [µs], and ``deadline_misses`` (ticks later than
    [`twip.realtime.MISS_FRACTION`][twip.realtime.MISS_FRACTION] of the period). In simulated time
    (no wall
    clock) every lateness is 0; a log without the column gives None and 0 misses.
    """
    from twip.realtime import loop_statistics

    if "lateness_us" not in log.columns:
        return loop_statistics([], log.control_period, log.wall_time)
    return loop_statistics(1e-6 * np.asarray(log["lateness_us"], dtype=np.float64),
                           log.control_period, log.wall_time)
