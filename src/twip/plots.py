"""Figures of a run, laid out like the paper's: the only module that imports matplotlib.

- [`plot_time_series`][twip.plots.plot_time_series]: Fig. 2/4/6, stacked panels sharing the time
  axis: pitch
  (reference vs actual), yaw angle or yaw rate (reference vs actual), forward velocity
  (reference vs actual) and the commanded torques, the push windows shaded on every
  panel (the darker the shade, the larger the force; the magnitude is written above).
- [`plot_path`][twip.plots.plot_path]: Fig. 5, the reference and actual paths in the x–y plane with
  equal
  axes, and the robot's top-view outline (wheels, axle, heading arrow) at a few instants.
- [`save_animation`][twip.plots.save_animation]: a GIF with a side view (pitch) and a top view (x–y,
  heading),
  subsampled to at most [`MAX_FRAMES`][twip.plots.MAX_FRAMES] frames so that it renders quickly.
- the benchmarks' figures and the plant comparison of ``twip compare-plants`` are in
  [`twip.plots_bench`][twip.plots_bench] (through this module's matplotlib).

matplotlib (with pillow for the GIF) is the optional extra ``twip-mpc[plots]``; the Agg
backend is selected, so everything runs headless.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from twip.closed_loop import RunLog
from twip.disturbances import Push
from twip.params import RobotParams
from twip.paths import ArcPath

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from twip.scenarios import Scenario

#: Most frames of an animation.
MAX_FRAMES: int = 200
#: Highest frame rate of an animation in [frames/s] (playback is at real time).
MAX_FPS: float = 20.0
#: Colours of the reference and the actual traces, and of the pushes.
REFERENCE_STYLE: dict[str, Any] = {"color": "0.15", "linestyle": "--", "linewidth": 1.2}
ACTUAL_COLOR: str = "tab:blue"
PUSH_COLOR: str = "tab:red"


def yaw_panel(scenario: Scenario) -> str:
    """Return ``"rate"`` (Fig. 4) if ``scenario`` commands a varying yaw rate, else ``"angle"``."""
    reference = scenario.reference
    if reference.kind == "command" and any(v != 0.0 for v in reference.yaw_rate.values):
        return "rate"
    return "angle"


def _pyplot() -> Any:
    """Import pyplot on the Agg backend, or raise an ImportError naming the extra."""
    try:
        import matplotlib
    except ImportError as exc:
        raise ImportError(
            'twip.plots needs matplotlib: pip install "twip-mpc[plots]"'
        ) from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _write(fig: Figure, target: Path, dpi: int = 120) -> Path:
    """Save ``fig`` as ``target`` (PNG at ``dpi``), close it and return ``target``."""
    fig.savefig(target, dpi=dpi)
    _pyplot().close(fig)
    return target


def check_matplotlib() -> None:
    """Raise an ImportError naming the extra ``twip-mpc[plots]`` if matplotlib is missing.

    For a command that draws a figure at the end of its work to refuse before it starts.
    """
    _pyplot()


def _shade_pushes(axes: Sequence[Axes], pushes: Sequence[Push], label_axis: Axes) -> None:
    """Shade each push window on every axis; alpha grows with the force magnitude."""
    if not pushes:
        return
    magnitudes = [float(np.linalg.norm(p.force)) for p in pushes]
    largest = max(magnitudes) or 1.0
    for push, magnitude in zip(pushes, magnitudes, strict=True):
        alpha = 0.12 + 0.33 * magnitude / largest
        for ax in axes:
            ax.axvspan(push.start, push.end, color=PUSH_COLOR, alpha=alpha, linewidth=0)
        sign = "+" if push.force[0] >= 0.0 else "−"
        label_axis.annotate(
            f"{sign}{magnitude:.0f} N",
            xy=(0.5 * (push.start + push.end), 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(0, 2),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=7,
            color=PUSH_COLOR,
        )


def _push_legend_handle() -> Any:
    from matplotlib.patches import Patch

    return Patch(color=PUSH_COLOR, alpha=0.4, label="push (darker = larger |F|; + forward)")


def _reference_and_actual(ax: Axes, t: np.ndarray, reference: np.ndarray | None,
                          actual: np.ndarray, ylabel: str, names: tuple[str, str]) -> None:
    if reference is not None and np.any(np.isfinite(reference)):
        ax.plot(t, reference, label=names[0], **REFERENCE_STYLE)
    ax.plot(t, actual, color=ACTUAL_COLOR, linewidth=1.4, label=names[1])
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def plot_time_series(
    log: RunLog,
    pushes: Sequence[Push] = (),
    *,
    yaw: str = "angle",
    max_torque: float | None = None,
    title: str | None = None,
) -> Figure:
    """Return the paper's Fig. 2/4/6 layout for a run.

    Args:
        log: The run's log.
        pushes: Pushes to shade.
        yaw: ``"angle"`` (Fig. 2, 6) or ``"rate"`` (Fig. 4) for the second panel.
        max_torque: Torque limit in [N·m] drawn as dotted lines, or None.
        title: Figure title.
    """
    plt = _pyplot()
    if yaw not in ("angle", "rate"):
        raise ValueError(f"yaw = {yaw!r}: expected 'angle' or 'rate'")
    t = log["t"]
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8.0, 8.5), constrained_layout=True)
    ax_pitch, ax_yaw, ax_v, ax_tau = axes
    _reference_and_actual(
        ax_pitch, t, log["phi_ref"], log["phi"], r"pitch $\phi$ [rad]",
        (r"reference $\phi_{ref}$", r"actual $\phi$"),
    )
    if yaw == "angle":
        _reference_and_actual(
            ax_yaw, t, log["psi_ref"], log["psi"], r"yaw $\psi$ [rad]",
            (r"reference $\psi_{ref}$", r"actual $\psi$"),
        )
        heading = log["path_heading"]
        if np.any(np.isfinite(heading)):
            ax_yaw.plot(t, heading, color="tab:green", linestyle=":", linewidth=1.2,
                        label="path heading at closest point")
    else:
        _reference_and_actual(
            ax_yaw, t, log["dpsi_ref"], log["dpsi"], r"yaw rate $\dot\psi$ [rad/s]",
            (r"reference $\dot\psi_{ref}$", r"actual $\dot\psi$"),
        )
    _reference_and_actual(
        ax_v, t, log["v_ref"], log["v"], r"forward velocity $v$ [m/s]",
        (r"reference $v_{ref}$", r"actual $v$ (axle midpoint)"),
    )
    ax_tau.plot(t, log["tau_r"], color="tab:orange", linewidth=1.1, label=r"$\tau_r$ (right)")
    ax_tau.plot(t, log["tau_l"], color="tab:purple", linewidth=1.1, label=r"$\tau_l$ (left)",
                alpha=0.8)
    if max_torque is not None:
        for bound in (max_torque, -max_torque):
            ax_tau.axhline(bound, color="0.4", linestyle=":", linewidth=1.0)
        ax_tau.text(0.005, max_torque, r" $\pm\tau_{max}$", va="top", fontsize=7, color="0.3",
                    transform=ax_tau.get_yaxis_transform())
    ax_tau.set_ylabel(r"commanded torque $\tau$ [N·m]")
    ax_tau.set_xlabel("time t [s]")
    ax_tau.grid(True, alpha=0.3)
    _shade_pushes(axes, pushes, ax_pitch)
    if log.fell and log.fall_time is not None:
        for ax in axes:
            ax.axvline(log.fall_time, color="k", linewidth=1.5)
        ax_pitch.text(log.fall_time, 0.0, " fell", color="k", fontsize=8)
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        if ax is ax_pitch and pushes:
            handles.append(_push_legend_handle())
            labels.append(handles[-1].get_label())
        ax.legend(handles, labels, loc="upper right", fontsize=7, framealpha=0.85)
    if len(t):
        ax_tau.set_xlim(t[0], max(t[-1], log.duration))
    if title:
        fig.suptitle(title)
    return fig


def _robot_outline(ax: Axes, x: float, y: float, psi: float, params: RobotParams,
                   color: str = "k", alpha: float = 1.0) -> list[Any]:
    """Draw the top view of the robot: two wheels, the axle and a heading arrow."""
    from matplotlib.patches import FancyArrow, Polygon

    forward = np.array([math.cos(psi), math.sin(psi)])
    left = np.array([-math.sin(psi), math.cos(psi)])
    centre = np.array([x, y])
    half_w = 0.5 * params.wheel_distance
    R, thickness = params.wheel_radius, 0.04
    artists: list[Any] = []
    for side in (1.0, -1.0):
        c = centre + side * half_w * left
        corners = [
            c + R * forward + 0.5 * thickness * left,
            c - R * forward + 0.5 * thickness * left,
            c - R * forward - 0.5 * thickness * left,
            c + R * forward - 0.5 * thickness * left,
        ]
        artists.append(ax.add_patch(Polygon(corners, closed=True, color=color, alpha=alpha)))
    a, b = centre + half_w * left, centre - half_w * left
    artists.extend(ax.plot([a[0], b[0]], [a[1], b[1]], color=color, alpha=alpha, linewidth=1.5))
    length = 0.3
    artists.append(
        ax.add_patch(
            FancyArrow(x, y, length * forward[0], length * forward[1], width=0.015,
                       head_width=0.08, head_length=0.08, length_includes_head=True,
                       color=color, alpha=alpha)
        )
    )
    return artists


def plot_path(
    log: RunLog,
    path: ArcPath | None,
    params: RobotParams | None = None,
    *,
    snapshots: int = 6,
    title: str | None = None,
) -> Figure:
    """Return the paper's Fig. 5 layout: reference and actual paths with robot outlines.

    Args:
        log: The run's log.
        path: The reference path, or None to draw the actual path alone.
        params: Robot dimensions for the outlines (the defaults if None).
        snapshots: Number of instants at which the robot's outline is drawn.
        title: Figure title.
    """
    plt = _pyplot()
    params = params if params is not None else RobotParams()
    fig, ax = plt.subplots(figsize=(8.0, 5.5), constrained_layout=True)
    if path is not None:
        points = path.polyline()
        ax.plot(points[:, 0], points[:, 1], label="reference path", **REFERENCE_STYLE)
        for junction in path.junctions:
            jx, jy, _ = path.pose(junction)
            ax.plot(float(jx), float(jy), marker="o", color="0.3", markersize=3)
    ax.plot(log["x"], log["y"], color=ACTUAL_COLOR, linewidth=1.6,
            label="actual path (axle midpoint)")
    t = log["t"]
    if len(t) and snapshots > 0:
        for i in np.linspace(0, len(t) - 1, snapshots).round().astype(int):
            _robot_outline(ax, log["x"][i], log["y"][i], log["psi"][i], params, color="0.2",
                           alpha=0.75)
            ax.annotate(f"t = {t[i]:.1f} s", (log["x"][i], log["y"][i]), xytext=(6, -12),
                        textcoords="offset points", fontsize=7, color="0.2")
    ax.plot([], [], color="0.2", linewidth=3, label="robot outline (wheels, axle, heading)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return fig


def save_animation(
    log: RunLog,
    out: str | Path,
    params: RobotParams | None = None,
    path: ArcPath | None = None,
    *,
    max_frames: int = MAX_FRAMES,
    dpi: int = 80,
    pushes: Sequence[Push] = (),
    fps: float = MAX_FPS,
) -> Path:
    """Write a GIF or MP4 of the run: side view (pitch) and top view (x–y, heading).

    The playback runs at real time with at most ``max_frames`` frames and at most
    ``fps`` frames per second; each frame carries the time stamp, and a red arrow
    shows each push while it acts (at its point on the body, its length growing with
    the force).

    Args:
        log: The run's log.
        out: Output file: ``.gif`` (Pillow) or ``.mp4`` (needs imageio-ffmpeg:
            ``pip install "twip-mpc[video]"``).
        params: Robot dimensions (the defaults if None).
        path: Reference path drawn in the top view, or None.
        max_frames: Most frames.
        dpi: Resolution of the frames in dots per inch (80: 720 × 336 pixels).
        pushes: The run's pushes (their points on the body); without them the arrow
            is drawn at the top of the body from the logged push force.
        fps: Highest frame rate in [frames/s].

    Returns:
        The path of the written file.
    """
    plt = _pyplot()
    from matplotlib.animation import PillowWriter

    params = params if params is not None else RobotParams()
    out = Path(out)
    t = log["t"]
    if len(t) == 0:
        raise ValueError("cannot animate an empty log")
    step = max(1, math.ceil(len(t) / max_frames), round(1.0 / (fps * log.control_period)))
    frames = np.arange(0, len(t), step)
    fig, (ax_side, ax_top) = plt.subplots(1, 2, figsize=(9.0, 4.2), dpi=dpi)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.9, wspace=0.25)
    scene = _AnimationScene(ax_side, ax_top, log, params, path, pushes)
    rate = max(1.0, 1.0 / (step * log.control_period))
    writer: Any
    if out.suffix.lower() == ".mp4":
        writer = _mp4_writer(rate)
    else:
        writer = PillowWriter(fps=rate)  # type: ignore[arg-type]  # a float fps: 1000/fps ms
    try:
        with writer.saving(fig, str(out), dpi=dpi):
            for i in frames:
                scene.update(int(i))
                writer.grab_frame()  # one draw per frame
    finally:
        plt.close(fig)
    return out


class _AnimationScene:
    """The artists of [`save_animation`][twip.plots.save_animation]: side and top view.

    Args:
        ax_side: Axes of the side view (pitch; the view follows the robot).
        ax_top: Axes of the top view (x–y, heading).
        log: The run's log.
        params: Robot dimensions.
        path: Reference path drawn in the top view, or None.
        pushes: The run's pushes (their points on the body).
    """

    #: Half the width of the side view in [m].
    HALF_WIDTH: float = 1.2

    def __init__(self, ax_side: Axes, ax_top: Axes, log: RunLog, params: RobotParams,
                 path: ArcPath | None, pushes: Sequence[Push]) -> None:
        self.ax_side, self.ax_top = ax_side, ax_top
        self.log, self.params = log, params
        self.t = log["t"]
        self.R, self.L = params.wheel_radius, params.axle_to_com
        self.travel = self.R / 2.0 * (log["theta_r"] + log["theta_l"])
        self._build_side_view()
        self.largest_push = max([abs(float(log["push_fx"][i])) for i in range(len(self.t))]
                                + [1e-9])
        self.push_height = {(p.start, p.end): float(p.point[2]) for p in pushes}
        self._build_top_view(path)
        self.outline: list[Any] = []

    def _build_side_view(self) -> None:
        from matplotlib.patches import Circle, FancyArrowPatch
        from matplotlib.ticker import MaxNLocator

        ax, R, L, half_width = self.ax_side, self.R, self.L, self.HALF_WIDTH
        ax.set_xlim(-half_width, half_width)
        ax.set_ylim(-0.05, 2.0 * L + R + 0.3)
        ax.set_aspect("equal", adjustable="box")
        (self.ground,) = ax.plot([], [], color="0.3", linewidth=1.0)
        (self.marks,) = ax.plot([], [], "|", color="0.3", markersize=8)  # 1 m marks
        ax.set_xticks([])
        ax.yaxis.set_major_locator(MaxNLocator(3))
        ax.set_xlabel("along the heading (view follows the robot; marks every 1 m)")
        ax.set_ylabel("height [m]")
        ax.set_title("side view")
        self.wheel: Any = ax.add_patch(Circle((0.0, R), R, fill=False, color="k", linewidth=1.5))
        (self.body,) = ax.plot([], [], color=ACTUAL_COLOR, linewidth=4, solid_capstyle="round")
        (self.com,) = ax.plot([], [], "o", color="tab:orange", markersize=6)
        self.clock = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=9, va="top")
        self.arrow_side: Any = ax.add_patch(FancyArrowPatch((0, 0), (0, 0), arrowstyle="-|>",
                                                       mutation_scale=14, color=PUSH_COLOR,
                                                       linewidth=2.0, visible=False))

    def _build_top_view(self, path: ArcPath | None) -> None:
        from matplotlib.ticker import MaxNLocator

        ax, log = self.ax_top, self.log
        if path is not None:
            points = path.polyline()
            ax.plot(points[:, 0], points[:, 1], label="reference path", **REFERENCE_STYLE)
        self.x, self.y = x, y = log["x"], log["y"]
        margin = 0.6
        xs = np.concatenate([x, points[:, 0]]) if path is not None else x
        ys = np.concatenate([y, points[:, 1]]) if path is not None else y
        x_lo, x_hi = float(np.nanmin(xs)) - margin, float(np.nanmax(xs)) + margin
        y_lo, y_hi = float(np.nanmin(ys)) - margin, float(np.nanmax(ys)) + margin
        # equal axes: widen the shorter side so that the box keeps the data centred
        span = max(x_hi - x_lo, y_hi - y_lo)
        x_mid, y_mid = 0.5 * (x_lo + x_hi), 0.5 * (y_lo + y_hi)
        ax.set_xlim(x_mid - 0.5 * span, x_mid + 0.5 * span)
        ax.set_ylim(y_mid - 0.5 * span, y_mid + 0.5 * span)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title("top view")
        ax.grid(True, alpha=0.3)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(4))
        (self.trace,) = ax.plot([], [], color=ACTUAL_COLOR, linewidth=1.2)

    def height_at(self, time: float) -> float:
        """Return the height of the push acting at ``time`` in [s] on the body, in [m]."""
        for (start, end), height in self.push_height.items():
            if start <= time < end:
                return height
        return 2.0 * self.L

    def update(self, i: int) -> list[Any]:
        """Draw the robot at tick ``i``; return the artists changed."""
        from matplotlib.patches import FancyArrowPatch

        log, t, x, y, R, L = self.log, self.t, self.x, self.y, self.R, self.L
        s, phi = self.travel[i], log["phi"][i]
        self.wheel.center = (s, R)
        top = (s + 2.0 * L * math.sin(phi), R + 2.0 * L * math.cos(phi))
        self.body.set_data([s, top[0]], [R, top[1]])
        self.com.set_data([s + L * math.sin(phi)], [R + L * math.cos(phi)])
        half_width = self.HALF_WIDTH
        self.ground.set_data([s - 2 * half_width, s + 2 * half_width], [0.0, 0.0])
        self.marks.set_data(np.floor(s) + np.arange(-2.0, 3.0), np.zeros(5))
        self.ax_side.set_xlim(s - half_width, s + half_width)
        push = log["push_fx"][i]
        self.clock.set_text(f"t = {t[i]:5.2f} s   s = {s:+.2f} m   pitch = {phi:+.3f} rad"
                            + (f"   push {push:+.0f} N" if push else ""))
        self.trace.set_data(x[: i + 1], y[: i + 1])
        outline = self.outline
        while outline:
            outline.pop().remove()
        outline.extend(_robot_outline(self.ax_top, x[i], y[i], log["psi"][i], self.params))
        if push:
            h = self.height_at(float(t[i]))
            tip = (s + h * math.sin(phi), R + h * math.cos(phi))
            length = 0.15 + 0.45 * abs(push) / self.largest_push
            self.arrow_side.set_positions((tip[0] - math.copysign(length, push), tip[1]), tip)
            self.arrow_side.set_visible(True)
            psi = log["psi"][i]
            direction = math.copysign(0.25 + 0.35 * abs(push) / self.largest_push, push)
            outline.append(self.ax_top.add_patch(FancyArrowPatch(
                (x[i] - direction * math.cos(psi), y[i] - direction * math.sin(psi)),
                (x[i], y[i]), arrowstyle="-|>", mutation_scale=12, color=PUSH_COLOR,
                linewidth=2.0)))
        else:
            self.arrow_side.set_visible(False)
        return [self.wheel, self.body, self.com, self.clock, self.trace, self.ground, self.marks,
                self.arrow_side, *outline]


def _mp4_writer(fps: float) -> Any:
    """Return matplotlib's FFMpeg writer on imageio-ffmpeg's encoder, or raise ImportError."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter

    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ImportError('an MP4 animation needs imageio-ffmpeg: pip install "twip-mpc[video]"'
                          " (or write a .gif)") from exc
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return FFMpegWriter(fps=fps, codec="libx264",  # type: ignore[arg-type]  # a float is fine
                        extra_args=["-pix_fmt", "yuv420p"])


def save_figures(
    log: RunLog,
    out_dir: str | Path,
    *,
    pushes: Sequence[Push] = (),
    path: ArcPath | None = None,
    params: RobotParams | None = None,
    yaw: str = "angle",
    title: str | None = None,
    animate: bool = False,
) -> list[Path]:
    """Write the run's figures as PNG (and the GIF if ``animate``) into ``out_dir``.

    Returns:
        The paths written: ``time_series.png``, ``path.png`` (when there is a path or
        the robot turned), ``limits.png`` ([`plot_limits`][twip.plots.plot_limits]), ``solver.png``
        ([`plot_solver`][twip.plots.plot_solver]), ``position.png``
        ([`plot_position`][twip.plots.plot_position]), and
        ``animation.gif`` with ``animate``.
    """
    _pyplot()
    params = params if params is not None else RobotParams()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [_write(plot_time_series(log, pushes, yaw=yaw, max_torque=params.max_torque,
                                       title=title), out_dir / "time_series.png")]
    if path is not None or float(np.nanmax(np.abs(log["psi"]), initial=0.0)) > 0.2:
        written.append(_write(plot_path(log, path, params, title=title), out_dir / "path.png"))
    for name, make in (
        ("limits.png", lambda: plot_limits(log, params, pushes, title=title)),
        ("solver.png", lambda: plot_solver(log, pushes, title=title)),
        ("position.png", lambda: plot_position(log, pushes, title=title)),
    ):
        written.append(_write(make(), out_dir / name))
    if animate:
        written.append(save_animation(log, out_dir / "animation.gif", params, path,
                                      pushes=pushes))
    return written


def _bound(ax: Axes, value: float, label: str, *, both: bool = False) -> None:
    """Draw a bound (and its negative with ``both``) as a red dotted line, labelled."""
    for bound in ((value, -value) if both else (value,)):
        ax.axhline(bound, color="tab:red", linestyle=":", linewidth=1.2)
    if ax.get_yscale() == "linear" and value > 0:  # room for the label above the line
        lo, hi = ax.get_ylim()
        ax.set_ylim(min(lo, -1.2 * value) if both else lo, max(hi, 1.2 * value))
    elif ax.get_yscale() == "log":
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, max(hi, 3.0 * value))
    ax.text(0.005, value, f" {label}", va="bottom", fontsize=7, color="tab:red",
            transform=ax.get_yaxis_transform())


def _finish_time_axes(fig: Figure, axes: Sequence[Axes], log: RunLog, pushes: Sequence[Push],
                      title: str | None) -> None:
    _shade_pushes(axes, pushes, axes[0])
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if log.fell and log.fall_time is not None:
            ax.axvline(log.fall_time, color="k", linewidth=1.5)
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            ax.legend(handles, labels, loc="upper right", fontsize=7, framealpha=0.85)
    axes[-1].set_xlabel("time t [s]")
    t = log["t"]
    if len(t):
        axes[-1].set_xlim(t[0], max(t[-1], log.duration))
    if title:
        fig.suptitle(title)


def friction_ratio(log: RunLog) -> tuple[np.ndarray, np.ndarray]:
    """Return each wheel's friction ratio |f_j|/n_j (NaN where n_j <= 0): right, left."""
    with np.errstate(divide="ignore", invalid="ignore"):
        right = np.where(log["n_r"] > 0.0, np.abs(log["f_r"]) / log["n_r"], np.nan)
        left = np.where(log["n_l"] > 0.0, np.abs(log["f_l"]) / log["n_l"], np.nan)
    return right, left


def plot_limits(log: RunLog, params: RobotParams | None = None, pushes: Sequence[Push] = (),
                *, title: str | None = None) -> Figure:
    r"""Return every constrained quantity of the QP against its bound, over time.

    Panels: the commanded torques against ±τ_max (23c); the motor speeds
    $\dot\theta_j - \dot\phi$ against ±ω_max (23d); the friction ratios
    $|f_j|/n_j$ against μ_s (the friction cone (23b)), the ticks above it marked;
    the normal forces $n_j$ against 0 (a wheel leaves the ground below it).

    Args:
        log: The run's log.
        params: The robot (its limits); the defaults if None.
        pushes: Pushes to shade.
        title: Figure title.
    """
    plt = _pyplot()
    params = params if params is not None else RobotParams()
    t = log["t"]
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8.0, 8.5), constrained_layout=True)
    ax_tau, ax_w, ax_mu, ax_n = axes
    right, left = ("tab:orange", "tab:purple")
    ax_tau.plot(t, log["tau_r"], color=right, linewidth=1.1, label=r"$\tau_r$")
    ax_tau.plot(t, log["tau_l"], color=left, linewidth=1.1, alpha=0.8, label=r"$\tau_l$")
    _bound(ax_tau, params.max_torque, rf"$\pm\tau_{{max}}$ = {params.max_torque:g} N·m",
           both=True)
    ax_tau.set_ylabel("torque [N·m]")
    ax_w.plot(t, log["dtheta_r"] - log["dphi"], color=right, linewidth=1.1,
              label=r"$\dot\theta_r - \dot\phi$")
    ax_w.plot(t, log["dtheta_l"] - log["dphi"], color=left, linewidth=1.1, alpha=0.8,
              label=r"$\dot\theta_l - \dot\phi$")
    _bound(ax_w, params.max_motor_speed,
           rf"$\pm\omega_{{max}}$ = {params.max_motor_speed:g} rad/s", both=True)
    ax_w.set_ylabel("motor speed [rad/s]")
    ratio_r, ratio_l = friction_ratio(log)
    mu = params.friction_coefficient
    ax_mu.plot(t, ratio_r, color=right, linewidth=1.1, label=r"$|f_r|/n_r$")
    ax_mu.plot(t, ratio_l, color=left, linewidth=1.1, alpha=0.8, label=r"$|f_l|/n_l$")
    over = np.fmax(ratio_r, ratio_l) > mu
    if np.any(over):
        ax_mu.plot(t[over], np.fmax(ratio_r, ratio_l)[over], "x", color="tab:red",
                   markersize=4, label=f"above μ_s ({int(np.sum(over))} ticks)")
    _bound(ax_mu, mu, rf"$\mu_s$ = {mu:g}")
    top = np.nanmax(np.concatenate([ratio_r, ratio_l, [mu]]))
    ax_mu.set_ylim(0.0, 1.15 * float(top) if math.isfinite(top) else 1.5 * mu)
    ax_mu.set_ylabel("friction ratio |f|/n")
    ax_n.plot(t, log["n_r"], color=right, linewidth=1.1, label=r"$n_r$")
    ax_n.plot(t, log["n_l"], color=left, linewidth=1.1, alpha=0.8, label=r"$n_l$")
    _bound(ax_n, 0.0, "n = 0: lift-off")
    ax_n.set_ylabel("normal force [N]")
    _finish_time_axes(fig, axes, log, pushes, title)
    return fig


def plot_solver(log: RunLog, pushes: Sequence[Push] = (), *, title: str | None = None
                ) -> Figure:
    """Return the controller's step time (build and solve) and its QP status over time.

    The step time is drawn on a log scale against the control period (the real-time
    deadline); the status panel marks the ticks whose QP failed and those on which the
    controller fell back to its previous plan.
    """
    plt = _pyplot()
    t = log["t"]
    fig, (ax_time, ax_status) = plt.subplots(
        2, 1, sharex=True, figsize=(8.0, 5.0), constrained_layout=True,
        gridspec_kw={"height_ratios": (3, 1)})
    build, solve = log["build_time_us"], log["solve_time_us"]
    total = build + solve
    if np.any(np.isfinite(total) & (total > 0)):
        ax_time.plot(t, total, color=ACTUAL_COLOR, linewidth=0.8, label="build + solve")
        ax_time.plot(t, solve, color="tab:green", linewidth=0.6, alpha=0.7, label="solve")
        ax_time.set_yscale("log")
        _bound(ax_time, log.control_period * 1e6,
               f"control period {log.control_period * 1e3:g} ms (real-time deadline)")
        median = float(np.nanmedian(total))
        ax_time.axhline(median, color="0.3", linestyle="--", linewidth=0.8,
                        label=f"median {median:.0f} µs")
    ax_time.set_ylabel("step time [µs]")
    failed = log["qp_success"] == 0.0
    fallback = log["fallback"] == 1.0
    ax_status.plot(t, np.where(failed, 1.0, np.nan), "|", color="tab:red", markersize=10,
                   label=f"QP failed ({int(np.sum(failed))})")
    ax_status.plot(t, np.where(fallback, 0.0, np.nan), "|", color="tab:orange",
                   markersize=10, label=f"fallback plan ({int(np.sum(fallback))})")
    ax_status.set_yticks([0.0, 1.0], ["fallback", "failed"])
    ax_status.set_ylim(-0.6, 1.6)
    ax_status.set_ylabel("QP status")
    _finish_time_axes(fig, (ax_time, ax_status), log, pushes, title)
    return fig


def plot_position(log: RunLog, pushes: Sequence[Push] = (), *, title: str | None = None
                  ) -> Figure:
    """Return the position over time: x, y of the axle midpoint and the yaw-free travel.

    For station keeping this shows how far each push drives the robot from where it
    stood; the references are drawn dashed where the scenario has them.
    """
    plt = _pyplot()
    t = log["t"]
    fig, (ax_xy, ax_d) = plt.subplots(2, 1, sharex=True, figsize=(8.0, 5.0),
                                      constrained_layout=True)
    for column, color in (("x", ACTUAL_COLOR), ("y", "tab:green")):
        reference = log[f"{column}_ref"]
        if np.any(np.isfinite(reference)):
            ax_xy.plot(t, reference, color=color, linestyle="--", linewidth=1.0,
                       label=f"reference {column}")
        ax_xy.plot(t, log[column], color=color, linewidth=1.3, label=column)
    ax_xy.set_ylabel("position [m]")
    distance = np.hypot(log["x"] - log["x"][0], log["y"] - log["y"][0]) if len(t) else t
    ax_d.plot(t, distance, color="k", linewidth=1.2, label="distance from the start")
    ax_d.set_ylabel("distance [m]")
    _finish_time_axes(fig, (ax_xy, ax_d), log, pushes, title)
    return fig


def plot_predictions(log: RunLog, predictions: Sequence[Any], pushes: Sequence[Push] = (),
                     *, title: str | None = None) -> Figure:
    """Return the pitch and forward speed with the MPC's predictions overlaid at a few ticks.

    Args:
        log: The run's log.
        predictions: [`twip.predictions.Prediction`][twip.predictions.Prediction] snapshots (their
            ``times`` and
            ``body_states``); the pitch φ and the body speed ṡ_b are drawn from each.
        pushes: Pushes to shade.
        title: Figure title.
    """
    from twip.references import Body

    plt = _pyplot()
    t = log["t"]
    fig, (ax_phi, ax_v) = plt.subplots(2, 1, sharex=True, figsize=(8.0, 5.5),
                                       constrained_layout=True)
    ax_phi.plot(t, log["phi"], color=ACTUAL_COLOR, linewidth=1.3, label=r"actual $\phi$")
    ax_v.plot(t, log["v"], color=ACTUAL_COLOR, linewidth=1.3, label="actual $v$")
    for k, prediction in enumerate(predictions):
        label = "predicted at the dot" if k == 0 else None
        times, states = prediction.times, prediction.body_states
        ax_phi.plot(times, states[:, Body.PHI], "o-", color="tab:orange", markersize=3,
                    linewidth=1.0, label=label)
        ax_v.plot(times, states[:, Body.DS], "o-", color="tab:orange", markersize=3,
                  linewidth=1.0, label=label)
        for ax in (ax_phi, ax_v):
            ax.plot(times[:1], (states[0, Body.PHI] if ax is ax_phi else states[0, Body.DS],),
                    "o", color="k", markersize=4)
    ax_phi.set_ylabel(r"pitch $\phi$ [rad]")
    ax_v.set_ylabel(r"speed $v$, $\dot s_b$ [m/s]")
    _finish_time_axes(fig, (ax_phi, ax_v), log, pushes, title)
    return fig


def save_predictions(log: RunLog, predictions: Sequence[Any], path: str | Path,
                     pushes: Sequence[Push] = (), *, title: str | None = None) -> Path:
    """Write the figure of [`plot_predictions`][twip.plots.plot_predictions] as PNG.

    Returns:
        The path written.

    Raises:
        ImportError: Naming the extra ``twip-mpc[plots]`` if matplotlib is missing.
    """
    _pyplot()
    return _write(plot_predictions(log, predictions, pushes, title=title), Path(path))
