"""The ``twip`` command line: list the scenarios, run one, write its outputs.

```text
twip list
twip run [SCENARIO] [--out DIR] [--config FILE] [--solver NAME] [--controller NAME]
         [--plant NAME] [--seed N] [--duration S] [--no-plots] [--animate]
         [--video PATH [--video-fps HZ] [--video-size WxH]] [--realtime] [--show]
twip compare-plants [SCENARIO] [--out DIR] [--config FILE] [--controller NAME]
         [--solver NAME] [--seed N] [--duration S] [--no-plots]
twip bench BENCHMARK [--out DIR]
twip plot RUN_DIR [--out DIR] [--animate]
twip import-robot MODEL [--out FILE] [--wheels RIGHT,LEFT] ...
twip tune ROBOT [--model FILE] [--plant NAME] [--budget N] [--workers N] [--scheduler ADDR]
```

``twip run`` writes into DIR (default ``runs/<scenario>-<timestamp>/``): ``log.csv``
(one row per control tick), ``summary.json`` (metrics and metadata), ``config.toml``
(``twip run --config DIR/config.toml`` repeats the run exactly, on the same plant),
the figures as PNG, and ``animation.gif`` with ``--animate``. ``--plant mujoco`` runs
on the MuJoCo plant ([`twip.plants.mujoco`][twip.plants.mujoco]), and ``--video PATH``
renders the run into an MP4 or GIF. ``twip compare-plants`` runs the same controller on
the built-in and the MuJoCo plants and writes an overlay figure and the largest
differences (see [`twip.compare`][twip.compare]). Errors in the arguments or the
configuration print the usage line and one error line and exit with status 2.

Exit status: 0 on success; 1 when an output could not be written (the video); 2 on an
error in the arguments or the configuration (checked before the simulation starts,
including the ``--out`` folder); 3 when the robot fell and ``--fail-on-fall`` was given;
141 when the reader of the output went away (``twip list | head``). ``twip`` without a
command prints this help.

The package holds one module per command (`run`, `compare_plants`, `bench`, `listing`,
`plot`, `import_robot`, `tune`), the parser that gathers them (`build_parser`), `main`, and the
small pieces the commands share: the scenario of the arguments (`scenario_args`), the
output folders (`folders`), the progress bar (`progress`), the written files
(`outputs`), the summary table (`summary`), the video (`video`), the live view and wall
clock (`live_options`), the real-time scheduling (`priority`) and your own robot
(`robot_options`).
"""

from __future__ import annotations

from twip.cli.app import EXIT_BROKEN_PIPE, main
from twip.cli.bench import BENCH_HELP, BENCHMARKS, bench_epilog, command_bench
from twip.cli.folders import check_writable_parent, prepare_out_dir, unique_run_dir
from twip.cli.parser import build_parser, build_parsers, version_text
from twip.cli.progress import ProgressBar
from twip.cli.run import EXIT_FELL, command_run
from twip.cli.scenario_args import (
    MAX_DURATION,
    QP_SOLVERS,
    check_run_length,
    resolve_scenario,
    solver_names,
)
from twip.cli.summary import format_summary, run_limits
from twip.cli.video import VIDEO_FPS, VIDEO_SIZE, VIDEO_SUFFIXES

__all__ = [
    "BENCHMARKS",
    "BENCH_HELP",
    "EXIT_BROKEN_PIPE",
    "EXIT_FELL",
    "MAX_DURATION",
    "QP_SOLVERS",
    "VIDEO_FPS",
    "VIDEO_SIZE",
    "VIDEO_SUFFIXES",
    "ProgressBar",
    "bench_epilog",
    "build_parser",
    "build_parsers",
    "check_run_length",
    "check_writable_parent",
    "command_bench",
    "command_run",
    "format_summary",
    "main",
    "prepare_out_dir",
    "resolve_scenario",
    "run_limits",
    "solver_names",
    "unique_run_dir",
    "version_text",
]
