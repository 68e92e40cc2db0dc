"""Figures of ``twip tune``: the envelope against each weight, the station-keeping map.

- [`plot_envelope_vs_weights`][twip.plots_tune.plot_envelope_vs_weights]: one panel per
  free weight, each evaluation's push envelope (the smaller of forward and backward, in
  paper-equivalent newtons: the push on the paper's 20 kg robot, scaled to the robot)
  against its multiplier; filled: station keeping passed,
  crosses: failed; the default and the chosen evaluation ringed.
- [`plot_station_map`][twip.plots_tune.plot_station_map]: every pair of weights, each
  evaluation a green dot (station keeping passed) or a red cross (failed).

matplotlib comes in through [`twip.plots`][twip.plots] (the extra ``twip-mpc[plots]``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twip.plots import _pyplot, _write

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PASS_COLOR: str = "tab:green"
FAIL_COLOR: str = "tab:red"


def _mark(ax: Axes, x: float, y: float, label: str, color: str, size: float = 150) -> None:
    ax.scatter([x], [y], s=size, facecolors="none", edgecolors=color, linewidths=1.6,
               label=label, zorder=4)


def _log_axis(ax: Axes, axis: str, bounds: tuple[float, float]) -> None:
    """A log axis over ``bounds`` (padded), ticks at powers of 2 labelled plainly."""
    from matplotlib.ticker import FixedLocator, NullLocator

    low, high = bounds
    ticks = [2.0 ** k for k in range(-6, 7) if low * 0.999 <= 2.0 ** k <= high * 1.001]
    target = ax.xaxis if axis == "x" else ax.yaxis
    (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    (ax.set_xlim if axis == "x" else ax.set_ylim)(low / 1.15, high * 1.15)
    target.set_major_locator(FixedLocator(ticks))
    target.set_minor_locator(NullLocator())
    target.set_major_formatter(lambda value, _: f"{value:g}")


def plot_envelope_vs_weights(records: Sequence[Mapping[str, Any]],
                             weights: Sequence[tuple[str, float, float]],
                             chosen: Mapping[str, Any] | None, title: str,
                             path: str | Path | None = None) -> Figure:
    """Plot each evaluation's push envelope against each weight's multiplier.

    Args:
        records: The search's evaluations (journal records).
        weights: The weights (name, lowest, highest multiplier), one panel each.
        chosen: The chosen record, or None.
        title: The figure's title.
        path: Write the figure there as PNG if given (and close it).
    """
    plt = _pyplot()
    names = [w[0] for w in weights]
    bounds = {w[0]: (w[1], w[2]) for w in weights}
    columns = min(len(names), 3)
    rows = -(-len(names) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.4 * rows), squeeze=False,
                             sharey=True)
    for k, name in enumerate(names):
        ax = axes[k // columns][k % columns]
        for passes, color, marker in ((True, PASS_COLOR, "o"), (False, FAIL_COLOR, "x")):
            group = [r for r in records if bool(r["passes"]) is passes]
            ax.scatter([r["multipliers"][name] for r in group], [r["objective"] for r in group],
                       c=color, marker=marker, s=28,
                       label="station keeping passes" if passes else "station keeping fails")
        default = next((r for r in records if r["index"] == 0), None)
        if default is not None:
            _mark(ax, default["multipliers"][name], default["objective"], "default", "black",
                  260)
        if chosen is not None:
            _mark(ax, chosen["multipliers"][name], chosen["objective"], "chosen", "tab:blue")
        _log_axis(ax, "x", bounds[name])
        ax.set_xlabel(f"{name} (x derived)")
        ax.grid(True, alpha=0.3)
        if k % columns == 0:
            ax.set_ylabel("envelope min(fwd, bwd) [N]")
    for k in range(len(names), rows * columns):
        axes[k // columns][k % columns].set_visible(False)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    if path is not None:
        _write(fig, Path(path))
    return fig


def plot_station_map(records: Sequence[Mapping[str, Any]],
                     weights: Sequence[tuple[str, float, float]],
                     chosen: Mapping[str, Any] | None, title: str,
                     path: str | Path | None = None) -> Figure:
    """Plot station keeping's pass/fail over every pair of weights (one weight: a strip).

    Args:
        records: The search's evaluations (journal records).
        weights: The weights (name, lowest, highest multiplier).
        chosen: The chosen record, or None.
        title: The figure's title.
        path: Write the figure there as PNG if given (and close it).
    """
    plt = _pyplot()
    names = [w[0] for w in weights]
    bounds = {w[0]: (w[1], w[2]) for w in weights}
    pairs = ([(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
             if len(names) > 1 else [(names[0], None)])
    columns = min(len(pairs), 4)
    rows = -(-len(pairs) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.4 * columns, 3.2 * rows), squeeze=False)
    for k, (a, b) in enumerate(pairs):
        ax = axes[k // columns][k % columns]

        def y_of(r: Mapping[str, Any], b: str | None = b) -> float:
            return float(r["multipliers"][b]) if b is not None else 1.0

        for passes, color, marker in ((True, PASS_COLOR, "o"), (False, FAIL_COLOR, "x")):
            group = [r for r in records if bool(r["passes"]) is passes]
            ax.scatter([r["multipliers"][a] for r in group], [y_of(r) for r in group], c=color,
                       marker=marker, s=26, label="passes" if passes else "fails")
        if chosen is not None:
            _mark(ax, chosen["multipliers"][a], y_of(chosen), "chosen", "tab:blue")
        _mark(ax, 1.0, 1.0, "default", "black", 260)
        _log_axis(ax, "x", bounds[a])
        ax.set_xlabel(f"{a} (x derived)", fontsize=8)
        if b is not None:
            _log_axis(ax, "y", bounds[b])
            ax.set_ylabel(f"{b} (x derived)", fontsize=8)
        else:
            ax.set_yticks([])
        ax.grid(True, alpha=0.3)
    for k in range(len(pairs), rows * columns):
        axes[k // columns][k % columns].set_visible(False)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    if path is not None:
        _write(fig, Path(path))
    return fig


__all__ = ["plot_envelope_vs_weights", "plot_station_map"]
