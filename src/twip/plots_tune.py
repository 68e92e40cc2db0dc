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


def _panels(count: int, columns: int, size: tuple[float, float], **options: Any
            ) -> tuple[Figure, list[Axes]]:
    """A figure of ``count`` panels in rows of ``columns`` (the unused ones hidden)."""
    plt = _pyplot()
    columns = min(count, columns)
    rows = -(-count // columns)
    fig, grid = plt.subplots(rows, columns, figsize=(size[0] * columns, size[1] * rows),
                             squeeze=False, **options)
    axes = [ax for row in grid for ax in row]
    for ax in axes[count:]:
        ax.set_visible(False)
    return fig, axes[:count]


def _scatter_verdicts(ax: Axes, records: Sequence[Mapping[str, Any]], x: Any, y: Any,
                      labels: tuple[str, str]) -> None:
    """Scatter ``(x(r), y(r))``: green dots where station keeping passed, red crosses not."""
    for passes, color, marker, label in ((True, PASS_COLOR, "o", labels[0]),
                                         (False, FAIL_COLOR, "x", labels[1])):
        group = [r for r in records if bool(r["passes"]) is passes]
        ax.scatter([x(r) for r in group], [y(r) for r in group], c=color, marker=marker, s=26,
                   label=label)


def _finish(fig: Figure, axes: Sequence[Axes], title: str, path: str | Path | None) -> Figure:
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    if path is not None:
        _write(fig, Path(path))
    return fig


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
    fig, axes = _panels(len(weights), 3, (4.2, 3.4), sharey=True)
    default = next((r for r in records if r["index"] == 0), None)
    for k, ((name, low, high), ax) in enumerate(zip(weights, axes, strict=True)):
        _scatter_verdicts(ax, records, lambda r, n=name: r["multipliers"][n],
                          lambda r: r["objective"],
                          ("station keeping passes", "station keeping fails"))
        for r, label, color, size in ((default, "default", "black", 260),
                                      (chosen, "chosen", "tab:blue", 150)):
            if r is not None:
                _mark(ax, r["multipliers"][name], r["objective"], label, color, size)
        _log_axis(ax, "x", (low, high))
        ax.set_xlabel(f"{name} (x derived)")
        ax.grid(True, alpha=0.3)
        if k % 3 == 0:
            ax.set_ylabel("envelope min(fwd, bwd) [N]")
    return _finish(fig, axes, title, path)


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
    bounds = {w[0]: (w[1], w[2]) for w in weights}
    names = list(bounds)
    pairs: list[tuple[str, str | None]] = (
        [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
        if len(names) > 1 else [(names[0], None)])
    fig, axes = _panels(len(pairs), 4, (3.4, 3.2))
    for (a, b), ax in zip(pairs, axes, strict=True):
        def y_of(r: Mapping[str, Any], b: str | None = b) -> float:
            return float(r["multipliers"][b]) if b is not None else 1.0

        _scatter_verdicts(ax, records, lambda r, a=a: r["multipliers"][a], y_of,
                          ("passes", "fails"))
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
    return _finish(fig, axes, title, path)


__all__ = ["plot_envelope_vs_weights", "plot_station_map"]
