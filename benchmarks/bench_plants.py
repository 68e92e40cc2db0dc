"""The plants' share of a run: station keeping on both plants, MuJoCo beside its own mj_step.

Run ``python benchmarks/bench_plants.py [builtin|mujoco|integrators] [--repeat N]``
(all three by default). BLAS is pinned to one thread. Prints the machine, then:

* ``builtin``: 20 s of station keeping with logging on, as ``twip run station-keeping``
  runs it (one untimed warm-up tick first): the summary's real-time factor, the
  plant's share of the loop (``TWIPPlant.step`` timed inside the run) and the median
  and p99 of one plant step.
* ``mujoco``: the same on the MuJoCo plant, then, in the same process, MuJoCo's own
  ``mj_step`` over the same steps on the same model: each step replayed from MuJoCo's
  state just before it, one ``mj_step(model, data, nstep=k)`` call over the step's k
  substeps (the wrenches held from the snapshot, no observation). Each repetition
  runs the scenario twice: as ``twip run`` does (the run's wall time, nothing timed
  inside it), then with the plant, the sensing and the controller timed and MuJoCo's
  state kept before each step (the split per tick, and the states to replay). The
  ratio run wall over mj_step is of medians over ``--repeat`` repetitions; beside it
  the ratio in CPU time and of per-tick minima (see `bench_mujoco`), the figures that
  compare on a shared machine. The replay is MuJoCo's work of the run's steps (the
  same model and substeps, ``nstep`` of them per call; the few steps the plant cuts
  at a push edge are replayed uncut), back to back: nothing runs between two replayed
  steps, so it is a floor that the loop, which runs the controller between them, can
  approach but not reach. The end-of-step ``mj_forward`` of the plant's observation is
  not in it; the split shows one replayed after each step.
* ``integrators``: MuJoCo's integrator and timestep against a fine reference (RK4 at
  0.1 ms): the first ``--seconds`` of station keeping in closed loop on each, the
  largest difference in pitch [rad] and position [m] from the reference, and the
  mj_step time per simulated second (each step's least time over 5 replays; the
  contact's time constant follows the timestep, ``default_solref``: it is part of what
  a coarse timestep costs).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import time
from typing import Any

import mujoco
import numpy as np
from threadpoolctl import threadpool_limits

from bench_model import cpu_model  # this folder is on the path of a script run
from twip import scenarios
from twip.scenarios import SCENARIOS, Scenario, run_scenario
from twip.simulation import Observation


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
        self.snapshot_seconds = 0.0  # the time the snapshots took (not the plant's)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.plant, name)

    def step(self, tau: Any, duration: float, pushes: Any = ()) -> Observation:
        """Step the plant, timed (and snapshot MuJoCo's state before it)."""
        if self.snapshots is not None:
            begin = time.perf_counter()
            m, d = self.plant.model, self.plant.data
            state = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
            mujoco.mj_getState(m, d, state, STATE_SPEC)
            self.snapshots.append((state, np.array(tau, dtype=np.float64), float(duration)))
            self.snapshot_seconds += time.perf_counter() - begin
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
    run_scenario(dataclasses.replace(scenario, duration=2.2))  # past the first push (2 s)


def timed_run(scenario: Scenario, snapshots: bool = False) -> tuple[Any, TimedPlant]:
    """Run ``scenario`` with its plant's steps timed; return (run, timed plant)."""
    plant = TimedPlant(scenario.build_plant(), snapshots)
    run = run_scenario(scenario, plant=plant)
    return run, plant


def replay_mj_step(plant: TimedPlant, cpu: list[float] | None = None,
                   per_step: list[float] | None = None,
                   forward: list[float] | None = None) -> float:
    """Return the wall time in [s] of MuJoCo's own mj_step over the run's steps.

    With ``cpu`` a list, the CPU time of the process over the same calls is appended to
    it; with ``per_step`` a list, each step's wall time in [s]; with ``forward`` a list,
    the wall time in [s] of one ``mj_forward`` after each step, replayed again in a pass
    of its own (what the plant adds at each step's end for its observation; not in the
    returned time).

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
    elapsed = used = 0.0
    for state, tau, duration in plant.snapshots:
        mujoco.mj_setState(m, d, state, STATE_SPEC)
        d.ctrl[:] = np.clip(tau, -limit, limit) if mj.saturate else tau
        count = max(1, math.ceil(duration / mj.timestep - 1e-9))
        m.opt.timestep = duration / count
        start, begin = time.perf_counter(), time.process_time()
        mujoco.mj_step(m, d, nstep=count)
        took = time.perf_counter() - start
        elapsed += took
        used += time.process_time() - begin
        if per_step is not None:
            per_step.append(took)
    if forward is not None:  # a pass of its own: the replay above is unchanged by it
        for state, tau, duration in plant.snapshots:
            mujoco.mj_setState(m, d, state, STATE_SPEC)
            d.ctrl[:] = np.clip(tau, -limit, limit) if mj.saturate else tau
            count = max(1, math.ceil(duration / mj.timestep - 1e-9))
            m.opt.timestep = duration / count
            mujoco.mj_step(m, d, nstep=count)
            m.opt.timestep = mj.timestep
            start = time.perf_counter()
            mujoco.mj_forward(m, d)
            forward.append(time.perf_counter() - start)
    m.opt.timestep = mj.timestep
    if cpu is not None:
        cpu.append(used)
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


class Timed:
    """A controller or sensing whose ``control`` / ``measure`` calls are timed."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.seconds = 0.0
        self.times: list[float] = []  # of each call

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def control(self, *args: Any) -> Any:
        """The controller's control, timed."""
        start = time.perf_counter()
        out = self.inner.control(*args)
        self.times.append(time.perf_counter() - start)
        self.seconds += self.times[-1]
        return out

    def measure(self, *args: Any) -> Any:
        """The sensing's measure, timed."""
        start = time.perf_counter()
        out = self.inner.measure(*args)
        self.times.append(time.perf_counter() - start)
        self.seconds += self.times[-1]
        return out

    def reset(self, *args: Any) -> Any:
        """The inner reset."""
        return self.inner.reset(*args)


def split_run(scenario: Scenario) -> tuple[Any, TimedPlant, Timed, Timed]:
    """Run ``scenario`` with the plant, the controller and the sensing timed.

    The controller the loop calls (the offset-free wrapper included) and the sensing
    are timed by wrapping them where `twip.scenarios` hands them to the loop.
    """
    plant = TimedPlant(scenario.build_plant(), snapshots=True)
    timers: list[Timed] = []
    real = scenarios.run_closed_loop

    def timed_loop(plant_: Any, controller: Any, reference: Any, duration: float,
                   **options: Any) -> Any:
        timers.extend([Timed(controller), Timed(options["sensing"])])
        options["sensing"] = timers[1]
        return real(plant_, timers[0], reference, duration, **options)

    scenarios.run_closed_loop = timed_loop  # type: ignore[assignment]
    try:
        run = run_scenario(scenario, plant=plant)
    finally:
        scenarios.run_closed_loop = real
    return run, plant, timers[0], timers[1]


def tick_marks() -> tuple[list[tuple[float, float]], Any]:
    """Return a list and a progress callback appending (wall, CPU time) at each tick's end."""
    marks: list[tuple[float, float]] = []

    def mark(*_: Any) -> None:
        marks.append((time.perf_counter(), time.process_time()))

    return marks, mark


def bench_mujoco(repeat: int) -> None:
    """Print MuJoCo's station keeping beside MuJoCo's own mj_step on the same steps.

    Three ratios of the run to mj_step: of the medians of the runs' wall times (the
    target's figure), of CPU time, and of the per-tick minimum over the repetitions
    (each tick's and each replayed step's least time over the runs, summed over ticks
    2 to n: what a preempted tick costs drops out, so it estimates the ratio on an idle
    core when the machine is shared).
    """
    scenario = on_plant(SCENARIOS["station-keeping"], "mujoco")
    warm_up(scenario)
    rows, run_ticks, step_ticks, parts, forward_ticks = [], [], [], [], []
    for _ in range(repeat):
        marks, mark = tick_marks()
        log = run_scenario(scenario, progress=mark).log
        wall = log.wall_time  # as twip run: nothing timed inside
        run, plant, controller, sensing = split_run(scenario)
        cpu: list[float] = []
        per_step: list[float] = []
        forward: list[float] = []
        stepping = replay_mj_step(plant, cpu, per_step, forward)
        forward_ticks.append(np.array(forward[1:]))
        walls, cpus = np.array(marks).T
        run_ticks.append(np.diff(walls))  # ticks 2 to n
        step_ticks.append(np.array(per_step[1:]))
        n = len(per_step)  # each part's time per tick, ticks 2 to n
        parts.append(np.array([plant.times[1:n], controller.times[1:n], sensing.times[1:n]]))
        # CPU time per tick, the loop's (ticks 2 to n) and mj_step's (all n ticks)
        cpu_ratio = ((cpus[-1] - cpus[0]) / (len(cpus) - 1)) / (cpu[0] / len(per_step))
        rows.append((wall, run.log.wall_time, sum(plant.times), stepping, controller.seconds,
                     sensing.seconds, plant.snapshot_seconds, len(run.log), cpu_ratio))
    wall, split_wall, plant_time, stepping, control, sense, snapshot, ticks, cpu_ratio = (
        np.median(np.array(rows), axis=0))
    least_run = np.min(np.array(run_ticks), axis=0).sum()
    least_step = np.min(np.array(step_ticks), axis=0).sum()
    least_plant, least_control, least_sense = np.min(np.array(parts), axis=0).sum(axis=1)
    least_forward = np.min(np.array(forward_ticks), axis=0).sum()
    between = 1e6 / (ticks - 1)
    timestep, integrator = plant.plant.timestep, plant.plant.integrator
    per_tick = 1e6 / ticks
    print(f"\nMuJoCo plant ({integrator}, {1e3 * timestep:g} ms), station keeping 20 s, "
          f"logging on ({repeat} runs, medians)")
    print(f"  wall time of the run                  {wall:8.3f} s  "
          f"({run.log.simulated_time / wall:.2f} x real time)")
    print(f"  mj_step alone, same steps, same model {stepping:8.3f} s")
    print(f"  run / mj_step                         {wall / stepping:8.2f}")
    print(f"  the same in CPU time per tick         {cpu_ratio:8.2f}")
    print(f"  the same of per-tick minima           {least_run / least_step:8.2f}  "
          f"({least_run:.3f} / {least_step:.3f} s over ticks 2 to n)")
    print(f"  per tick ({ticks:.0f} ticks), of the timed run ({split_wall:.3f} s, of which "
          f"{per_tick * snapshot:.1f} µs/tick the benchmark's snapshots):")
    print(f"    mj_step alone                       {per_tick * stepping:8.1f} µs")
    print(f"    the plant's own (step - mj_step)    {per_tick * (plant_time - stepping):8.1f} µs")
    print(f"    controller (control)                {per_tick * control:8.1f} µs")
    print(f"    sensing (measure)                   {per_tick * sense:8.1f} µs")
    rest = split_wall - plant_time - control - sense - snapshot
    print(f"    the loop's own (log row, reference) {per_tick * rest:8.1f} µs")
    print("  per tick, of the per-tick minima (ticks 2 to n):")
    print(f"    mj_step alone                       {between * least_step:8.1f} µs")
    print(f"    the plant's own (step - mj_step)    {between * (least_plant - least_step):8.1f} µs")
    print(f"      of which one mj_forward replayed  {between * least_forward:8.1f} µs")
    print(f"    controller (control)                {between * least_control:8.1f} µs")
    print(f"    sensing (measure)                   {between * least_sense:8.1f} µs")
    rest = least_run - least_plant - least_control - least_sense
    print(f"    the rest (loop, reference; the plain run's tick minus the parts) "
          f"{between * rest:8.1f} µs")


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
            # each step's least time over 5 replays (on a shared machine a replay's time
            # is its own plus the preemptions it suffered), summed over the steps
            replays: list[list[float]] = [[] for _ in range(5)]
            for per_step in replays:
                replay_mj_step(plant, per_step=per_step)
            stepping = float(np.min(np.array(replays), axis=0).sum())
            stepping /= log.simulated_time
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
