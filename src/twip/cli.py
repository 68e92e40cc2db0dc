"""The ``twip`` command line: list the scenarios, run one, write its outputs.

.. code-block:: text

    twip list
    twip run [SCENARIO] [--out DIR] [--config FILE] [--solver NAME] [--controller NAME]
             [--plant NAME] [--seed N] [--duration S] [--no-plots] [--animate]
             [--video PATH [--video-fps HZ] [--video-size WxH]]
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
    _add_robustness_arguments(bench)
    return parser, {"list": listing, "run": run, "compare-plants": compare, "bench": bench}


# --- twip bench robustness (issue 11) ---------------------------------------------------------
def _add_robustness_arguments(bench: argparse.ArgumentParser) -> None:
    """Add the options of ``twip bench robustness`` to the bench parser."""
    group = bench.add_argument_group("robustness study (twip bench robustness)")
    group.add_argument("--trials", metavar="N", type=int, default=200,
                       help="trials per row (default 200)")
    group.add_argument("--first-trial", metavar="N", type=int, default=0,
                       help="first trial index (default 0)")
    group.add_argument("--controllers", metavar="LIST",
                       help="comma-separated controllers (default: all of the study)")
    group.add_argument("--conditions", metavar="LIST",
                       help="comma-separated conditions (default: all)")
    group.add_argument("--plants", metavar="LIST", default="builtin",
                       help="comma-separated plants (default builtin; mujoco too)")
    group.add_argument("--scheduler", metavar="ADDRESS",
                       help="Dask scheduler address (default: a LocalCluster on 127.0.0.1)")
    group.add_argument("--workers", metavar="N", type=int, default=2,
                       help="workers of the LocalCluster (default 2)")
    group.add_argument("--local", action="store_true",
                       help="run in this process, without Dask")


def command_bench_robustness(args: argparse.Namespace) -> int:
    """Run the robustness study: results appended to OUT/robustness.jsonl, table printed."""
    from twip import robustness
    from twip.exceptions import ParameterError

    def split(text: str | None, default: Sequence[str]) -> list[str]:
        return [x.strip() for x in text.split(",") if x.strip()] if text else list(default)

    if args.trials < 0 or args.first_trial < 0 or args.workers < 1:
        raise ParameterError("--trials/--first-trial/--workers",
                             (args.trials, args.first_trial, args.workers),
                             "trials >= 0, first trial >= 0, workers >= 1")
    path = Path(args.out) / "robustness.jsonl"
    client = None if args.local else robustness.start_client(args.scheduler, args.workers)
    start = time.perf_counter()
    try:
        new = robustness.run_study(
            path, controllers=split(args.controllers, robustness.STUDY_CONTROLLERS),
            conditions=split(args.conditions, tuple(robustness.CONDITIONS)),
            trials=args.trials, first_trial=args.first_trial,
            plants=split(args.plants, ("builtin",)), client=client,
            progress=lambda r: print(f"{r['controller']:>16} {r['condition']:>28} "
                                     f"{r['plant']:>8} #{r['trial']:<4} "
                                     f"{'ok' if r['success'] else 'FAIL'}", flush=True),
        )
    finally:
        if client is not None:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None and args.scheduler is None:
                cluster.close()
    elapsed = time.perf_counter() - start
    rows = robustness.summarize(robustness.read_results(path))
    table = robustness.format_table(rows)
    (Path(args.out) / "robustness.md").write_text(table + "\n")
    print(table)
    if new:
        print(f"{len(new)} new trials in {elapsed:.0f} s: {60 * len(new) / elapsed:.1f} "
              "trials per minute")
    print(f"results in {path}")
    return 0


#: The benchmarks of ``twip bench``.
BENCHMARKS: tuple[str, ...] = ("step-time", "push-envelope", "realtime", "robustness")


def command_bench(args: argparse.Namespace) -> int:
    """Run a benchmark and write its report."""
    if args.benchmark == "robustness":
        return command_bench_robustness(args)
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
    try:
        run = run_scenario(scenario, plant=plant, controller=controller, progress=bar)
    finally:
        if bar is not None:
            bar.close()
        if recorder is not None:
            plant.stop_recording()
    out_dir = args.out if args.out is not None else _default_out(scenario)
    summary = write_outputs(run, out_dir, plots=not args.no_plots, animate=args.animate, err=err)
    out.write(format_summary(summary) + "\n")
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
