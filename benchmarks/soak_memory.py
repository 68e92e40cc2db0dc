"""Memory of a long closed-loop run: the process's RSS, minute by simulated minute.

Run: python benchmarks/soak_memory.py [--minutes 60] [--controller lqr] [--log-file PATH]
[--seed 0]. Station keeping on the built-in plant at the controller's rate (100 Hz),
a random push (40-120 N forward or back, 0.1 s, at the CoM height) every 5-15 s. After
every simulated minute it prints the resident set size (``VmRSS`` of /proc/self/status,
Linux) and the wall time; at the end the growth over the first minute's RSS, and that
growth extrapolated linearly to one hour if the run was shorter. ``--log-file`` streams
the log to that file (``ClosedLoop(log_file=...)``); without it the log stays in memory
in fixed chunks (its 49 float64 columns are 141 MB per hour at 100 Hz by themselves).
RSS and wall time depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from twip.closed_loop import ClosedLoop
from twip.controllers import build_controller
from twip.disturbances import Push
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import TWIPPlant, make_state


def rss_mb() -> float:
    """Resident set size of this process in [MB] (Linux /proc), NaN elsewhere."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def random_pushes(minutes: float, seed: int, height: float) -> list[Push]:
    """A push every 5-15 s from 2 s on: 40-120 N forward or back for 0.1 s."""
    rng = np.random.default_rng(seed)
    pushes, t = [], 2.0
    while t < 60.0 * minutes - 5.0:
        force = rng.uniform(40.0, 120.0) * rng.choice((-1.0, 1.0))
        pushes.append(Push((force, 0.0, 0.0), (0.0, 0.0, height), t, 0.1))
        t += rng.uniform(5.0, 15.0)
    return pushes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--controller", default="lqr")
    parser.add_argument("--log-file", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    params = RobotParams()
    pushes = random_pushes(args.minutes, args.seed, 2.0 * params.axle_to_com)
    loop = ClosedLoop(TWIPPlant(params, method="RK45-compiled"),
                      build_controller(args.controller, params),
                      CommandReference.for_robot(params), pushes=pushes,
                      log_file=args.log_file)
    loop.reset(make_state(0.0))
    ticks_per_minute = round(60.0 / loop.control_period)
    print(f"{len(pushes)} pushes over {args.minutes:g} min, log "
          f"{'to ' + str(args.log_file) if args.log_file else 'in memory'}")
    print("| minute | RSS [MB] | wall [s] |\n|---:|---:|---:|")
    start, first = time.perf_counter(), None
    minutes = round(args.minutes)
    for minute in range(1, minutes + 1):
        for _ in range(ticks_per_minute):
            if not loop.tick():
                break
        rss = rss_mb()
        first = rss if first is None else first
        print(f"| {minute} | {rss:.1f} | {time.perf_counter() - start:.0f} |", flush=True)
        if loop.ended:
            print(f"run ended at {loop.rows * loop.control_period:.1f} s: "
                  f"{loop.fall_reason or loop.error}")
            break
    growth = rss_mb() - first
    log = loop.log
    print(f"\nticks {len(log)}, fell {log.fell}; RSS growth after the first minute "
          f"{growth:.1f} MB over {minute - 1} min; {rss_mb():.1f} MB with the RunLog built")
    if 1 < minute < 60:
        print(f"linear extrapolation to 60 min: {growth * 59 / (minute - 1):.1f} MB")


if __name__ == "__main__":
    main()
