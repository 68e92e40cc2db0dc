"""``twip plot RUN_DIR``: redraw the figures of a saved run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, TextIO

from twip.cli.folders import prepare_out_dir
from twip.exceptions import ConfigError
from twip.scenarios import Scenario


def add_plot_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip plot`` and return its parser."""
    plot = commands.add_parser(
        "plot", help="redraw the figures of a saved run (twip plot RUN_DIR)",
        description="Redraw the figures of a saved run from its log.csv and config.toml "
                    "(time series, limits, solver, position, path; --animate for the GIF).",
    )
    plot.add_argument("run_dir", metavar="RUN_DIR", type=Path,
                      help="a run's output folder (holds log.csv and config.toml)")
    plot.add_argument("--out", metavar="DIR", type=Path,
                      help="where to write the figures (default RUN_DIR)")
    plot.add_argument("--animate", action="store_true", help="also write animation.gif")
    return plot


def command_plot(args: argparse.Namespace, out: TextIO) -> int:
    """Redraw the figures of the saved run in ``args.run_dir``.

    Raises:
        ConfigError: If the folder lacks log.csv or config.toml, or matplotlib is missing.
    """
    from twip.closed_loop import RunLog
    from twip.config_io import RUN_CONFIG_FILE

    run_dir: Path = args.run_dir
    if not run_dir.is_dir():
        raise ConfigError(f"RUN_DIR {str(run_dir)!r} is not a folder; expected a run's "
                          "output folder (it holds log.csv and config.toml)")
    for name in ("log.csv", RUN_CONFIG_FILE):
        if not (run_dir / name).is_file():
            raise ConfigError(f"RUN_DIR {str(run_dir)!r} has no {name}: not a run's output "
                              "folder (twip run writes one)")
    scenario = Scenario.from_toml(run_dir / RUN_CONFIG_FILE)
    settings = scenario.settings()
    period = settings.get("control_period")
    log = RunLog.read_csv(run_dir / "log.csv", float(period) if period else None)
    params = scenario.build_params()
    controller = log.controller or scenario.controller
    try:
        controller = json.loads((run_dir / "summary.json").read_text())["controller"]
    except (OSError, ValueError, KeyError):
        pass
    try:
        from twip.plots import save_figures, yaw_panel
    except ImportError as exc:
        raise ConfigError(f"twip plot needs matplotlib: {exc}") from exc
    target = prepare_out_dir(args.out, overwrite=True) if args.out is not None else run_dir
    written = save_figures(
        log, target, pushes=scenario.build_pushes(params), path=scenario.build_path(),
        params=params, yaw=yaw_panel(scenario),
        title=f"{scenario.name} ({controller}, {scenario.plant} plant)",
        animate=args.animate,
    )
    for path in written:
        out.write(f"wrote {path}\n")
    return 0
