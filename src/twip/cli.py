"""The ``twip`` command line: list the scenarios, run one, write its outputs.

.. code-block:: text

    twip list
    twip run [SCENARIO] [--out DIR] [--config FILE] [--solver NAME] [--controller NAME]
             [--plant NAME] [--seed N] [--duration S] [--no-plots] [--animate]
             [--video PATH [--video-fps HZ] [--video-size WxH]] [--realtime] [--show]
    twip compare-plants [SCENARIO] [--out DIR] [--config FILE] [--controller NAME]
             [--solver NAME] [--seed N] [--duration S] [--no-plots]
    twip bench BENCHMARK [--out DIR]

``twip run`` writes into DIR (default ``runs/<scenario>-<timestamp>/``): ``log.csv``
(one row per control tick), ``summary.json`` (metrics and metadata), ``config.toml``
(``twip run --config DIR/config.toml`` repeats the run exactly, on the same plant),
the figures as PNG, and ``animation.gif`` with ``--animate``. ``--plant mujoco`` runs
on the MuJoCo plant (:mod:`twip.plants.mujoco`), and ``--video PATH`` (MuJoCo only)
renders the run offscreen into an MP4 or GIF. ``twip compare-plants`` runs the same
controller on the built-in and the MuJoCo plants and writes an overlay figure and
the largest differences (see :mod:`twip.compare`). Errors in the arguments or the
configuration print the usage line and one error line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from twip.config_io import write_toml
from twip.controllers import CONTROLLERS
from twip.exceptions import ConfigError, TwipError
from twip.metrics import build_summary
from twip.plants import PLANTS
from twip.scenarios import (
    SCENARIOS,
    Scenario,
    ScenarioRun,
    build_run_config,
    get_scenario,
    run_scenario,
)
from twip.simulation import Observation, TWIPPlant

#: QP solvers ``--solver`` accepts when ``twip.solvers`` (SOLVERS) cannot be imported.
QP_SOLVERS: tuple[str, ...] = ("daqp", "osqp", "piqp", "clarabel", "quadprog")
#: Default frame rate of ``--video`` in [frames/s] of simulated time.
VIDEO_FPS: float = 25.0
#: Default frame size of ``--video``: width, height in pixels.
VIDEO_SIZE: tuple[int, int] = (480, 360)
#: Video file suffixes ``--video`` writes.
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".gif")


def solver_names() -> tuple[str, ...]:
    """Return the solver names the MPC accepts: those of ``twip.solvers.SOLVERS``."""
    try:
        from twip.solvers import SOLVERS
    except ImportError:
        return QP_SOLVERS
    return tuple(SOLVERS) or QP_SOLVERS


class ProgressBar:
    """A minimal progress bar on a terminal, redrawn at most every percent.

    It draws nothing when the stream is not a terminal (a log file, a pipe).

    Args:
        label: Text before the bar.
        stream: Where to draw (stderr by default).
        width: Number of characters of the bar.
    """

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._last = -1
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, elapsed: float, total: float) -> None:
        """Redraw for ``elapsed`` of ``total`` simulated seconds."""
        if not self.enabled:
            return
        fraction = min(1.0, max(0.0, elapsed / total)) if total > 0 else 1.0
        percent = int(100 * fraction)
        if percent == self._last:
            return
        self._last = percent
        filled = round(self.width * fraction)
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {percent:3d}%  t = {elapsed:5.1f}/{total:.1f} s")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        if self._last >= 0:
            self.stream.write("\n")
            self.stream.flush()


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``twip``."""
    return build_parsers()[0]


def build_parsers() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """Return the parser of ``twip`` and its sub-command parsers by name."""
    parser = argparse.ArgumentParser(
        prog="twip",
        description="Simulate the two-wheeled inverted pendulum experiments of Shen & Hong.",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True
    listing = commands.add_parser("list", help="list the scenarios, one line each")
    run = commands.add_parser(
        "run",
        help="run a scenario and write its log, summary, config and figures",
        description="Run a scenario in closed loop and write its outputs.",
    )
    run.add_argument(
        "scenario", nargs="?", metavar="SCENARIO",
        help=f"scenario name ({', '.join(SCENARIOS)}); omit with --config",
    )
    run.add_argument("--out", metavar="DIR", type=Path,
                     help="output directory (default runs/<scenario>-<timestamp>/)")
    run.add_argument("--config", metavar="FILE", type=Path,
                     help="scenario TOML file, e.g. a previous run's config.toml")
    run.add_argument("--solver", metavar="NAME", help="QP solver of the MPC (settings['solver'])")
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
    add_robot_arguments(run)
    add_live_arguments(run)
    compare = commands.add_parser(
        "compare-plants",
        help="run a scenario on the built-in and the MuJoCo plants and compare them",
        description="Run the same controller on the built-in and the MuJoCo plants; write "
                    "an overlay figure and the largest differences in pitch, speed and yaw.",
    )
    compare.add_argument(
        "scenario", nargs="?", metavar="SCENARIO",
        help=f"scenario name ({', '.join(SCENARIOS)}); omit with --config",
    )
    compare.add_argument("--out", metavar="DIR", type=Path,
                         help="output directory (default runs/compare-<scenario>-<timestamp>/)")
    compare.add_argument("--config", metavar="FILE", type=Path,
                         help="scenario TOML file, e.g. a previous run's config.toml")
    compare.add_argument("--controller", metavar="NAME",
                         help=f"controller ({', '.join(sorted(CONTROLLERS))}; default dmd-mpc)")
    compare.add_argument("--solver", metavar="NAME",
                         help="QP solver of the MPC (settings['solver'])")
    compare.add_argument("--seed", metavar="N", type=int, help="seed of the random pushes")
    compare.add_argument("--duration", metavar="S", type=float,
                         help="simulated duration in s")
    compare.add_argument("--no-plots", action="store_true", help="write no figure")
    compare.add_argument("--quiet", action="store_true", help="no progress bar")
    bench = commands.add_parser(
        "bench", help="benchmarks: step time, push envelope, real-time factor",
        description="Run a benchmark; results are printed and saved as JSON and markdown.",
    )
    bench.add_argument("benchmark", choices=BENCHMARKS, metavar="BENCHMARK",
                       help=f"one of {', '.join(BENCHMARKS)}")
    bench.add_argument("--out", metavar="DIR", type=Path, default=Path("runs/bench"),
                       help="output directory (default runs/bench)")
    importer = add_import_parser(commands)
    return parser, {"list": listing, "run": run, "compare-plants": compare, "bench": bench,
                    "import-robot": importer}


#: The benchmarks of ``twip bench``.
BENCHMARKS: tuple[str, ...] = ("step-time", "push-envelope", "realtime")


def command_bench(args: argparse.Namespace) -> int:
    """Run a benchmark and write its report."""
    from twip import bench

    runners: dict[str, Callable[[Path], Any]] = {
        "step-time": bench.main_step_time,
        "push-envelope": bench.main_push_envelope,
        "realtime": bench.main_realtime,
    }
    runners[args.benchmark](args.out)
    print(f"outputs in {args.out}")
    return 0


def command_list(out: TextIO) -> int:
    """Print the scenarios, one line each."""
    width = max(len(name) for name in SCENARIOS)
    for name, scenario in SCENARIOS.items():
        text = textwrap.shorten(scenario.description, width=96 - width, placeholder=" …")
        out.write(f"{name:<{width}}  {scenario.duration:4.0f} s  {text}\n")
    return 0


def resolve_scenario(args: argparse.Namespace) -> Scenario:
    """Return the scenario named or loaded by ``args``, with the overrides applied.

    Raises:
        TwipError: On an unknown scenario, controller or solver, or a bad config file.
    """
    if args.config is not None and args.scenario is not None:
        raise ConfigError(
            f"give either SCENARIO ({args.scenario!r}) or --config ({str(args.config)!r}), not both"
        )
    if args.config is not None:
        scenario = Scenario.from_toml(args.config)
    elif args.scenario is not None:
        scenario = get_scenario(args.scenario)
    else:
        raise ConfigError(
            f"give a SCENARIO ({', '.join(SCENARIOS)}) or --config FILE"
        )
    if args.solver is not None and args.solver not in solver_names():
        raise ConfigError(
            f"unknown solver {args.solver!r}; valid choices are: {', '.join(solver_names())}"
        )
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: expected a duration > 0 s")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed {args.seed}: expected an integer >= 0")
    return scenario.with_overrides(
        controller=args.controller, seed=args.seed, duration=args.duration, solver=args.solver,
        plant=getattr(args, "plant", None),
    )


def _default_out(scenario: Scenario, prefix: str = "") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{prefix}{scenario.name}-{stamp}"


def resolve_video(args: argparse.Namespace, scenario: Scenario) -> tuple[Path, float, int, int]:
    """Return the ``--video`` path, frame rate in [Hz], width and height in pixels.

    Raises:
        ConfigError: If the plant is not MuJoCo, the suffix is not .mp4 or .gif, the
            frame rate is not positive, or the size is not ``WxH``.
    """
    path = args.video
    if scenario.plant != "mujoco":
        raise ConfigError(
            f"--video {str(path)!r} needs the MuJoCo plant, but the plant is "
            f"{scenario.plant!r}: add --plant mujoco"
        )
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(
            f"--video {str(path)!r}: expected a file name ending in {' or '.join(VIDEO_SUFFIXES)}"
        )
    fps = args.video_fps
    if not (isinstance(fps, float) and 0.0 < fps <= 1000.0):
        raise ConfigError(f"--video-fps {fps}: expected a frame rate in (0, 1000] Hz")
    try:
        width, height = (int(part) for part in args.video_size.lower().split("x"))
    except ValueError:
        raise ConfigError(
            f"--video-size {args.video_size!r}: expected WIDTHxHEIGHT in pixels, e.g. 480x360"
        ) from None
    if not (16 <= width <= 1920 and 16 <= height <= 1088):
        raise ConfigError(
            f"--video-size {args.video_size!r}: expected 16..1920 x 16..1088 pixels"
        )
    return path, float(fps), width, height


def write_outputs(run: ScenarioRun, out_dir: Path, *, plots: bool, animate: bool,
                  err: TextIO) -> dict[str, Any]:
    """Write log.csv, summary.json, config.toml and the figures; return the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    config = build_run_config(run)
    write_toml(out_dir / "config.toml", config)
    run.log.write_csv(out_dir / "log.csv")
    summary = build_summary(
        run.log, run.pushes, config, run.scenario.seed, scenario=run.scenario.name,
        plant=run.scenario.plant,
    )
    summary.update(robot_summary(run))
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


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g} {unit}".rstrip()
    return f"{value} {unit}".rstrip()


def format_summary(summary: dict[str, Any]) -> str:
    """Return the end-of-run table of the main metrics."""
    m = summary["metrics"]
    recoveries = m["recovery_times"]
    recovery_text = (
        ", ".join("—" if r is None else f"{r:.2f}" for r in recoveries) + " s"
        if recoveries
        else "—"
    )
    rows = [
        ("fell", _fmt(m["fell"]) + (f" at t = {m['fall_time']:.2f} s" if m["fell"] else "")),
        ("max |pitch|", _fmt(m["max_abs_pitch"], "rad")),
        ("recovery after each push", recovery_text),
        ("RMS velocity error", _fmt(m["rms_velocity_error"], "m/s")),
        ("  outside step transients", _fmt(m["rms_velocity_error_steady"], "m/s")),
        ("RMS yaw-rate error", _fmt(m["rms_yaw_rate_error"], "rad/s")),
        ("RMS yaw error", _fmt(m["rms_yaw_error"], "rad")),
        ("RMS / max path error",
         f"{_fmt(m['rms_path_error'], 'm')} / {_fmt(m['max_path_error'], 'm')}"),
        ("max |torque|", _fmt(m["max_abs_torque"], "N·m")),
        ("max motor speed", _fmt(m["max_motor_speed"], "rad/s")),
        ("max friction ratio |f|/n", _fmt(m["max_friction_ratio"])),
        ("max wheel slip speed", _fmt(m.get("max_slip_speed"), "m/s")),
        ("QP failures / fallback ticks", f"{m['qp_failures']} / {m['fallback_ticks']}"),
        ("step time median / p99", f"{_fmt(m['step_time_median_us'], 'µs')} / "
                                   f"{_fmt(m['step_time_p99_us'], 'µs')}"),
        ("wall time", f"{_fmt(m['wall_time'], 's')} ({_fmt(m['real_time_factor'])}× real time)"),
    ]
    rows.extend(loop_summary_rows(m))
    width = max(len(name) for name, _ in rows)
    header = (
        f"{summary['scenario']} with {summary['controller']} on the "
        f"{summary.get('plant', 'builtin')} plant: {m['simulated_time']:.2f} s simulated"
    )
    return "\n".join([header, *(f"  {name:<{width}}  {value}" for name, value in rows)])


def build_scenario_plant(scenario: Scenario) -> Any:
    """Return the scenario's plant; a missing optional package becomes a ConfigError."""
    try:
        return scenario.build_plant()
    except ImportError as exc:
        raise ConfigError(f"plant {scenario.plant!r} is unavailable: {exc}") from exc


def _warm_up(scenario: Scenario, plant: Any, controller: Any, err: TextIO, *,
             quiet: bool) -> None:
    """One untimed tick, so that the run's wall time excludes the one-off numba compilation.

    The run resets the plant and the controller, so this leaves no trace in the results.
    """
    start = time.perf_counter()
    observation = Observation(time=0.0, state=scenario.initial_state())
    tau = controller.control(observation, scenario.build_reference(scenario.build_params()))
    controller.reset()
    if isinstance(plant, TWIPPlant):  # its right-hand side is compiled too
        plant.reset(observation.state)
        plant.step(tau, controller.control_period)
    if not quiet and time.perf_counter() - start > 2.0:
        err.write("twip: compiled the numba kernels (first run only; cached on disk)\n")


def command_run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """Run a scenario and write its outputs (and the video with ``--video``)."""
    scenario = resolve_scenario(args)
    scenario = apply_robot_options(args, scenario, out)
    video = resolve_video(args, scenario) if args.video is not None else None
    controller = scenario.build_controller()  # unknown settings fail before the run
    plant = build_scenario_plant(scenario)
    _warm_up(scenario, plant, controller, err, quiet=args.quiet)
    recorder = None
    if video is not None:
        _, fps, width, height = video
        recorder = plant.record(fps=fps, width=width, height=height)  # RenderError: exit 2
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
    out_dir = args.out if args.out is not None else _default_out(scenario)
    summary = write_outputs(run, out_dir, plots=not args.no_plots, animate=args.animate, err=err)
    out.write(format_summary(summary) + "\n")
    write_robot_lines(run, summary, out)
    if recorder is not None and video is not None:
        try:
            written = recorder.save(video[0])
        except ImportError as exc:
            err.write(f"twip: video not written: {exc}\n")
            return 1
        out.write(f"video: {written} ({len(recorder.frames)} frames at {recorder.fps:g} fps)\n")
    out.write(f"outputs in {out_dir}\n")
    if run.log.error is not None:
        err.write(f"twip: the run ended early at t = {run.log.simulated_time:.2f} s: "
                  f"{run.log.error} (log, summary and figures written up to then)\n")
        return 1
    return 0


# --- twip run --realtime / --show ----------------------------------------------------------
def add_live_arguments(run: argparse.ArgumentParser) -> None:
    """Add ``--realtime`` and ``--show`` to the ``run`` parser."""
    run.add_argument("--realtime", action="store_true",
                     help="run against the wall clock at the control rate (twip.realtime); "
                          "the summary shows the loop rate, jitter and missed deadlines")
    run.add_argument("--show", action="store_true",
                     help="live view: MuJoCo's viewer (MuJoCo plant) and a live figure of "
                          "pitch, speed and torques (needs a display)")


def build_live_options(args: argparse.Namespace, scenario: Scenario, plant: Any,
                       err: TextIO) -> tuple[dict[str, Any], Any]:
    """Return the loop options of ``--realtime``/``--show`` and the opened live view.

    Without a display, ``--show`` prints one line and the run goes on without it.
    """
    options: dict[str, Any] = {}
    if getattr(args, "realtime", False):
        from twip.realtime import WallClock

        _warm_up_pushes(scenario, plant)
        options["clock"] = WallClock()
    live = None
    if getattr(args, "show", False):
        from twip.live import DisplayError, LiveView

        params = scenario.build_params()
        view = LiveView(params.max_torque, scenario.duration, plant=plant,
                        title=f"{scenario.name} ({scenario.controller}, {scenario.plant})")
        try:
            live = view.start()
        except DisplayError as exc:
            err.write(f"twip: --show: {exc}; running without the live view\n")
        else:
            options["observers"] = (live,)
    return options, live


def realtime_priority(args: argparse.Namespace, err: TextIO) -> Any:
    """Return the context of the run: the real-time scheduler with ``--realtime``.

    Prints one line saying which scheduling policy the loop got.
    """
    import contextlib

    if not getattr(args, "realtime", False):
        return contextlib.nullcontext()
    from twip.realtime import RealtimePriority

    class _Reporting(RealtimePriority):
        def __enter__(self) -> RealtimePriority:
            super().__enter__()
            if not args.quiet:
                err.write(f"twip: --realtime: loop scheduled {self.policy}\n")
            return self

    return _Reporting()


def _warm_up_pushes(scenario: Scenario, plant: Any) -> None:
    """Step the plant once under each of the scenario's pushes before a real-time run.

    The first step under a push loads the compiled kernels for push rows (about 10 ms
    from numba's cache), which would make the tick at the first push miss its deadline.
    The run resets the plant, so this leaves no trace in the results.
    """
    pushes = scenario.build_pushes(scenario.build_params())
    if not pushes:
        return
    state = scenario.initial_state()
    first = min(pushes, key=lambda push: push.start)
    plant.reset(state, first.start)
    plant.step([0.0, 0.0], min(0.01, first.duration), [first])
    plant.reset(state, 0.0)


def loop_summary_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """Rows of the loop statistics for :func:`format_summary`, for runs on a wall clock."""
    if not m.get("lateness_max_us"):  # simulated time: every lateness is 0
        return []
    return [
        ("loop rate", _fmt(m.get("loop_rate_hz"), "Hz", 5)),
        ("tick lateness median / p99",
         f"{_fmt(m.get('lateness_median_us'), 'µs')} / {_fmt(m.get('lateness_p99_us'), 'µs')}"
         f" (max {_fmt(m.get('lateness_max_us'), 'µs')})"),
        ("missed deadlines", f"{m.get('deadline_misses', 0)}"),
    ]


def command_compare(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """Run a scenario on both plants, print and write the largest differences."""
    from twip.compare import PLANT_PAIR, compare_plants, format_differences, write_comparison

    scenario = resolve_scenario(args)
    scenario.build_controller()  # unknown settings fail before the runs
    plants = {}
    for name in PLANT_PAIR:
        plants[name] = build_scenario_plant(scenario.replace(plant=name))

    def progress(name: str) -> ProgressBar | None:
        return None if args.quiet else ProgressBar(f"{scenario.name} on {name}", err)

    comparison = compare_plants(scenario, plants=plants, progress=progress)
    out_dir = args.out if args.out is not None else _default_out(scenario, "compare-")
    written = write_comparison(comparison, out_dir, plots=not args.no_plots, err=err)
    out.write(format_differences(comparison) + "\n")
    for path in written:
        out.write(f"wrote {path}\n")
    out.write(f"outputs in {out_dir}\n")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``twip`` with ``argv`` (``sys.argv[1:]`` if None) and return the exit status."""
    parser, commands = build_parsers()
    try:
        args = parser.parse_args(argv)
        if args.command == "list":
            return command_list(sys.stdout)
        try:
            if args.command == "import-robot":
                return command_import(args, sys.stdout)
            if args.command == "bench":
                return command_bench(args)
            if args.command == "compare-plants":
                return command_compare(args, sys.stdout, sys.stderr)
            return command_run(args, sys.stdout, sys.stderr)
        except TwipError as exc:
            commands[args.command].error(str(exc))
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    return 0


# --- your own robot: twip import-robot, twip run --robot/--model -----------------------------


def add_robot_arguments(run: argparse.ArgumentParser) -> None:
    """Add ``--robot``, ``--model`` and ``--no-push-scaling`` to ``twip run``."""
    run.add_argument("--robot", metavar="FILE", type=Path,
                     help="robot parameters: a TOML file with a [robot] table, e.g. written "
                          "by twip import-robot")
    run.add_argument("--model", metavar="MODEL", type=Path,
                     help="simulate this URDF or MJCF robot model itself (needs --plant mujoco)")
    run.add_argument("--no-push-scaling", action="store_true",
                     help="keep the scenario's push forces (by default they are scaled by the "
                          "robot's weight over the paper's robot's)")


def add_import_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip import-robot`` and return its parser."""
    importer = commands.add_parser(
        "import-robot",
        help="derive the robot parameters from a URDF or MJCF model file",
        description="Read a URDF or MJCF model with MuJoCo, lock every joint but the two "
                    "wheels', derive every robot parameter and write a [robot] table.",
    )
    importer.add_argument("model", metavar="MODEL", type=Path, help="URDF or MJCF file")
    importer.add_argument("--out", metavar="FILE", type=Path, default=Path("robot.toml"),
                          help="TOML file to write (default robot.toml)")
    importer.add_argument("--wheels", metavar="RIGHT,LEFT",
                          help="the two wheel joints (default: the two hinges named *wheel*)")
    importer.add_argument("--body", metavar="NAME", help="the body (default: the wheels' root)")
    importer.add_argument("--posture", metavar="JOINT=VALUE,...",
                          help="lock these joints at these angles [rad] / positions [m] "
                               "(default: the model's zero posture)")
    importer.add_argument("--wheel-radius", metavar="M", type=float,
                          help="wheel radius (default: from the wheels' collision geometry)")
    importer.add_argument("--max-torque", metavar="N_M", type=float,
                          help="motor torque limit (default: the wheel actuators or joint limits)")
    importer.add_argument("--max-motor-speed", metavar="RAD_S", type=float,
                          help="motor speed limit (default: the URDF <limit velocity>)")
    importer.add_argument("--friction", metavar="MU", type=float,
                          help="wheel-ground friction (default: the wheels' geom friction)")
    return importer


def _import_options(args: argparse.Namespace) -> dict[str, Any]:
    posture: dict[str, float] = {}
    if args.posture:
        for item in args.posture.split(","):
            name, _, value = item.partition("=")
            try:
                posture[name.strip()] = float(value)
            except ValueError:
                raise ConfigError(
                    f"--posture {args.posture!r}: expected JOINT=VALUE,... with numbers"
                ) from None
    wheels = None
    if args.wheels:
        wheels = [w.strip() for w in args.wheels.split(",")]
        if len(wheels) != 2:
            raise ConfigError(f"--wheels {args.wheels!r}: expected RIGHT,LEFT (two joint names)")
    return dict(wheels=wheels, body=args.body, posture=posture or None,
                wheel_radius=args.wheel_radius, max_torque=args.max_torque,
                max_motor_speed=args.max_motor_speed, friction_coefficient=args.friction)


def command_import(args: argparse.Namespace, out: TextIO) -> int:
    """Import a robot model file, print every value with its source, write the TOML."""
    from twip.robot_import import import_robot

    try:
        imported = import_robot(args.model, **_import_options(args))
    except ImportError as exc:
        raise ConfigError(str(exc)) from exc
    out.write(imported.report() + "\n")
    imported.to_toml(args.out)
    out.write(f"wrote {args.out} ([robot] and [robot_model]); run it with: twip run "
              f"station-keeping --robot {args.out} --plant mujoco --model {args.model}\n")
    return 0


def apply_robot_options(args: argparse.Namespace, scenario: Scenario, out: TextIO) -> Scenario:
    """Return the scenario with ``--robot``, ``--model`` and ``--no-push-scaling`` applied.

    ``--robot FILE`` sets every robot parameter. ``--model MODEL`` makes the MuJoCo plant
    simulate the model file itself; without ``--robot`` the parameters are imported from
    it (as ``twip import-robot`` would). An imported file's suggested MPC sampling period
    is used unless the scenario sets one.

    Raises:
        ConfigError: If ``--model`` is given without the MuJoCo plant, or a file is bad.
    """
    from twip.params import RobotParams
    from twip.robot_import import RobotConventions, import_robot, read_conventions

    robot = getattr(args, "robot", None)
    model = getattr(args, "model", None)
    if getattr(args, "no_push_scaling", False):
        scenario = scenario.replace(scale_pushes=False)
    conventions: RobotConventions | None = None
    if robot is not None:
        params = RobotParams.from_toml(robot)
        conventions = read_conventions(robot)
        scenario = scenario.replace(robot=params.to_dict())
        out.write(f"robot: {robot} ({params.total_mass:.4g} kg)\n")
    if model is not None:
        if scenario.plant != "mujoco":
            raise ConfigError(
                f"--model {str(model)!r} is simulated by MuJoCo, but the plant is "
                f"{scenario.plant!r}: add --plant mujoco"
            )
        settings = dict(scenario.plant_settings.get("mujoco", {}))
        settings["model"] = str(model)
        if conventions is None:
            try:
                imported = import_robot(model)
            except ImportError as exc:
                raise ConfigError(str(exc)) from exc
            except TwipError as exc:
                raise ConfigError(
                    f"{exc} (twip run imports the model itself without --robot; run "
                    "twip import-robot with that option and pass --robot robot.toml)"
                ) from exc
            conventions = imported.conventions
            scenario = scenario.replace(robot=imported.params.to_dict())
            out.write(f"robot: parameters imported from {model} "
                      f"({imported.params.total_mass:.4g} kg; twip import-robot lists them)\n")
        settings.update(wheels=list(conventions.wheel_joints), body=conventions.body)
        if conventions.posture:
            settings["posture"] = dict(conventions.posture)
        plant_settings = {k: dict(v) for k, v in scenario.plant_settings.items()}
        plant_settings["mujoco"] = settings
        scenario = scenario.replace(plant_settings=plant_settings)
    if conventions is not None and scenario.controller == "dmd-mpc":
        current = dict(scenario.controller_settings.get("dmd-mpc", {}))
        if "sampling_period" not in current:
            current["sampling_period"] = conventions.suggested_sampling_period
            controller_settings = {k: dict(v) for k, v in scenario.controller_settings.items()}
            controller_settings["dmd-mpc"] = current
            scenario = scenario.replace(controller_settings=controller_settings)
            out.write(f"controller: sampling_period = {conventions.suggested_sampling_period:g} s "
                      "(suggested by the import: the paper's 0.1 s scaled by sqrt(L/g))\n")
    return scenario


def robot_summary(run: ScenarioRun) -> dict[str, Any]:
    """Return the summary.json entries of the robot: push scale, contact losses."""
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
