"""The compiled tick's figures: each controller's step beside the compiled floor.

Usage: python benchmarks/bench_compiled_tick.py [OUT_DIR] [REPEATS]

Times, interleaved tick by tick on one recorded closed loop, the compiled floor (the
default step's one compiled call), the default DMD-MPC step, the plain and the
offset-free design through the controller protocol, the whole-body MPC and the LQR;
writes compiled-tick.json and compiled-tick.md into OUT_DIR (default runs/bench).
"""

import sys

from twip.bench import write_report
from twip.bench_tick import bench_compiled_tick, compiled_tick_table

if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "runs/bench"
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    report = bench_compiled_tick(repeats=repeats)
    write_report(report, out, "compiled-tick", compiled_tick_table)
    print(compiled_tick_table(report))
