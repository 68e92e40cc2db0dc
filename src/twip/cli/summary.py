"""The end-of-run table of ``twip run`` and the summary.json entries of the robot."""

from __future__ import annotations

from typing import Any, TextIO

from twip.scenarios import ScenarioRun


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g} {unit}".rstrip()
    return f"{value} {unit}".rstrip()


def run_limits(params: Any) -> dict[str, float]:
    """Return the bounds of a run's constrained quantities (``summary.json["limits"]``).

    ``max_torque`` τ_max in [N·m], ``max_motor_speed`` ω_max in [rad/s],
    ``friction_coefficient`` μ_s (bound of |f|/n).
    """
    return {
        "max_torque": float(params.max_torque),
        "max_motor_speed": float(params.max_motor_speed),
        "friction_coefficient": float(params.friction_coefficient),
    }


def _against(value: Any, bound: float | None, unit: str, *, bound_name: str = "limit",
             exceeded: str = "") -> str:
    """Format ``value`` with its bound, and flag a value above the bound."""
    text = _fmt(value, unit)
    if bound is None or not isinstance(value, float):
        return text
    text += f" (of {bound_name} {_fmt(float(bound), unit)}"
    if value > bound * (1.0 + 1e-9):
        text += f"; EXCEEDED{': ' + exceeded if exceeded else ''}"
    return text + ")"


def format_summary(summary: dict[str, Any]) -> str:
    """Return the end-of-run table of the main metrics."""
    m = summary["metrics"]
    limits = summary.get("limits", {})
    friction_note = ("a real contact would slip" if summary.get("plant", "builtin") == "builtin"
                     else "the wheels slip")
    recoveries = m["recovery_times"]
    recovery_text = (
        ", ".join("—" if r is None else f"{r:.2f}" for r in recoveries) + " s"
        if recoveries
        else "—"
    )
    rows = [
        ("fell", _fmt(m["fell"]) + (f" at t = {m['fall_time']:.2f} s" if m["fell"] else "")),
        ("max |pitch|", _fmt(m["max_abs_pitch"], "rad")),
        ("recovery after each push", recovery_text),
        ("RMS velocity error", _fmt(m["rms_velocity_error"], "m/s")),
        ("  outside step transients", _fmt(m["rms_velocity_error_steady"], "m/s")),
        ("RMS yaw-rate error", _fmt(m["rms_yaw_rate_error"], "rad/s")),
        ("RMS yaw error", _fmt(m["rms_yaw_error"], "rad")),
        ("RMS / max path error",
         f"{_fmt(m['rms_path_error'], 'm')} / {_fmt(m['max_path_error'], 'm')}"),
        ("max |torque|", _against(m["max_abs_torque"], limits.get("max_torque"), "N·m")),
        ("max motor speed", _against(m["max_motor_speed"], limits.get("max_motor_speed"),
                                     "rad/s")),
        ("max friction ratio |f|/n", _against(m["max_friction_ratio"],
                                              limits.get("friction_coefficient"), "",
                                              bound_name="μ_s", exceeded=friction_note)),
        ("max wheel slip speed", _fmt(m.get("max_slip_speed"), "m/s")),
        ("QP failures / fallback ticks", f"{m['qp_failures']} / {m['fallback_ticks']}"),
        ("step time median / p99", f"{_fmt(m['step_time_median_us'], 'µs')} / "
                                   f"{_fmt(m['step_time_p99_us'], 'µs')}"),
        ("wall time", f"{_fmt(m['wall_time'], 's')} ({_fmt(m['real_time_factor'])}× real time)"),
    ]
    rows.extend(loop_summary_rows(m))
    width = max(len(name) for name, _ in rows)
    header = (
        f"{summary['scenario']} with {summary['controller']} on the "
        f"{summary.get('plant', 'builtin')} plant: {m['simulated_time']:.2f} s simulated"
    )
    return "\n".join([header, *(f"  {name:<{width}}  {value}" for name, value in rows)])


def loop_summary_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """Rows of the loop statistics for :func:`format_summary`, for runs on a wall clock."""
    if not m.get("lateness_max_us"):  # simulated time: every lateness is 0
        return []
    return [
        ("loop rate", _fmt(m.get("loop_rate_hz"), "Hz", 5)),
        ("tick lateness median / p99",
         f"{_fmt(m.get('lateness_median_us'), 'µs')} / {_fmt(m.get('lateness_p99_us'), 'µs')}"
         f" (max {_fmt(m.get('lateness_max_us'), 'µs')})"),
        ("missed deadlines", f"{m.get('deadline_misses', 0)}"),
    ]


def robot_summary(run: ScenarioRun) -> dict[str, Any]:
    """Return the summary.json entries of the robot: push scale, contact losses."""
    entry: dict[str, Any] = {
        "push_scale": run.push_scale,
        "push_scaling": bool(run.scenario.scale_pushes),
        "robot_mass": run.params.total_mass,
    }
    model = run.scenario.plant_settings.get(run.scenario.plant, {}).get("model")
    if model is not None:
        entry["robot_model"] = str(model)
    sensing = getattr(run, "sensing", None)
    if sensing is not None and hasattr(sensing, "summary"):
        entry["contact"] = sensing.summary()
    return entry


def write_robot_lines(run: ScenarioRun, summary: dict[str, Any], out: TextIO) -> None:
    """Print the push scale (when not 1) and the contact losses of the run."""
    if run.push_scale != 1.0:
        out.write(f"pushes scaled by {run.push_scale:.4g} (robot weight / the paper's robot's; "
                  "--no-push-scaling keeps them)\n")
    contact = summary.get("contact")
    if contact:
        out.write(f"wheel contact lost: {contact['events']} time(s), {contact['airborne_ticks']} "
                  "tick(s) with a wheel off the ground\n")
