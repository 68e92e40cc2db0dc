"""``twip compare-plants``: one controller on the built-in and the MuJoCo plants."""

from __future__ import annotations

import argparse
from typing import Any, TextIO

from twip.cli.folders import default_out_dir, prepare_out_dir
from twip.cli.progress import ProgressBar
from twip.cli.scenario_args import (
    add_scenario_arguments,
    build_scenario_plant,
    check_run_length,
    resolve_scenario,
    solver_choices,
)
from twip.controllers import CONTROLLERS


def add_compare_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip compare-plants`` and return its parser."""
    compare = commands.add_parser(
        "compare-plants",
        help="run a scenario on the built-in and the MuJoCo plants and compare them",
        description="Run the same controller on the built-in and the MuJoCo plants; write "
                    "an overlay figure and the largest differences in pitch, speed and yaw.",
    )
    add_scenario_arguments(compare,
                           "output directory (default runs/compare-<scenario>-<timestamp>/)")
    compare.add_argument("--controller", metavar="NAME",
                         help=f"controller ({', '.join(sorted(CONTROLLERS))}; default dmd-mpc)")
    compare.add_argument("--solver", metavar="NAME",
                         help=f"QP solver of the MPC: {solver_choices()} "
                              "(settings['solver'])")
    compare.add_argument("--seed", metavar="N", type=int, help="seed of the random pushes")
    compare.add_argument("--duration", metavar="S", type=float,
                         help="simulated duration in s")
    compare.add_argument("--no-plots", action="store_true", help="write no figure")
    compare.add_argument("--quiet", action="store_true", help="no progress bar")
    compare.add_argument("--overwrite", action="store_true",
                         help="write into an existing, non-empty --out folder")
    return compare


def command_compare(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """Run a scenario on both plants, print and write the largest differences."""
    from twip.compare import PLANT_PAIR, compare_plants, format_differences, write_comparison

    scenario = resolve_scenario(args)
    check_run_length(scenario, float(scenario.build_controller().control_period))
    plants = {}
    for name in PLANT_PAIR:
        plants[name] = build_scenario_plant(scenario.replace(plant=name))
    out_dir = (prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
               if args.out is not None else default_out_dir(scenario, "compare-"))

    def progress(name: str) -> ProgressBar | None:
        return None if args.quiet else ProgressBar(f"{scenario.name} on {name}", err)

    comparison = compare_plants(scenario, plants=plants, progress=progress)
    written = write_comparison(comparison, out_dir, plots=not args.no_plots, err=err)
    out.write(format_differences(comparison) + "\n")
    for path in written:
        out.write(f"wrote {path}\n")
    out.write(f"outputs in {out_dir}\n")
    return 0
