"""Where a built-in-plant run's time goes: 20 s of station keeping split per part.

Run ``python benchmarks/bench_loop.py [--repeat N]``. BLAS is pinned to one thread.
Prints the machine and its load, then per part the median and p99 over ``--repeat``
repetitions of the time per control tick (2000 ticks):

* ``run, offset-free`` / ``run, plain``: the loop's wall time as the run's summary
  reports it (``twip run station-keeping``: the scenario's disturbance observer on, or
  off), and the real-time factor of its median;
* ``controller, offset-free`` / ``controller, plain``: ``controller.control`` alone on
  the run's own observations (the observer's share is their difference);
* ``loop + plant``: the loop with a controller that replays the run's torques (the
  same trajectory, bit for bit): the loop's and the plant's own cost;
* ``plant step``: ``TWIPPlant.step`` alone on the run's torques;
* ``csv``, ``summary``, ``config``: what ``twip run`` does after the loop (per tick,
  for comparison; the real-time factor does not include them).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from bench_model import cpu_model  # this folder is on the path of a script run
from twip.closed_loop import run_closed_loop
from twip.config_io import write_toml
from twip.control import StepInfo
from twip.metrics import build_summary
from twip.scenarios import SCENARIOS, build_run_config, run_scenario
from twip.simulation import Observation

STATE_COLUMNS = ("x", "y", "psi", "phi", "theta_r", "theta_l", "dphi", "dtheta_r", "dtheta_l")


class Replay:
    """A controller that returns the recorded torques, tick after tick."""

    name = "replay"
    control_period = 0.01
    info = StepInfo(status="replayed", success=True)

    def __init__(self, torques: np.ndarray) -> None:
        self.torques = torques
        self.k = 0

    def reset(self) -> None:
        """Start from the first torque."""
        self.k = 0

    def control(self, observation: Any, reference: Any) -> np.ndarray:
        """Return the next recorded torque."""
        del observation, reference
        tau = self.torques[self.k]
        self.k += 1
        return tau


def _per_tick(seconds: list[float], ticks: int) -> tuple[float, float]:
    values = np.array(seconds) / ticks * 1e6
    return float(np.median(values)), float(np.percentile(values, 99))


def main() -> None:
    """Time the parts and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=9, help="repetitions (default 9)")
    args = parser.parse_args()
    scenario = SCENARIOS["station-keeping"]
    plain = scenario.replace(disturbance_observer=False)
    params = scenario.build_params()
    plant = scenario.build_plant(params)
    run = run_scenario(scenario, plant=plant)  # compiles (or loads) the kernels
    run_plain = run_scenario(plain, plant=plant)
    log = run.log
    ticks = len(log)
    states = np.column_stack([log[name] for name in STATE_COLUMNS])
    observations = [Observation(time=float(t), state=s.copy()) for t, s in
                    zip(log["t"], states, strict=True)]
    torques = np.column_stack([log["tau_r"], log["tau_l"]])
    reference = scenario.build_reference(params)
    out = Path(tempfile.mkdtemp())
    times: dict[str, list[float]] = {}

    def record(name: str, seconds: float) -> None:
        times.setdefault(name, []).append(seconds)

    for _ in range(args.repeat):  # the parts interleaved, so that a load change hits all
        record("run, offset-free", run_scenario(scenario, plant=plant).log.wall_time)
        record("run, plain", run_scenario(plain, plant=plant).log.wall_time)
        for name, controller in (("controller, offset-free", run.controller),
                                 ("controller, plain", run_plain.controller)):
            controller.reset()
            start = time.perf_counter()
            for observation in observations:
                controller.control(observation, reference)
            record(name, time.perf_counter() - start)
        replayed = run_closed_loop(plant, Replay(torques), reference, scenario.duration,
                                   pushes=run.pushes, initial_state=scenario.initial_state())
        record("loop + plant (replayed torques)", replayed.wall_time)
        plant.reset(states[0], 0.0)
        start = time.perf_counter()
        for tau in torques:
            plant.step(tau, 0.01, run.pushes)
        record("plant step", time.perf_counter() - start)
        start = time.perf_counter()
        config = build_run_config(run)
        write_toml(out / "config.toml", config)
        record("config", time.perf_counter() - start)
        start = time.perf_counter()
        log.write_csv(out / "log.csv")
        record("csv", time.perf_counter() - start)
        start = time.perf_counter()
        build_summary(log, run.pushes, config, scenario.seed, scenario=scenario.name,
                      plant=scenario.plant)
        record("summary", time.perf_counter() - start)
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; "
          f"python {platform.python_version()}; {ticks} ticks, {args.repeat} repetitions")
    print(f"{'part':34s} {'median':>9s} {'p99':>9s}  [µs per tick]")
    for name, values in times.items():
        median, p99 = _per_tick(values, ticks)
        print(f"{name:34s} {median:9.1f} {p99:9.1f}")
    for name in ("run, offset-free", "run, plain"):
        median = statistics.median(times[name])
        print(f"real-time factor, {name[5:]}: {scenario.duration / median:.1f}x "
              f"(median wall {median:.3f} s)")
    observer = (statistics.median(times["controller, offset-free"])
                - statistics.median(times["controller, plain"])) / ticks * 1e6
    print(f"the observer's share (offset-free minus plain controller): {observer:.1f} µs per tick")


if __name__ == "__main__":
    with threadpool_limits(limits=1):
        main()
