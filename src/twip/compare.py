"""The same controller on two plants: the built-in rolling model against MuJoCo.

[`compare_plants`][twip.compare.compare_plants] runs a scenario once on each plant of
[`PLANT_PAIR`][twip.compare.PLANT_PAIR], with a
new controller built from the scenario for each (same name, same settings) and the
same pushes (same seed), and [`compute_differences`][twip.compare.compute_differences] reduces the
two logs to the
largest and RMS differences of each compared column, tick by tick, over the ticks both
runs cover (a run that falls ends early). [`write_comparison`][twip.compare.write_comparison] writes
the
differences as JSON, both logs, the scenario, and the overlay figure of
[`twip.plots_bench.plot_plant_comparison`][twip.plots_bench.plot_plant_comparison].

The built-in plant rolls without slipping on rigid contacts; the MuJoCo plant has soft
frictional contacts that can slip, and integrates its own multibody model. Over a
closed-loop run the differences are those of the contact model plus the chaos of
feedback: a small difference in the state at a push becomes a larger one after it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from twip.closed_loop import RunLog
from twip.config_io import write_toml
from twip.exceptions import ConfigError
from twip.metrics import compute_metrics, rms, run_metadata
from twip.params import ROBOT_TABLE
from twip.plants import PLANTS
from twip.scenarios import SCENARIO_TABLE, Scenario, ScenarioRun, run_scenario
from twip.simulation import Plant

#: The plants compared: the reference (built-in) first, then MuJoCo.
PLANT_PAIR: tuple[str, str] = ("builtin", "mujoco")
#: Log columns compared and their units; the first three are the headline numbers.
COMPARED_COLUMNS: dict[str, str] = {
    "phi": "rad",
    "v": "m/s",
    "psi": "rad",
    "dpsi": "rad/s",
    "x": "m",
    "y": "m",
    "tau_r": "N·m",
    "tau_l": "N·m",
}
#: Metrics of each run copied into the comparison report.
REPORTED_METRICS: tuple[str, ...] = (
    "fell",
    "fall_time",
    "max_abs_pitch",
    "recovery_times",
    "rms_velocity_error",
    "rms_velocity_error_steady",
    "rms_yaw_rate_error",
    "max_abs_torque",
    "max_friction_ratio",
    "max_slip_speed",
    "qp_failures",
    "wall_time",
)


@dataclass(frozen=True)
class Difference:
    """The difference of one log column between two runs, over their common ticks.

    Attributes:
        column: Log column, e.g. ``"phi"``.
        unit: Its unit.
        max_abs: Largest absolute difference (second run minus first), in ``unit``.
        time: Time of the largest difference in [s].
        rms: Root mean square of the difference, in ``unit``.
    """

    column: str
    unit: str
    max_abs: float
    time: float
    rms: float


def compute_differences(
    first: RunLog, second: RunLog, columns: Mapping[str, str] = COMPARED_COLUMNS
) -> dict[str, Difference]:
    """Return the difference of each column of ``columns`` between two logs, by name.

    The logs are compared tick by tick over the ticks both hold (they share the
    control period; a run that fell is shorter). Ticks where either value is NaN
    (the fall row has no torque) are left out.

    Raises:
        ConfigError: If the control periods differ or a log is empty.
    """
    if not math.isclose(first.control_period, second.control_period, rel_tol=1e-9):
        raise ConfigError(
            f"cannot compare logs with control periods {first.control_period} s and "
            f"{second.control_period} s: run both with the same controller settings"
        )
    rows = min(len(first), len(second))
    if rows == 0:
        raise ConfigError("cannot compare an empty log")
    t = first["t"][:rows]
    out: dict[str, Difference] = {}
    for column, unit in columns.items():
        delta = second[column][:rows] - first[column][:rows]
        finite = np.isfinite(delta)
        if not np.any(finite):
            out[column] = Difference(column, unit, math.nan, math.nan, math.nan)
            continue
        magnitude = np.where(finite, np.abs(delta), -np.inf)
        index = int(np.argmax(magnitude))
        out[column] = Difference(
            column, unit, float(magnitude[index]), float(t[index]), float(rms(delta) or 0.0)
        )
    return out


@dataclass
class PlantComparison:
    """Runs of one scenario on two plants and their differences.

    Attributes:
        scenario: The scenario (its [`plant`][twip.scenarios.Scenario] is ignored).
        runs: The run on each plant, by plant name, the reference plant first.
        differences: Second plant minus first, by log column.
        common_time: Simulated time both runs cover in [s].
    """

    scenario: Scenario
    runs: dict[str, ScenarioRun]
    differences: dict[str, Difference]
    common_time: float

    @property
    def plants(self) -> tuple[str, ...]:
        """Names of the plants, the reference first."""
        return tuple(self.runs)

    def to_dict(self) -> dict[str, Any]:
        """Return the report (the content of ``comparison.json``), JSON-ready."""
        first = next(iter(self.runs.values()))
        metrics = {}
        for name, run in self.runs.items():
            values = compute_metrics(run.log, run.pushes)
            metrics[name] = {key: values[key] for key in REPORTED_METRICS}
        return {
            "scenario": self.scenario.name,
            "controller": first.log.controller,
            "plants": list(self.plants),
            "difference": f"{self.plants[1]} minus {self.plants[0]}",
            "duration": self.scenario.duration,
            "common_time": self.common_time,
            "differences": {
                name: {key: _json_float(value) for key, value in asdict(d).items()}
                for name, d in self.differences.items()
            },
            "metrics": metrics,
            "metadata": run_metadata(
                {SCENARIO_TABLE: self.scenario.to_dict(), ROBOT_TABLE: first.params.to_dict()},
                self.scenario.seed,
                plant=" vs ".join(self.plants),
            ),
        }


def _json_float(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: A progress factory: a plant's name in, a ``(time, duration)`` callback (or None) out.
#: A callback with a ``close()`` method is closed after its run.
ProgressFactory = Callable[[str], Callable[[float, float], None] | None]


def compare_plants(
    scenario: Scenario,
    *,
    plants: Mapping[str, Plant] | Sequence[str] = PLANT_PAIR,
    progress: ProgressFactory | None = None,
) -> PlantComparison:
    """Run ``scenario`` on two plants with the same controller and compare the logs.

    Args:
        scenario: The scenario; its controller (and settings) runs on both plants.
        plants: Two plant names (built with the scenario's robot parameters and
            plant settings), or two plants by name; the first is the reference.
        progress: Called with each plant's name before its run; the callback it
            returns gets ``(time, duration)`` in [s] after every tick.

    Raises:
        ConfigError: If there are not two plants or a name is not registered.
        ImportError: If a plant needs a missing optional package (MuJoCo).
    """
    if not isinstance(plants, Mapping):
        names = tuple(plants)
        for name in names:
            if name not in PLANTS:
                raise ConfigError(
                    f"unknown plant {name!r}; valid choices are: {', '.join(sorted(PLANTS))}"
                )
        built = {name: scenario.replace(plant=name).build_plant() for name in names}
    else:
        built = dict(plants)
    if len(built) != 2:
        raise ConfigError(f"compare exactly two plants, got {len(built)}: {', '.join(built)}")
    runs: dict[str, ScenarioRun] = {}
    for name, plant in built.items():
        callback = progress(name) if progress is not None else None
        try:
            runs[name] = run_scenario(scenario.replace(plant=name), plant=plant,
                                      progress=callback)
        finally:
            close = getattr(callback, "close", None)
            if callable(close):
                close()
    first, second = (run.log for run in runs.values())
    differences = compute_differences(first, second)
    common = min(len(first), len(second)) * first.control_period
    return PlantComparison(scenario, runs, differences, common)


def format_differences(comparison: PlantComparison) -> str:
    """Return the end-of-run table: the largest differences and each plant's key numbers."""
    a, b = comparison.plants
    lines = [
        f"{comparison.scenario.name} with {next(iter(comparison.runs.values())).log.controller}: "
        f"{b} minus {a} over {comparison.common_time:.2f} s",
    ]
    labels = {"phi": "pitch φ", "v": "forward speed v", "psi": "yaw ψ", "dpsi": "yaw rate",
              "x": "position x", "y": "position y", "tau_r": "torque τ_r", "tau_l": "torque τ_l"}
    width = max(len(labels.get(name, name)) for name in comparison.differences)
    for name, d in comparison.differences.items():
        label = labels.get(name, name)
        lines.append(f"  {label:<{width}}  max |Δ| {d.max_abs:9.4g} {d.unit:<5} at t = "
                     f"{d.time:6.2f} s  (RMS {d.rms:.3g})")
    for name, run in comparison.runs.items():
        m = compute_metrics(run.log, run.pushes)
        fell = f"fell at {m['fall_time']:.2f} s" if m["fell"] else "stood"
        slip = m["max_slip_speed"]
        lines.append(
            f"  {name:<8} {fell}; max |φ| {m['max_abs_pitch']:.3f} rad, max slip "
            f"{'—' if slip is None else f'{slip:.3g}'} m/s, max |f|/n "
            f"{m['max_friction_ratio']:.3f}, wall {m['wall_time']:.1f} s"
        )
    return "\n".join(lines)


def write_comparison(
    comparison: PlantComparison, out_dir: str | Path, *, plots: bool = True,
    err: TextIO | None = None,
) -> list[Path]:
    """Write ``comparison.json``, ``log-<plant>.csv``, ``config.toml`` and the figure.

    ``config.toml`` holds the scenario as compared, so that ``twip compare-plants
    --config DIR/config.toml`` repeats the comparison. The figure
    (``comparison.png``) needs matplotlib; without it, it is skipped with a note on
    ``err``.

    Returns:
        The paths written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    target = out_dir / "comparison.json"
    target.write_text(json.dumps(comparison.to_dict(), indent=2) + "\n")
    written.append(target)
    for name, run in comparison.runs.items():
        target = out_dir / f"log-{name}.csv"
        run.log.write_csv(target)
        written.append(target)
    first = next(iter(comparison.runs.values()))
    target = out_dir / "config.toml"
    write_toml(target, {SCENARIO_TABLE: comparison.scenario.to_dict(),
                        ROBOT_TABLE: first.params.to_dict()})
    written.append(target)
    if plots:
        try:
            written.append(save_comparison_figure(comparison, out_dir / "comparison.png"))
        except ImportError as exc:  # pragma: no cover - needs matplotlib missing
            if err is not None:
                err.write(f"twip: figure skipped: {exc}\n")
    return written


def save_comparison_figure(comparison: PlantComparison, path: str | Path) -> Path:
    """Write the overlay figure of a comparison as PNG (needs matplotlib) and return it.

    Each panel states the largest difference of its quantity (second plant minus first).

    Raises:
        ImportError: Without matplotlib (the message names the extra).
    """
    from twip.plots import yaw_panel
    from twip.plots_bench import save_plant_comparison

    differences = comparison.differences
    yaw = yaw_panel(comparison.scenario)
    yaw_column = "psi" if yaw == "angle" else "dpsi"

    def note(column: str) -> str:
        d = differences.get(column)
        if d is None or not math.isfinite(d.max_abs):
            return ""
        return f"max |Δ| {d.max_abs:.3g} {d.unit} at t = {d.time:.2f} s"

    notes = {"phi": note("phi"), "yaw": note(yaw_column), "v": note("v")}
    tau = [differences[c] for c in ("tau_r", "tau_l") if c in differences]
    if tau:
        largest = max(tau, key=lambda d: d.max_abs if math.isfinite(d.max_abs) else -1.0)
        symbol = {"tau_r": "τ_r", "tau_l": "τ_l"}[largest.column]
        notes["tau"] = note(largest.column).replace("max |Δ|", f"max |Δ{symbol}|")
    first = next(iter(comparison.runs.values()))
    a, b = comparison.plants
    return save_plant_comparison(
        {name: run.log for name, run in comparison.runs.items()},
        path,
        first.pushes,
        yaw=yaw,
        max_torque=first.params.max_torque,
        title=f"{comparison.scenario.name} ({first.log.controller}): {a} vs {b} plant",
        notes=notes,
    )


__all__ = [
    "COMPARED_COLUMNS",
    "PLANT_PAIR",
    "Difference",
    "PlantComparison",
    "compare_plants",
    "compute_differences",
    "format_differences",
    "save_comparison_figure",
    "write_comparison",
]
