"""Step time of every DMD-MPC formulation and solver on a recorded closed loop.

Usage: python benchmarks/bench_step_time.py [OUT_DIR]
"""

import sys

from twip.bench import main_step_time

if __name__ == "__main__":
    main_step_time(sys.argv[1] if len(sys.argv) > 1 else "runs/bench")
