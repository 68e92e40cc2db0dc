"""The ``twip`` command line: list the scenarios, run one, write its outputs.

```text
twip list
twip run [SCENARIO] [--out DIR] [--config FILE] [--solver NAME] [--controller NAME]
         [--plant NAME] [--seed N] [--duration S] [--no-plots] [--animate]
         [--video PATH [--video-fps HZ] [--video-size WxH]] [--realtime] [--show]
twip compare-plants [SCENARIO] [--out DIR] [--config FILE] [--controller NAME]
         [--solver NAME] [--seed N] [--duration S] [--no-plots]
twip bench BENCHMARK [--out DIR]
```

``twip run`` writes into DIR (default ``runs/<scenario>-<timestamp>/``): ``log.csv``
(one row per control tick), ``summary.json`` (metrics and metadata), ``config.toml``
(``twip run --config DIR/config.toml`` repeats the run exactly, on the same plant),
the figures as PNG, and ``animation.gif`` with ``--animate``. ``--plant mujoco`` runs
on the MuJoCo plant ([`twip.plants.mujoco`][twip.plants.mujoco]), and ``--video PATH`` (MuJoCo only)
renders the run offscreen into an MP4 or GIF. ``twip compare-plants`` runs the same
controller on the built-in and the MuJoCo plants and writes an overlay figure and
the largest differences (see [`twip.compare`][twip.compare]). Errors in the arguments or the
configuration print the usage line and one error line and exit with status 2.

Exit status: 0 on success; 1 when an output could not be written (the video); 2 on an
error in the arguments or the configuration (checked before the simulation starts,
including the ``--out`` folder); 3 when the robot fell and ``--fail-on-fall`` was given;
141 when the reader of the output went away (``twip list | head``). ``twip`` without a
command prints this help.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import textwrap
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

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
#: Longest simulated duration ``twip run`` accepts in [s]: the log holds one row per
#: control tick in memory (about 0.3 kB a row: 360 000 rows, about 100 MB, at 100 Hz).
MAX_DURATION: float = 3600.0
#: Exit status of ``twip run --fail-on-fall`` when the robot fell.
EXIT_FELL: int = 3
#: Exit status when the reader of the output went away (128 + SIGPIPE, as a shell reports).
EXIT_BROKEN_PIPE: int = 141


def solver_names() -> tuple[str, ...]:
    """Return the solver names the MPC accepts: those of ``twip.solvers.SOLVERS``."""
    try:
        from twip.solvers import SOLVERS
    except ImportError:
        return QP_SOLVERS
    return tuple(SOLVERS) or QP_SOLVERS


class ProgressBar:
    """A progress bar of simulated time on a terminal (tqdm), redrawn at most every percent.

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
        self._bar: Any = None

    def __call__(self, elapsed: float, total: float) -> None:
        """Redraw for ``elapsed`` of ``total`` simulated seconds."""
        if not self.enabled:
            return
        fraction = min(1.0, max(0.0, elapsed / total)) if total > 0 else 1.0
        percent = int(100 * fraction)
        if percent == self._last:
            return
        self._last = percent
        if self._bar is None:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=round(total, 6), desc=self.label, unit="s", file=self.stream,
                             ncols=len(self.label) + self.width + 40,
                             bar_format="{desc} |{bar}| {percentage:3.0f}%  "
                                        "t = {n:.1f}/{total:.1f} s  [{elapsed}<{remaining}]")
        self._bar.n = round(min(elapsed, total), 6)
        self._bar.refresh()

    def close(self) -> None:
        """End the bar's line."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``twip``."""
    return build_parsers()[0]


def build_parsers() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """Return the parser of ``twip`` and its sub-command parsers by name."""
    parser = argparse.ArgumentParser(
        prog="twip",
        description="Simulate the two-wheeled inverted pendulum experiments of Shen & Hong.",
    )
    parser.add_argument("--version", action="version", version=version_text())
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
    run.add_argument("--fail-on-fall", action="store_true",
                     help=f"exit with status {EXIT_FELL} when the robot fell (default: 0)")
    run.add_argument("--overwrite", action="store_true",
                     help="write into an existing, non-empty --out folder")
    run.add_argument("--predictions", action="store_true",
                     help="also draw predictions.png: the MPC's predicted pitch and speed "
                          "at a few ticks over the actual ones")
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
    compare.add_argument("--overwrite", action="store_true",
                         help="write into an existing, non-empty --out folder")
    bench = commands.add_parser(
        "bench", help="benchmarks: step time, push envelope, real-time factor",
        description="Run a benchmark; results are printed and saved as JSON and markdown "
                    "(and a figure for push-envelope) in a new folder per run.",
        epilog=bench_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    bench.add_argument("benchmark", choices=BENCHMARKS, metavar="BENCHMARK",
                       help=f"one of {', '.join(BENCHMARKS)}")
    bench.add_argument("--out", metavar="DIR", type=Path, default=None,
                       help="output directory (default runs/bench/<benchmark>-<timestamp>/)")
    bench.add_argument("--plant", metavar="NAME", default=None,
                       help=f"push-envelope only: the plant ({', '.join(sorted(PLANTS))}; "
                            "default builtin)")
    bench.add_argument("--overwrite", action="store_true",
                       help="write into an existing, non-empty --out folder")
    _add_robustness_arguments(bench)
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
    importer = add_import_parser(commands)
    return parser, {"list": listing, "run": run, "compare-plants": compare, "bench": bench,
                    "plot": plot, "import-robot": importer}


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
    # one folder for the study (not one per run): results are appended and resumed
    args.out = Path(args.out) if args.out is not None else Path("runs") / "bench" / "robustness"
    args.out.mkdir(parents=True, exist_ok=True)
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

#: What each benchmark measures and how long it takes (``twip bench --help``).
BENCH_HELP: dict[str, str] = {
    "step-time": "controller step time (build, solve, total; median and p99) of every "
                 "controller, formulation and QP solver on a recorded 10 s closed loop, "
                 "1000 ticks x 3 replays, and the torque error against a tight Clarabel "
                 "solve. About 1 min on 2 cores (cvxpy baselines included when installed).",
    "push-envelope": "largest 100 ms push at the top of the body (40-300 N, forward, "
                     "backward, off-centre) each controller survives from rest, and the "
                     "recovery time from 120 N. About 30 s on 2 cores on the built-in "
                     "plant, a few minutes with --plant mujoco.",
    "realtime": "wall time and real-time factor of each 20 s scenario with the DMD-MPC, "
                "solve_ivp RK45 against the compiled integrator. About 15 s.",
    "robustness": "success rate with Wilson intervals of the seeded, paired robustness study "
                  "(pushes, sensor noise, delay, plant parameter spread, sensors + estimator "
                  "+ latency compensation) per controller, on Dask (a LocalCluster, or "
                  "--scheduler ADDRESS); resumable, results appended to "
                  "runs/bench/robustness/robustness.jsonl. About 12 min for 20 trials of "
                  "every row of one controller (2 workers on 2 cores, 10-15 trials per "
                  "minute): 200 trials x 8 rows x 3 controllers take hours.",
}


def bench_epilog() -> str:
    """Return the ``twip bench --help`` text that says what each benchmark does."""
    lines = ["benchmarks:"]
    for name in BENCHMARKS:
        text = BENCH_HELP.get(name) or "(see twip.bench)"
        lines.append(f"  {name}")
        lines += textwrap.wrap(text, width=76, initial_indent="      ",
                               subsequent_indent="      ")
    lines.append("")
    lines.append("The machine's CPU, core count and package versions are recorded in the JSON.")
    return "\n".join(lines)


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
    plant = getattr(args, "plant", None)
    if plant is not None:
        if args.benchmark != "push-envelope":
            raise ConfigError(f"--plant {plant!r} applies to push-envelope only, "
                              f"not to {args.benchmark}")
        if plant not in PLANTS:
            raise ConfigError(
                f"unknown plant {plant!r}; valid choices are: {', '.join(sorted(PLANTS))}")
        if plant == "mujoco":
            build_scenario_plant(get_scenario("station-keeping").replace(plant="mujoco"))
        runners["push-envelope"] = functools.partial(bench.main_push_envelope, plant=plant)
    if args.out is not None:
        out_dir = prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
    else:
        suffix = "" if plant in (None, "builtin") else f"-{plant}"
        out_dir = unique_run_dir(Path("runs") / "bench", f"{args.benchmark}{suffix}")
    args.out = out_dir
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
        note_inherited(args.config, sys.stderr)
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


def note_inherited(path: Path, err: TextIO) -> None:
    """Say which keys a partial scenario file takes from the built-in scenario it names."""
    from twip.config_io import read_toml
    from twip.scenarios import SCENARIO_TABLE, inherited_keys

    table = read_toml(path).get(SCENARIO_TABLE)
    keys = inherited_keys(table)
    if keys and isinstance(table, dict):
        err.write(f"twip: {path}: keys not in the file are those of the built-in scenario "
                  f"{table['name']!r}: {', '.join(keys)}\n")


def _default_out(scenario: Scenario, prefix: str = "") -> Path:
    return unique_run_dir(Path("runs"), f"{prefix}{scenario.name}")


def version_text() -> str:
    """Return the ``twip --version`` line: version, distribution name, Python."""
    from twip import DISTRIBUTION, __version__

    return f"twip {__version__} (distribution {DISTRIBUTION}, Python {sys.version.split()[0]})"


def unique_run_dir(parent: Path, name: str, stamp: str | None = None) -> Path:
    """Create and return a new folder ``parent/name-<timestamp>[-n]``.

    Creating the folder claims it (``mkdir`` fails if it exists), so two runs started
    in the same second, even by two processes, get two folders: ``-2``, ``-3``, ... are
    appended as needed.

    Args:
        parent: Folder to create it in (created if missing).
        name: Stem, e.g. the scenario's name.
        stamp: Time stamp; default the local time as ``YYYYmmdd-HHMMSS``.

    Raises:
        ConfigError: If ``parent`` cannot be created or written.
    """
    stamp = stamp if stamp is not None else time.strftime("%Y%m%d-%H%M%S")
    check_writable_parent(parent)
    for n in range(1, 10_000):
        folder = parent / (f"{name}-{stamp}" if n == 1 else f"{name}-{stamp}-{n}")
        try:
            folder.mkdir(parents=True)
        except FileExistsError:
            continue
        except OSError as exc:
            raise ConfigError(f"cannot create the output folder {str(folder)!r}: {exc}") from exc
        return folder
    raise ConfigError(f"no free folder name {name}-{stamp}-n in {str(parent)!r}")


def check_writable_parent(path: Path) -> None:
    """Raise ConfigError unless ``path`` is, or can be made, a writable folder."""
    for ancestor in (path, *path.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise ConfigError(
                    f"cannot write under {str(path)!r}: {str(ancestor)!r} is a file, not a folder"
                )
            if not os.access(ancestor, os.W_OK | os.X_OK):
                raise ConfigError(
                    f"cannot write under {str(path)!r}: {str(ancestor)!r} is not writable; "
                    "choose another --out"
                )
            return


def prepare_out_dir(path: Path, *, overwrite: bool = False) -> Path:
    """Check and create the ``--out`` folder BEFORE the simulation; return it.

    Refused: a path that is an existing file, a path under a file, a place that is not
    writable, and an existing non-empty folder (another run's outputs) unless
    ``overwrite``.

    Raises:
        ConfigError: Saying which of these it is and what to do.
    """
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {str(path)!r} is an existing file; expected a folder")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise ConfigError(
            f"--out {str(path)!r} is a folder that is not empty (another run's outputs?); "
            "choose a new folder, or add --overwrite"
        )
    check_writable_parent(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {str(path)!r} cannot be created: {exc}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {str(path)!r} is not writable; choose another --out")
    return path


def check_run_length(scenario: Scenario, control_period: float) -> None:
    """Refuse runs longer than MAX_DURATION or shorter than one control tick.

    Args:
        scenario: The scenario (its ``duration`` in [s]).
        control_period: The controller's period in [s].

    Raises:
        ConfigError: Naming the duration, the bound and the fix.
    """
    if scenario.duration > MAX_DURATION:
        raise ConfigError(
            f"duration {scenario.duration:g} s exceeds the longest run, {MAX_DURATION:g} s "
            f"(the log holds every tick in memory: {scenario.duration / control_period:.3g} "
            "rows); run shorter pieces"
        )
    if scenario.duration < control_period:
        raise ConfigError(
            f"duration {scenario.duration:g} s is shorter than one control tick "
            f"(control_period = {control_period:g} s): the run would have no tick; give "
            f"--duration >= {control_period:g} or a shorter control_period"
        )


def resolve_video(args: argparse.Namespace, scenario: Scenario) -> tuple[Path, float, int, int]:
    """Return the ``--video`` path, frame rate in [Hz], width and height in pixels.

    On the MuJoCo plant the video is rendered offscreen by MuJoCo; on any other plant
    it is the side and top view of [`twip.plots.save_animation`][twip.plots.save_animation], drawn
    from the
    log after the run (its size is matplotlib's, ``--video-size`` is ignored).

    Raises:
        ConfigError: If the suffix is not .mp4 or .gif, the frame rate is not positive,
            or the size is not ``WxH``.
    """
    path = args.video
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
    summary["limits"] = run_limits(run.params)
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


def run_limits(params: Any) -> dict[str, float]:
    """Return the bounds of a run's constrained quantities (``summary.json["limits"]``).

    ``max_torque`` τ_max in [N·m], ``max_motor_speed`` ω_max in [rad/s],
    ``friction_coefficient`` μ_s (bound of |f|/n).
    """
    return {
        "max_torque": float(params.max_torque),
        "max_motor_speed": float(params.max_motor_speed),
        "friction_coefficient": float(params.friction_coefficient),
    }


def _against(value: Any, bound: float | None, unit: str, *, bound_name: str = "limit",
             exceeded: str = "") -> str:
    """Format ``value`` with its bound, and flag a value above the bound."""
    text = _fmt(value, unit)
    if bound is None or not isinstance(value, float):
        return text
    text += f" (of {bound_name} {_fmt(float(bound), unit)}"
    if value > bound * (1.0 + 1e-9):
        text += f"; EXCEEDED{': ' + exceeded if exceeded else ''}"
    return text + ")"


def format_summary(summary: dict[str, Any]) -> str:
    """Return the end-of-run table of the main metrics."""
    m = summary["metrics"]
    limits = summary.get("limits", {})
    friction_note = ("a real contact would slip" if summary.get("plant", "builtin") == "builtin"
                     else "the wheels slip")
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
        ("max |torque|", _against(m["max_abs_torque"], limits.get("max_torque"), "N·m")),
        ("max motor speed", _against(m["max_motor_speed"], limits.get("max_motor_speed"),
                                     "rad/s")),
        ("max friction ratio |f|/n", _against(m["max_friction_ratio"],
                                              limits.get("friction_coefficient"), "",
                                              bound_name="μ_s", exceeded=friction_note)),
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
    check_run_length(scenario, float(controller.control_period))
    plant = build_scenario_plant(scenario)
    # the output folder is checked (and claimed) before the simulation, not after it
    out_dir = (prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
               if args.out is not None else _default_out(scenario))
    _warm_up(scenario, plant, controller, err, quiet=args.quiet)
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
    summary = write_outputs(run, out_dir, plots=not args.no_plots, animate=args.animate, err=err)
    if recorder_of_predictions is not None:
        write_predictions(run, recorder_of_predictions.predictions, out_dir, out, err)
    out.write(format_summary(summary) + "\n")
    write_robot_lines(run, summary, out)
    if recorder is not None and video is not None:
        try:
            overlay_frames(recorder, run)
            written = recorder.save(video[0])
        except ImportError as exc:
            err.write(f"twip: video not written: {exc}\n")
            return 1
        out.write(f"video: {written} ({len(recorder.frames)} frames at {recorder.fps:g} fps)\n")
        record_video(out_dir, written, len(recorder.frames), recorder.fps, "mujoco",
                     (video[2], video[3]))
    elif video is not None:
        try:
            from twip.plots import save_animation

            written = save_animation(run.log, video[0], run.params, run.path,
                                     pushes=run.pushes, fps=video[1], max_frames=1_000_000)
        except ImportError as exc:
            err.write(f"twip: video not written: {exc}\n")
            return 1
        out.write(f"video: {written} (side and top view at up to {video[1]:g} fps)\n")
        record_video(out_dir, written, None, video[1], "matplotlib", None)
    out.write(f"outputs in {out_dir}\n")
    if run.log.error is not None:
        err.write(f"twip: the run ended early at t = {run.log.simulated_time:.2f} s: "
                  f"{run.log.error} (log, summary and figures written up to then)\n")
        return 1
    if getattr(args, "fail_on_fall", False) and summary["metrics"]["fell"]:
        err.write(f"twip: the robot fell (--fail-on-fall): exit status {EXIT_FELL}\n")
        return EXIT_FELL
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
    """Rows of the loop statistics for `format_summary`, for runs on a wall clock."""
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
    check_run_length(scenario, float(scenario.build_controller().control_period))
    plants = {}
    for name in PLANT_PAIR:
        plants[name] = build_scenario_plant(scenario.replace(plant=name))
    out_dir = (prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
               if args.out is not None else _default_out(scenario, "compare-"))

    def progress(name: str) -> ProgressBar | None:
        return None if args.quiet else ProgressBar(f"{scenario.name} on {name}", err)

    comparison = compare_plants(scenario, plants=plants, progress=progress)
    written = write_comparison(comparison, out_dir, plots=not args.no_plots, err=err)
    out.write(format_differences(comparison) + "\n")
    for path in written:
        out.write(f"wrote {path}\n")
    out.write(f"outputs in {out_dir}\n")
    return 0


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


def write_predictions(run: ScenarioRun, predictions: Sequence[Any], out_dir: Path,
                      out: TextIO, err: TextIO) -> None:
    """Write ``predictions.png`` (the MPC's predictions over the run), or say why not."""
    if not predictions:
        err.write(f"twip: no predictions to draw: {run.log.controller} predicts none\n")
        return
    try:
        from twip.plots import _pyplot, plot_predictions
    except ImportError as exc:
        err.write(f"twip: predictions skipped: {exc}\n")
        return
    plt = _pyplot()
    fig = plot_predictions(run.log, predictions, run.pushes,
                           title=f"{run.scenario.name}: predictions of {run.log.controller}")
    fig.savefig(out_dir / "predictions.png", dpi=120)
    plt.close(fig)
    out.write(f"predictions: {out_dir / 'predictions.png'} ({len(predictions)} ticks)\n")


def overlay_frames(recorder: Any, run: ScenarioRun) -> None:
    """Stamp each MuJoCo frame with its time and the push acting then (in place).

    Uses Pillow (``twip-mpc[mujoco]``); without it the frames stay as rendered.
    """
    try:
        from PIL import Image, ImageDraw
    except ImportError:
        return
    for k, (frame, time_) in enumerate(zip(recorder.frames, recorder.times, strict=False)):
        image = Image.fromarray(np.asarray(frame))
        draw = ImageDraw.Draw(image)
        text = f"t = {time_:5.2f} s"
        active = [p for p in run.pushes if p.start <= time_ < p.end]
        for push in active:
            text += f"   push {push.force[0]:+.0f} N"
        draw.rectangle((0, 0, 8 + 7 * len(text), 16), fill=(0, 0, 0))
        draw.text((4, 2), text, fill=(255, 80, 80) if active else (255, 255, 255))
        if active:  # an arrow in the push's direction, bottom left
            sign = 1 if active[0].force[0] >= 0 else -1
            y0, x0 = image.height - 14, 40
            draw.line((x0 - sign * 30, y0, x0, y0), fill=(220, 40, 40), width=4)
            draw.polygon([(x0 + sign * 8, y0), (x0, y0 - 7), (x0, y0 + 7)], fill=(220, 40, 40))
        recorder.frames[k] = np.asarray(image)


def record_video(out_dir: Path, path: Path, frames: int | None, fps: float, renderer: str,
                 size: tuple[int, int] | None) -> None:
    """Add the video to the run's summary.json (``"video"``: path, frames, fps, renderer)."""
    summary_path = out_dir / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary["video"] = {"path": str(path), "frames": frames, "fps": fps, "renderer": renderer,
                        "size": list(size) if size else None,
                        "overlay": "time stamp and pushes"}
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: TextIO | None = None, line: str | None = None) -> None:
    """Print a warning as one ``twip: warning: ...`` line on stderr (no source line)."""
    (file or sys.stderr).write(f"twip: warning: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``twip`` with ``argv`` (``sys.argv[1:]`` if None) and return the exit status.

    A reader that goes away (``twip list | head``) ends the command quietly with
    [`EXIT_BROKEN_PIPE`][twip.cli.EXIT_BROKEN_PIPE]; ``twip`` alone prints the help.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return _main(argv)
    except BrokenPipeError:
        # Python flushes stdout again at exit: point it at /dev/null so that no second
        # BrokenPipeError is printed (the recipe of the Python docs, signal module)
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE


def _main(argv: list[str]) -> int:
    parser, commands = build_parsers()
    if not argv:
        parser.print_help(sys.stdout)
        return 0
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
            if args.command == "plot":
                return command_plot(args, sys.stdout)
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
