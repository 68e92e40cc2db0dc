"""Figures of the benchmarks and of the plant comparison, drawn through `twip.plots`.

- [`plot_push_envelope`][twip.plots_bench.plot_push_envelope]: ``twip bench
  push-envelope``'s largest push survived per controller and direction.
- [`plot_plant_comparison`][twip.plots_bench.plot_plant_comparison]: the same run on two
  plants overlaid (pitch, yaw or yaw rate, forward velocity, torques, and the wheels'
  slip speed), for ``twip compare-plants``.
- [`plot_step_scaling`][twip.plots_bench.plot_step_scaling]: ``twip bench peers``' step
  times against the horizon.

matplotlib comes in through [`twip.plots`][twip.plots] (the extra ``twip-mpc[plots]``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from twip.closed_loop import RunLog
from twip.disturbances import Push
from twip.plots import REFERENCE_STYLE, _push_legend_handle, _pyplot, _shade_pushes, _write

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Colours of the plants in a comparison, in order (the reference plant first).
PLANT_COLORS: tuple[str, ...] = ("tab:blue", "tab:orange", "tab:green")


def plot_push_envelope(report: dict[str, Any], path: str | Path | None = None) -> Figure:
    """Plot the push-envelope sweep: recovery time against push magnitude.

    One panel per push direction, one line per controller; a fall ends the line (a
    cross at the first push that was not survived), a hollow marker flags a survived
    push whose plant friction ratio exceeded μ_s.

    Args:
        report: The report of [`twip.envelope.push_envelope`][twip.envelope.push_envelope].
        path: Where to save the PNG, or None.
    """
    plt = _pyplot()
    directions = report["directions"]
    fig, axes = plt.subplots(1, len(directions), figsize=(4.2 * len(directions), 3.8),
                             sharey=True, squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, direction in zip(axes[0], directions, strict=True):
        for index, case in enumerate(report["cases"]):
            trials = sorted((t for t in report["trials"]
                             if t["case"] == case and t["direction"] == direction),
                            key=lambda t: t["magnitude"])
            color = colors[index % len(colors)]
            survived = [t for t in trials if t["survived"]]
            ax.plot([t["magnitude"] for t in survived], [t["recovery_time"] for t in survived],
                    "-o", color=color, markersize=4, label=case)
            slipping = [t for t in survived if t["friction_violation"]]
            ax.plot([t["magnitude"] for t in slipping], [t["recovery_time"] for t in slipping],
                    "o", markersize=8, markerfacecolor="none", color=color)
            failed = [t for t in trials if not t["survived"]]
            if failed:
                # staggered so that two controllers failing at the same push both show
                ax.plot([failed[0]["magnitude"]], [0.08 * index], "x", color=color,
                        markersize=9, markeredgewidth=2)
        ax.set_title(f"{direction} push at the top of the body")
        ax.set_xlabel("push magnitude for 100 ms [N]")
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("recovery time after the push [s]")
    axes[0][0].legend(fontsize=8, loc="upper left")
    fig.text(0.5, 0.005, "× first push not survived   ○ survived, but the plant's |f|/n "
             "exceeded μ_s (a real contact would slip)", ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def plot_plant_comparison(
    logs: dict[str, RunLog],
    pushes: Sequence[Push] = (),
    *,
    yaw: str = "angle",
    max_torque: float | None = None,
    title: str | None = None,
    notes: dict[str, str] | None = None,
) -> Figure:
    """Return the runs of one scenario on several plants overlaid, one colour per plant.

    Panels sharing the time axis: pitch, yaw angle or yaw rate, forward velocity (each
    with the reference dashed), the commanded torques (τ_r solid, τ_l dotted), and the
    wheels' slip speed (the larger of the two) when a log has slip columns.

    Args:
        logs: The logs by plant name, the reference plant first.
        pushes: Pushes to shade.
        yaw: ``"angle"`` or ``"rate"`` for the second panel.
        max_torque: Torque limit in [N·m] drawn as dotted lines, or None.
        title: Figure title.
        notes: A text per panel (``"phi"``, ``"yaw"``, ``"v"``, ``"tau"``), written in
            its top left corner, e.g. the largest difference.
    """
    plt = _pyplot()
    if yaw not in ("angle", "rate"):
        raise ValueError(f"yaw = {yaw!r}: expected 'angle' or 'rate'")
    if not logs:
        raise ValueError("no logs to compare")
    has_slip = any("slip_r" in log.columns for log in logs.values())
    count = 5 if has_slip else 4
    fig, axes = plt.subplots(count, 1, sharex=True, figsize=(8.0, 2.1 * count + 0.6),
                             constrained_layout=True)
    ax_pitch, ax_yaw, ax_v, ax_tau = axes[:4]
    yaw_column, yaw_ref, yaw_label = (
        ("psi", "psi_ref", r"yaw $\psi$ [rad]") if yaw == "angle"
        else ("dpsi", "dpsi_ref", r"yaw rate $\dot\psi$ [rad/s]")
    )
    panels = (
        (ax_pitch, "phi", None, r"pitch $\phi$ [rad]"),
        (ax_yaw, yaw_column, yaw_ref, yaw_label),
        (ax_v, "v", "v_ref", r"forward velocity $v$ [m/s]"),
    )
    first = next(iter(logs.values()))
    for ax, column, reference, label in panels:
        if reference is not None and np.any(np.isfinite(first[reference])):
            ax.plot(first["t"], first[reference], label="reference", **REFERENCE_STYLE)
        for index, (name, log) in enumerate(logs.items()):
            ax.plot(log["t"], log[column], color=PLANT_COLORS[index % len(PLANT_COLORS)],
                    linewidth=1.3, alpha=0.9, label=name)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    for index, (name, log) in enumerate(logs.items()):
        color = PLANT_COLORS[index % len(PLANT_COLORS)]
        ax_tau.plot(log["t"], log["tau_r"], color=color, linewidth=1.1,
                    label=rf"{name} $\tau_r$")
        ax_tau.plot(log["t"], log["tau_l"], color=color, linewidth=1.1, linestyle=":",
                    label=rf"{name} $\tau_l$")
    if max_torque is not None:
        for bound in (max_torque, -max_torque):
            ax_tau.axhline(bound, color="0.4", linestyle=":", linewidth=1.0)
    ax_tau.set_ylabel(r"torque $\tau$ [N·m]")
    ax_tau.grid(True, alpha=0.3)
    if has_slip:
        ax_slip = axes[4]
        for index, (name, log) in enumerate(logs.items()):
            if "slip_r" not in log.columns:
                continue
            slip = np.maximum(log["slip_r"], log["slip_l"])
            ax_slip.plot(log["t"], slip, color=PLANT_COLORS[index % len(PLANT_COLORS)],
                         linewidth=1.1, label=f"{name} (max {np.nanmax(slip, initial=0.0):.2g})")
        ax_slip.set_ylabel("wheel slip speed\n(larger wheel) [m/s]")
        ax_slip.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    _shade_pushes(axes, pushes, ax_pitch)
    for index, log in enumerate(logs.values()):
        if log.fell and log.fall_time is not None:
            for ax in axes:
                ax.axvline(log.fall_time, color=PLANT_COLORS[index % len(PLANT_COLORS)],
                           linewidth=1.5, linestyle="--")
    for key, ax in zip(("phi", "yaw", "v", "tau"), (ax_pitch, ax_yaw, ax_v, ax_tau),
                       strict=True):
        if notes and key in notes:
            ax.text(0.01, 0.96, notes[key], transform=ax.transAxes, fontsize=7, va="top",
                    bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.8,
                          "linewidth": 0.5})
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        if ax is ax_pitch and pushes:
            handles.append(_push_legend_handle())
            labels.append(handles[-1].get_label())
        ax.legend(handles, labels, loc="upper right", fontsize=7, framealpha=0.85,
                  ncol=2 if ax is ax_tau else 1)
    end = max(max(log.duration for log in logs.values()),
              max((float(log["t"][-1]) for log in logs.values() if len(log)), default=0.0))
    axes[-1].set_xlim(0.0, end)
    if title:
        fig.suptitle(title)
    return fig


def save_plant_comparison(
    logs: dict[str, RunLog],
    path: str | Path,
    pushes: Sequence[Push] = (),
    *,
    yaw: str = "angle",
    max_torque: float | None = None,
    title: str | None = None,
    notes: dict[str, str] | None = None,
) -> Path:
    """Write the overlay figure of `plot_plant_comparison` as PNG and return its path.

    The arguments are those of [`plot_plant_comparison`][twip.plots_bench.plot_plant_comparison];
    [`twip.compare`][twip.compare]
    builds them (this module does not import it: the comparison depends on the plots,
    never the other way round).
    """
    _pyplot()
    fig = plot_plant_comparison(logs, pushes, yaw=yaw, max_torque=max_torque, title=title,
                                notes=notes)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return _write(fig, path)


def plot_step_scaling(horizons: Sequence[int], medians: Mapping[str, Sequence[float]],
                      path: str | Path | None = None, *, title: str = "") -> Figure:
    """Plot median per-tick times in [µs] against the horizon N, log–log, one line each.

    Args:
        horizons: The horizons N (states).
        medians: Label -> the median times in [µs], one per horizon.
        path: Where to save the PNG, or None.
        title: The figure's title.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    for label, values in medians.items():
        ax.plot(list(horizons), list(values), "-o", markersize=4, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(list(horizons))
    ax.set_xticklabels([str(h) for h in horizons])
    ax.minorticks_off()
    from matplotlib.ticker import LogLocator, ScalarFormatter

    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.set_xlabel("horizon N (states)")
    ax.set_ylabel("median time per tick [µs]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    # below the axes: inside, it covered the top line
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
              frameon=False)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig
