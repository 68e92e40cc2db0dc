"""The files of a run: log.csv, summary.json, config.toml, the figures, predictions.png."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from twip.cli.summary import robot_summary, run_limits
from twip.config_io import write_toml
from twip.metrics import build_summary
from twip.scenarios import ScenarioRun, build_run_config


def write_outputs(run: ScenarioRun, out_dir: Path, *, plots: bool, animate: bool,
                  err: TextIO, robot_file: Path | None = None) -> dict[str, Any]:
    """Write log.csv, summary.json, config.toml and the figures; return the summary.

    ``robot_file`` (``--robot``) is recorded in the summary as ``robot_file``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    config = build_run_config(run)
    write_toml(out_dir / "config.toml", config)
    run.log.write_csv(out_dir / "log.csv")
    summary = build_summary(
        run.log, run.pushes, config, run.scenario.seed, scenario=run.scenario.name,
        plant=run.scenario.plant,
    )
    summary["limits"] = run_limits(run.params)
    summary.update(robot_summary(run))
    if robot_file is not None:
        summary["robot_file"] = str(robot_file)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if plots or animate:
        try:
            from twip.plots import save_figures, yaw_panel

            save_figures(
                run.log,
                out_dir,
                pushes=run.pushes,
                path=run.path,
                params=run.params,
                yaw=yaw_panel(run.scenario),
                title=f"{run.scenario.name} ({run.log.controller}, {run.scenario.plant} plant)",
                animate=animate,
            )
        except ImportError as exc:
            err.write(f"twip: figures skipped: {exc}\n")
    return summary


def write_predictions(run: ScenarioRun, predictions: Sequence[Any], out_dir: Path,
                      out: TextIO, err: TextIO) -> None:
    """Write ``predictions.png`` (the MPC's predictions over the run), or say why not."""
    if not predictions:
        err.write(f"twip: no predictions to draw: {run.log.controller} predicts none\n")
        return
    from twip.plots import save_predictions

    try:
        save_predictions(run.log, predictions, out_dir / "predictions.png", run.pushes,
                         title=f"{run.scenario.name}: predictions of {run.log.controller}")
    except ImportError as exc:
        err.write(f"twip: predictions skipped: {exc}\n")
        return
    out.write(f"predictions: {out_dir / 'predictions.png'} ({len(predictions)} ticks)\n")


def record_video(out_dir: Path, path: Path, frames: int | None, fps: float, renderer: str,
                 size: tuple[int, int] | None) -> None:
    """Add the video to the run's summary.json (``"video"``: path, frames, fps, renderer)."""
    summary_path = out_dir / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary["video"] = {"path": str(path), "frames": frames, "fps": fps, "renderer": renderer,
                        "size": list(size) if size else None,
                        "overlay": "time stamp and pushes"}
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
