"""The plants' share of a run: station keeping on both plants, MuJoCo beside its own mj_step.

Run ``python benchmarks/bench_plants.py [builtin|mujoco|integrators] [--repeat N]``
(all three by default). BLAS is pinned to one thread. Prints the machine, then:

* ``builtin``: 20 s of station keeping with logging on, as ``twip run station-keeping``
  runs it (one untimed warm-up tick first): the summary's real-time factor, the
  plant's share of the loop (``TWIPPlant.step`` timed inside the run) and the median
  and p99 of one plant step.
* ``mujoco``: the same on the MuJoCo plant, then, in the same process, MuJoCo's own
  ``mj_step`` over the same steps on the same model: each step replayed from MuJoCo's
  state just before it, one ``mj_step(model, data, nstep=k)`` call (the wrenches held
  from the snapshot, no observation). The ratios (run wall over mj_step, plant steps
  over mj_step) are of medians over ``--repeat`` repetitions.
* ``integrators``: MuJoCo's integrator and timestep against a fine reference (RK4 at
  0.1 ms): the first ``--seconds`` of station keeping in closed loop on each, the
  largest difference in pitch [rad] and position [m] from the reference, and the
  mj_step time per simulated second (the contact's time constant follows the timestep,
  ``default_solref``: it is part of what a coarse timestep costs).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from threadpoolctl import threadpool_limits

from twip.scenarios import SCENARIOS, Scenario, run_scenario
from twip.simulation import Observation


def cpu_model() -> str:
    """Return the CPU model name from /proc/cpuinfo, or the platform's guess."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


class TimedPlant:
    """A plant whose ``step`` calls are timed (everything else is passed through).

    With ``snapshots`` (a MuJoCo plant) it also keeps MuJoCo's integration state before
    each step, with the step's torques and duration, for :func:`replay_mj_step`.
    """

    def __init__(self, plant: Any, snapshots: bool = False) -> None:
        self.plant = plant
        self.times: list[float] = []
        self.snapshots: list[tuple[np.ndarray, np.ndarray, float]] | None = (
            [] if snapshots else None)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.plant, name)

    def step(self, tau: Any, duration: float, pushes: Any = ()) -> Observation:
        """Step the plant, timed (and snapshot MuJoCo's state before it)."""
        if self.snapshots is not None:
            m, d = self.plant.model, self.plant.data
            state = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
            mujoco.mj_getState(m, d, state, STATE_SPEC)
            self.snapshots.append((state, np.array(tau, dtype=np.float64), float(duration)))
        start = time.perf_counter()
        observation = self.plant.step(tau, duration, pushes)
        self.times.append(time.perf_counter() - start)
        return observation


#: What a snapshot holds: MuJoCo's full integration state (positions, velocities,
#: warm start, controls, applied forces, time).
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


def on_plant(scenario: Scenario, plant: str, **settings: Any) -> Scenario:
    """Return ``scenario`` on ``plant`` with the given plant settings."""
    merged = {k: dict(v) for k, v in scenario.plant_settings.items()}
    merged.setdefault(plant, {}).update(settings)
    return scenario.replace(plant=plant, plant_settings=merged)


def warm_up(scenario: Scenario) -> None:
    """Compile (or load) every kernel the run needs: a short run of the scenario."""
    run_scenario(dataclasses.replace(scenario, duration=0.05))


def timed_run(scenario: Scenario, snapshots: bool = False) -> tuple[Any, TimedPlant]:
    """Run ``scenario`` with its plant's steps timed; return (run, timed plant)."""
    plant = TimedPlant(scenario.build_plant(), snapshots)
    run = run_scenario(scenario, plant=plant)
    return run, plant


def replay_mj_step(plant: TimedPlant) -> float:
    """Return the wall time in [s] of MuJoCo's own mj_step over the run's steps.

    Each plant step of the run is replayed from MuJoCo's state just before it (so the
    contacts are the run's): the state restored, the step's torques set (clipped as the
    plant clips them), then one timed ``mj_step(model, data, nstep=k)`` over the step's
    k substeps. The pushes and rolling couples stay those of the snapshot, held over the
    step; no observation is made.
    """
    assert plant.snapshots is not None
    mj = plant.plant
    m, d = mj.model, mj.data
    limit = mj.params.max_torque
    elapsed = 0.0
    for state, tau, duration in plant.snapshots:
        mujoco.mj_setState(m, d, state, STATE_SPEC)
        d.ctrl[:] = np.clip(tau, -limit, limit) if mj.saturate else tau
        count = max(1, math.ceil(duration / mj.timestep - 1e-9))
        m.opt.timestep = duration / count
        start = time.perf_counter()
        mujoco.mj_step(m, d, nstep=count)
        elapsed += time.perf_counter() - start
    m.opt.timestep = mj.timestep
    return elapsed


def bench_builtin(repeat: int) -> None:
    """Print the built-in plant's station keeping: real-time factor and the plant's share."""
    scenario = SCENARIOS["station-keeping"]
    warm_up(scenario)
    rows = []
    for _ in range(repeat):
        run, plant = timed_run(scenario)
        steps = np.array(plant.times)
        rows.append((run.log.simulated_time / run.log.wall_time, run.log.wall_time,
                     steps.sum() / run.log.wall_time, np.median(steps), np.percentile(steps, 99)))
    rtf, wall, share, median, p99 = np.median(np.array(rows), axis=0)
    print(f"\nbuilt-in plant, station keeping 20 s, logging on ({repeat} runs, medians)")
    print(f"  real-time factor (summary's figure)   {rtf:8.1f} x")
    print(f"  wall time of the loop                 {wall:8.3f} s")
    print(f"  plant's share of the loop             {100 * share:8.1f} %")
    print(f"  one plant step: median / p99          {1e6 * median:8.1f} / {1e6 * p99:.1f} µs")


def bench_mujoco(repeat: int) -> None:
    """Print MuJoCo's station keeping beside MuJoCo's own mj_step on the same steps."""
    scenario = on_plant(SCENARIOS["station-keeping"], "mujoco")
    warm_up(scenario)
    rows = []
    for _ in range(repeat):
        run, plant = timed_run(scenario, snapshots=True)
        stepping = replay_mj_step(plant)
        rows.append((run.log.wall_time, sum(plant.times), stepping,
                     run.log.simulated_time / run.log.wall_time))
    wall, plant_time, stepping, rtf = np.median(np.array(rows), axis=0)
    timestep, integrator = plant.plant.timestep, plant.plant.integrator
    print(f"\nMuJoCo plant ({integrator}, {1e3 * timestep:g} ms), station keeping 20 s, "
          f"logging on ({repeat} runs, medians)")
    print(f"  wall time of the run                  {wall:8.3f} s  ({rtf:.2f} x real time)")
    print(f"  of which MujocoPlant.step             {plant_time:8.3f} s")
    print(f"  mj_step alone, same steps, same model {stepping:8.3f} s")
    print(f"  run / mj_step                         {wall / stepping:8.2f}")
    print(f"  plant steps / mj_step                 {plant_time / stepping:8.2f}")
    print(f"  controller, sensing and loop          {wall - plant_time:8.3f} s")


def bench_integrators(seconds: float) -> None:
    """Print each integrator and timestep's error against a fine reference, and its cost."""
    base = dataclasses.replace(SCENARIOS["station-keeping"], duration=seconds)
    reference = on_plant(base, "mujoco", integrator="RK4", timestep=0.0001)
    warm_up(on_plant(base, "mujoco"))
    fine = run_scenario(reference).log
    print(f"\nMuJoCo integrator and timestep, station keeping, first {seconds:g} s in closed "
          "loop, against RK4 at 0.1 ms")
    print(f"  {'integrator':<13}{'timestep':>9}{'max |dphi|':>12}{'max |dx|':>11}"
          f"{'mj_step per s':>15}{'fell':>6}")
    for integrator in ("RK4", "implicitfast", "Euler"):
        for timestep in (0.0005, 0.001, 0.002, 0.005):
            scenario = on_plant(base, "mujoco", integrator=integrator, timestep=timestep)
            run, plant = timed_run(scenario, snapshots=True)
            log = run.log
            rows = min(len(log), len(fine))
            dphi = np.max(np.abs(log["phi"][:rows] - fine["phi"][:rows]))
            dx = np.max(np.hypot(log["x"][:rows] - fine["x"][:rows],
                                 log["y"][:rows] - fine["y"][:rows]))
            stepping = replay_mj_step(plant) / log.simulated_time
            print(f"  {integrator:<13}{1e3 * timestep:>7g} ms{dphi:>12.2e}{dx:>11.2e}"
                  f"{1e3 * stepping:>12.1f} ms{'yes' if log.fell else 'no':>6}")


def main() -> None:
    """Parse the arguments and run the chosen benchmarks."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("parts", nargs="*", default=["builtin", "mujoco", "integrators"],
                        choices=["builtin", "mujoco", "integrators"])
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure (medians)")
    parser.add_argument("--seconds", type=float, default=6.0,
                        help="simulated seconds of the integrator comparison")
    args = parser.parse_args()
    print(f"machine: {cpu_model()}, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}, mujoco {mujoco.__version__}")
    with threadpool_limits(limits=1):
        if "builtin" in args.parts:
            bench_builtin(args.repeat)
        if "mujoco" in args.parts:
            bench_mujoco(args.repeat)
        if "integrators" in args.parts:
            bench_integrators(args.seconds)


if __name__ == "__main__":
    main()
