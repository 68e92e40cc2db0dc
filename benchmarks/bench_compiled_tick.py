"""The compiled tick's figures: each controller's step beside the compiled floor.

Usage: python benchmarks/bench_compiled_tick.py [OUT_DIR] [REPEATS]

Times, interleaved tick by tick on one recorded closed loop, the compiled floor (the
default step's one compiled call), the default DMD-MPC step, the plain and the
offset-free design through the controller protocol, the whole-body MPC and the LQR;
then the sensed loop's estimator (`twip.estimation.SensorEstimator.measure`: the
sensors' readings and the estimate) on the same recorded states, beside the
offset-free tick; writes compiled-tick.json and compiled-tick.md into OUT_DIR
(default runs/bench).
"""

import sys
import time
import warnings

import numpy as np

from twip.bench import RecordedLoop, record_closed_loop, single_thread_blas, write_report
from twip.bench_tick import bench_compiled_tick, compiled_tick_table
from twip.compensation import DisturbanceObserver
from twip.estimation import SensorEstimator
from twip.mpc import DMDMPC
from twip.params import RobotParams
from twip.sensors import SensorSettings


def bench_estimator(recording: RecordedLoop, repeats: int) -> dict[str, dict[str, float]]:
    """Median and p99 in [µs] of the estimator's tick and the offset-free tick, interleaved."""
    p = RobotParams()
    times: dict[str, list[float]] = {"estimator (complementary)": [], "estimator (kalman)": [],
                                     "offset_free": []}
    clock = time.perf_counter
    with single_thread_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for repeat in range(repeats + 1):
            estimators = [SensorEstimator(SensorSettings(), method=method)
                          for method in ("complementary", "kalman")]
            for estimator in estimators:
                estimator.reset(recording.observation(0))
            controller = DisturbanceObserver(DMDMPC(p), p)
            steps = (*(e.measure for e in estimators),
                     lambda o, c=controller: c.control(o, recording.reference))
            for i in range(1, len(recording)):
                observation = recording.observation(i)
                for name, step in zip(times, steps, strict=True):
                    start = clock()
                    step(observation)
                    if repeat:  # the first replay warms up
                        times[name].append(clock() - start)
    return {name: {"median_us": float(np.median(1e6 * np.array(values))),
                   "p99_us": float(np.percentile(1e6 * np.array(values), 99))}
            for name, values in times.items()}


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "runs/bench"
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    recording = record_closed_loop()
    report = bench_compiled_tick(recording, repeats=repeats)
    report["estimator"] = bench_estimator(recording, repeats)
    write_report(report, out, "compiled-tick", compiled_tick_table)
    print(compiled_tick_table(report))
    print("\n| sensed tick | median [µs] | p99 [µs] |\n|---|---|---|")
    for name, value in report["estimator"].items():
        print(f"| {name} | {value['median_us']:.1f} | {value['p99_us']:.1f} |")
