"""The end-of-run table of ``twip run`` and the summary.json entries of the robot."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TextIO

from twip.scenarios import ScenarioRun

#: Reference kinds whose yaw reference is not commanded: pure pursuit starts it at the
#: measured yaw each tick, so the yaw error is round-off (the path error applies).
UNCOMMANDED_YAW: frozenset[str] = frozenset({"path-feedback"})


#: Magnitude below which a summary value is printed as 0: round-off (an RMS yaw error
#: of 1e-17 rad when nothing turns the robot).
ROUND_OFF: float = 1e-12


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    """Format a summary value: ``digits`` significant digits, no exponent in 10⁻¹²..10⁹."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if abs(value) < ROUND_OFF:
            return f"0 {unit}".rstrip()
        if 10.0**digits <= abs(value) < 1e9:
            return f"{value:.0f} {unit}".rstrip()
        return f"{value:.{digits}g} {unit}".rstrip()
    return f"{value} {unit}".rstrip()


def format_duration_us(value: float | None) -> str:
    """Format a duration given in [µs] in µs, ms or s: ``31.2 µs``, ``12.2 ms``, ``1.5 s``."""
    if value is None:
        return "—"
    if abs(value) >= 1e6:
        return _fmt(value / 1e6, "s")
    if abs(value) >= 1e3:
        return _fmt(value / 1e3, "ms")
    return _fmt(float(value), "µs")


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


def _config(summary: dict[str, Any]) -> dict[str, Any]:
    """Return the run's config document (``[scenario]``, ``[robot]``), or an empty dict."""
    config = summary.get("metadata", {}).get("config")
    return config if isinstance(config, dict) else {}


def _controller_settings(summary: dict[str, Any]) -> dict[str, Any] | None:
    """Return the resolved settings of the run's controller, or None if not recorded."""
    settings = _config(summary).get("scenario", {}).get("controller_settings", {})
    entry = settings.get(summary.get("controller"))
    return entry if isinstance(entry, dict) else None


def robot_label(summary: dict[str, Any]) -> str:
    """Return the robot of a run, with its mass: the summary's ``robot`` row.

    The model file (``--model``) or the robot file (``--robot``) by name; else "the
    paper's" when every parameter is the default, or "custom".
    """
    from twip.params import ROBOT_TABLE, RobotParams

    source = summary.get("robot_model") or summary.get("robot_file")
    robot = _config(summary).get(ROBOT_TABLE)
    if source:
        label = Path(str(source)).name
    elif robot is None or robot == RobotParams().to_dict():
        label = "the paper's"
    else:
        label = "custom"
    mass = summary.get("robot_mass")
    return f"{label} ({mass:.3g} kg)" if isinstance(mass, float | int) else label


def format_header(summary: dict[str, Any]) -> str:
    """Return the summary's first line: scenario, controller and its QP solver, plant."""
    m = summary["metrics"]
    settings = _controller_settings(summary) or {}
    solver = f" (QP solver {settings['solver']})" if settings.get("solver") else ""
    return (
        f"{summary['scenario']} with {summary['controller']}{solver} on the "
        f"{summary.get('plant', 'builtin')} plant: {m['simulated_time']:.2f} s simulated"
    )


def applicable_rows(summary: dict[str, Any]) -> set[str]:
    """Return the names of the optional summary rows that apply to this run.

    ``recovery`` (the run had pushes), ``steady velocity`` (step transients were left
    out), ``yaw`` (the yaw is commanded, see `UNCOMMANDED_YAW`), ``path`` (a path to
    follow), ``slip`` (a plant whose wheels can slip: not the built-in rolling model),
    ``qp`` (the controller solves a QP: it has a ``solver`` setting; unknown settings keep
    the row).
    """
    m = summary["metrics"]
    kind = _config(summary).get("scenario", {}).get("reference", {}).get("kind")
    settings = _controller_settings(summary)
    rows = set()
    if m.get("recovery_times"):
        rows.add("recovery")
    steady = m.get("rms_velocity_error_steady")
    if steady is not None and steady != m.get("rms_velocity_error"):
        rows.add("steady velocity")
    if kind not in UNCOMMANDED_YAW:
        rows.add("yaw")
    if m.get("rms_path_error") is not None or m.get("max_path_error") is not None:
        rows.add("path")
    if m.get("max_slip_speed") is not None and summary.get("plant", "builtin") != "builtin":
        rows.add("slip")
    if settings is None or settings.get("solver"):
        rows.add("qp")
    return rows


def format_summary(summary: dict[str, Any]) -> str:
    """Return the end-of-run table: the header, the robot, the main metrics.

    Rows that do not apply to the run are left out.

    See `applicable_rows` for which rows are optional.
    """
    m = summary["metrics"]
    limits = summary.get("limits", {})
    applies = applicable_rows(summary)
    friction_note = ("a real contact would slip" if summary.get("plant", "builtin") == "builtin"
                     else "the wheels slip")
    recovery_text = ", ".join("—" if r is None else f"{r:.2f}"
                              for r in m["recovery_times"]) + " s"
    optional: list[tuple[str, str, str]] = [
        ("recovery", "recovery after each push", recovery_text),
        ("steady velocity", "  outside step transients",
         _fmt(m["rms_velocity_error_steady"], "m/s")),
        ("yaw", "RMS yaw error", _fmt(m["rms_yaw_error"], "rad")),
        ("path", "RMS / max path error",
         f"{_fmt(m['rms_path_error'], 'm')} / {_fmt(m['max_path_error'], 'm')}"),
        ("slip", "max wheel slip speed", _fmt(m.get("max_slip_speed"), "m/s")),
        ("qp", "QP failures / fallback ticks", f"{m['qp_failures']} / {m['fallback_ticks']}"),
    ]
    row = {key: (name, value) for key, name, value in optional if key in applies}
    rows = [
        ("robot", robot_label(summary)),
        ("fell", _fmt(m["fell"]) + (f" at t = {m['fall_time']:.2f} s" if m["fell"] else "")),
        ("max |pitch|", _fmt(m["max_abs_pitch"], "rad")),
        row.get("recovery"),
        ("RMS velocity error", _fmt(m["rms_velocity_error"], "m/s")),
        row.get("steady velocity"),
        ("RMS yaw-rate error", _fmt(m["rms_yaw_rate_error"], "rad/s")),
        row.get("yaw"),
        row.get("path"),
        ("max |torque|", _against(m["max_abs_torque"], limits.get("max_torque"), "N·m")),
        ("max motor speed", _against(m["max_motor_speed"], limits.get("max_motor_speed"),
                                     "rad/s")),
        ("max friction ratio |f|/n", _against(m["max_friction_ratio"],
                                              limits.get("friction_coefficient"), "",
                                              bound_name="μ_s", exceeded=friction_note)),
        row.get("slip"),
        row.get("qp"),
        ("step time median / p99", f"{format_duration_us(m['step_time_median_us'])} / "
                                   f"{format_duration_us(m['step_time_p99_us'])}"),
        ("wall time", f"{_fmt(m['wall_time'], 's')} ({_fmt(m['real_time_factor'])}× real time)"),
        *loop_summary_rows(m),
    ]
    shown = [r for r in rows if r is not None]
    width = max(len(name) for name, _ in shown)
    return "\n".join([format_header(summary),
                      *(f"  {name:<{width}}  {value}" for name, value in shown)])


def loop_summary_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """Rows of the loop statistics in the summary table, for runs on a wall clock."""
    if not m.get("lateness_max_us"):  # simulated time: every lateness is 0
        return []
    return [
        ("loop rate", _fmt(m.get("loop_rate_hz"), "Hz", 5)),
        ("tick lateness median / p99",
         f"{format_duration_us(m.get('lateness_median_us'))} / "
         f"{format_duration_us(m.get('lateness_p99_us'))}"
         f" (max {format_duration_us(m.get('lateness_max_us'))})"),
        ("missed deadlines", f"{m.get('deadline_misses', 0)}"),
    ]


def robot_summary(run: ScenarioRun) -> dict[str, Any]:
    """Return the summary.json entries of the robot: push scale, contact losses, airborne drive."""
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
    actuation = getattr(run, "actuation", None)
    if actuation is not None and hasattr(actuation, "summary"):
        entry["airborne_drive"] = actuation.summary()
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
    drive = summary.get("airborne_drive")
    if drive and drive["replaced"]:
        out.write(f"airborne wheel kept near its rolling rate on {drive['replaced']} "
                  "wheel-tick(s)\n")
