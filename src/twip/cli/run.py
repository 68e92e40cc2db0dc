"""``twip run``: a scenario in closed loop, its outputs written.

The path of a run, in the order it happens: `resolve_scenario` (SCENARIO or
``--config``, the overrides), `apply_robot_options`, the checks before the simulation
(video options, controller, run length, plant, output folder), then
[`run_scenario`][twip.scenarios.run_scenario], which builds the loop's parts
([`twip.scenario_build`][twip.scenario_build]) and runs
[`run_closed_loop`][twip.closed_loop.run_closed_loop] on the plant; last the outputs
(`write_outputs`) and the summary table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from twip.cli.folders import default_out_dir, prepare_out_dir
from twip.cli.live_options import add_live_arguments, build_live_options
from twip.cli.outputs import write_outputs, write_predictions
from twip.cli.priority import realtime_priority
from twip.cli.progress import ProgressBar
from twip.cli.robot_options import add_robot_arguments, apply_robot_options
from twip.cli.scenario_args import (
    add_scenario_arguments,
    build_scenario_plant,
    check_run_length,
    resolve_scenario,
    solver_choices,
)
from twip.cli.summary import format_summary, write_robot_lines
from twip.cli.video import VIDEO_FPS, VIDEO_SIZE, resolve_video, write_video
from twip.controllers import CONTROLLERS
from twip.plants import PLANTS
from twip.scenarios import Scenario, run_scenario
from twip.simulation import Observation, TWIPPlant

#: Exit status of ``twip run --fail-on-fall`` when the robot fell.
EXIT_FELL: int = 3



def add_run_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip run`` and return its parser."""
    run = commands.add_parser(
        "run",
        help="run a scenario and write its log, summary, config and figures",
        description="Run a scenario in closed loop and write its outputs.",
    )
    add_scenario_arguments(run, "output directory (default runs/<scenario>-<timestamp>/)")
    run.add_argument("--solver", metavar="NAME",
                     help=f"QP solver of the MPC: {solver_choices()} "
                          "(settings['solver'])")
    run.add_argument("--controller", metavar="NAME",
                     help=f"controller ({', '.join(sorted(CONTROLLERS))})")
    run.add_argument("--plant", metavar="NAME",
                     help=f"plant ({', '.join(sorted(PLANTS))}; default: the scenario's, builtin)")
    run.add_argument("--seed", metavar="N", type=int, help="seed of the random pushes")
    run.add_argument("--duration", metavar="S", type=float, help="simulated duration in s")
    run.add_argument("--no-plots", action="store_true", help="write no figures")
    run.add_argument("--animate", action="store_true", help="also write animation.gif")
    run.add_argument("--video", metavar="PATH", type=Path,
                     help="render the run offscreen into PATH (.mp4 or .gif); needs --plant mujoco")
    run.add_argument("--video-fps", metavar="HZ", type=float, default=VIDEO_FPS,
                     help=f"video frames per simulated second (default {VIDEO_FPS:g})")
    run.add_argument("--video-size", metavar="WxH", default="{}x{}".format(*VIDEO_SIZE),
                     help="video frame size in pixels (default {}x{})".format(*VIDEO_SIZE))
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--fail-on-fall", action="store_true",
                     help=f"exit with status {EXIT_FELL} when the robot fell (default: 0)")
    run.add_argument("--overwrite", action="store_true",
                     help="write into an existing, non-empty --out folder")
    run.add_argument("--predictions", action="store_true",
                     help="also draw predictions.png: the MPC's predicted pitch and speed "
                          "at a few ticks over the actual ones")
    add_robot_arguments(run)
    add_live_arguments(run)
    return run


def _warm_up(scenario: Scenario, plant: Any, controller: Any, err: TextIO, *,
             quiet: bool, python_path: bool = False) -> None:
    """Two untimed ticks of the run's own path: its wall time then excludes the kernels' load.

    The kernels are compiled, or loaded from the cache, on their first call. On the
    built-in plant the scenario runs for two control periods on the same plant and
    controller ([`run_scenario`][twip.scenarios.run_scenario]: the controller in its
    wrappers, the disturbance observer's first update on the second tick, the plant's
    compiled step).
    With ``python_path`` (a real-time or live run, whose loop steps the built-in plant
    in Python) the plant's own step is warmed too. On another plant only the
    controller's step runs. The run resets the plant and the controller, so this leaves
    no trace in the results.
    """
    start = time.perf_counter()
    period = float(controller.control_period)
    if isinstance(plant, TWIPPlant):
        run_scenario(scenario.replace(duration=2.0 * period), plant=plant, controller=controller)
        if python_path:
            plant.reset(scenario.initial_state())
            plant.step(np.zeros(2), period)
    else:  # another engine keeps its state (a video's frames): the controller's step alone
        state = scenario.initial_state()
        controller.control(Observation(time=0.0, state=state),
                           scenario.build_reference(scenario.build_params()))
    controller.reset()
    if not quiet and time.perf_counter() - start > 2.0:
        err.write("twip: compiled the numba kernels (first run only; cached on disk)\n")


def command_run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """Run a scenario and write its outputs (and the video with ``--video``)."""
    scenario = resolve_scenario(args)
    scenario = apply_robot_options(args, scenario, out)
    video = resolve_video(args, scenario) if args.video is not None else None
    controller = scenario.build_controller()  # unknown settings fail before the run
    check_run_length(scenario, float(controller.control_period))
    plant = build_scenario_plant(scenario)
    # the output folder is checked (and claimed) before the simulation, not after it
    out_dir = (prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
               if args.out is not None else default_out_dir(scenario))
    live_run = bool(getattr(args, "realtime", False) or getattr(args, "show", False))
    _warm_up(scenario, plant, controller, err, quiet=args.quiet, python_path=live_run)
    recorder = None
    if video is not None and scenario.plant == "mujoco":
        _, fps, width, height = video
        recorder = plant.record(fps=fps, width=width, height=height)  # RenderError: exit 2
    recorder_of_predictions = None
    if getattr(args, "predictions", False):
        from twip.predictions import PredictionRecorder, snapshot_times

        recorder_of_predictions = PredictionRecorder(
            controller, snapshot_times(scenario.duration, scenario.build_pushes()))
        controller = recorder_of_predictions
    label = f"{scenario.name} ({controller.name}, {scenario.plant})"
    bar = None if args.quiet else ProgressBar(label, err)
    loop_options, live = build_live_options(args, scenario, plant, err)
    try:
        with realtime_priority(args, err):
            run = run_scenario(scenario, plant=plant, controller=controller, progress=bar,
                               **loop_options)
    finally:
        if bar is not None:
            bar.close()
        if recorder is not None:
            plant.stop_recording()
        if live is not None:
            live.close()
    summary = write_outputs(run, out_dir, plots=not args.no_plots, animate=args.animate, err=err,
                            robot_file=getattr(args, "robot", None))
    if recorder_of_predictions is not None:
        write_predictions(run, recorder_of_predictions.predictions, out_dir, out, err)
    out.write(format_summary(summary) + "\n")
    write_robot_lines(run, summary, out)
    if video is not None and not write_video(video, recorder, run, out_dir, out, err):
        return 1
    out.write(f"outputs in {out_dir}\n")
    if run.log.error is not None:
        err.write(f"twip: the run ended early at t = {run.log.simulated_time:.2f} s: "
                  f"{run.log.error} (log, summary and figures written up to then)\n")
        return 1
    if getattr(args, "fail_on_fall", False) and summary["metrics"]["fell"]:
        err.write(f"twip: the robot fell (--fail-on-fall): exit status {EXIT_FELL}\n")
        return EXIT_FELL
    return 0
