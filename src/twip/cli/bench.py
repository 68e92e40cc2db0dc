"""``twip bench BENCHMARK``: step time, push envelope, real-time factor, robustness."""

from __future__ import annotations

import argparse
import functools
import textwrap
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from twip.cli.folders import prepare_out_dir, unique_run_dir
from twip.cli.scenario_args import build_scenario_plant
from twip.exceptions import ConfigError
from twip.plants import PLANTS
from twip.scenarios import get_scenario

#: The benchmarks of ``twip bench``.
BENCHMARKS: tuple[str, ...] = ("step-time", "push-envelope", "realtime", "robustness", "zoo",
                               "peers")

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
    "zoo": "every zoo robot (24 generated two-wheeled robots, the example robots, the "
           "public upkie and cookie models with the extra zoo, and the paper's robot on "
           "twip's own MuJoCo model) imported and run through "
           "station keeping on its own MuJoCo model with defaults, then its push "
           "envelope (plain and default design; upkie's own balancer on upkie and "
           "cookie); a row each: fall time, worst recovery, hold speed, stands, "
           "envelopes. About 20 min on 2 cores with --workers 2, an hour when they are "
           "busy (extra mujoco).",
    "peers": "twip's DMD-MPC step and the compiled floor (kernel + DAQP's C solve in one "
             "call) beside TinyMPC and qpmpc + ProxQP on the same robot, limits and states, "
             "N = 6, 12, 24, 48; table, JSON and a figure (extra peers). About 10 min on 2 "
             "cores, most of it the peers' N = 48 solves.",
}


def add_bench_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip bench`` and return its parser."""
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
    from twip.bench_peers import add_peers_arguments

    add_peers_arguments(bench)
    return bench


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
    if args.benchmark == "peers":
        from twip.bench_peers import command_bench_peers

        args.out = (prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
                    if args.out is not None
                    else unique_run_dir(Path("runs") / "bench", "peers"))
        return command_bench_peers(args)
    if args.benchmark == "zoo":
        from twip.zoo_bench import command_bench_zoo

        build_scenario_plant(get_scenario("station-keeping").replace(plant="mujoco"))
        args.out = (prepare_out_dir(args.out, overwrite=getattr(args, "overwrite", False))
                    if args.out is not None
                    else unique_run_dir(Path("runs") / "bench", "zoo"))
        return command_bench_zoo(args)
    from twip import bench

    runners: dict[str, Callable[[Path], Any]] = {
        "step-time": bench.main_step_time,
        "push-envelope": bench.main_push_envelope,
        "realtime": bench.main_realtime,
    }
    if args.benchmark == "push-envelope":  # its figure is drawn after the sweep: check now
        from twip.plots import check_matplotlib

        try:
            check_matplotlib()
        except ImportError as exc:
            raise ConfigError(f"push-envelope draws push-envelope.png: {exc}") from None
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
                       help="comma-separated plants: builtin, mujoco, pybullet (default builtin)")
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
    records = robustness.read_results(path)
    table = robustness.format_table(robustness.summarize(records))
    disagreement = robustness.engine_disagreement(records)
    if disagreement:  # more than one plant ran the same trials: side by side
        table += ("\n\nWhere the engines disagree on the same trials:\n\n"
                  + robustness.format_disagreement(disagreement))
    (Path(args.out) / "robustness.md").write_text(table + "\n")
    print(table)
    if new:
        print(f"{len(new)} new trials in {elapsed:.0f} s: {60 * len(new) / elapsed:.1f} "
              "trials per minute")
    print(f"results in {path}")
    return 0
