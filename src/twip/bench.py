"""Benchmarks: controller step time on a recorded closed loop, and scenario wall time.

Timings are machine facts, never test assertions: every function here returns a
report (a dict that is also written as JSON and markdown) and prints a table. BLAS is
pinned to one thread with threadpoolctl where it is installed, repetitions are many,
and comparisons are ratios measured in the same run.
"""

from __future__ import annotations

import json
import os
import platform
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.disturbances import Push
from twip.model import DQ_SLICE, Q_SLICE, State
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import Observation, TWIPPlant, make_state

FloatArray = NDArray[np.float64]


def machine_description() -> dict[str, Any]:
    """Return the facts about this machine that every benchmark figure is quoted with."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for package in ("numpy", "scipy", "numba", "daqp", "osqp", "piqp", "clarabel", "quadprog",
                    "cvxpy", "mujoco"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    if not importable("cvxpy"):
        versions.pop("cvxpy", None)  # installed but broken: its baselines were not run
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "versions": versions,
        "blas_pinned": importable("threadpoolctl"),
        "cvxpy": importable("cvxpy"),
    }


def importable(module: str) -> bool:
    """Return whether ``module`` can be imported (what a report may claim was used)."""
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def blas_note(machine: dict[str, Any]) -> str:
    """Return the report's sentence on BLAS threads: pinned only when it really was."""
    if machine.get("blas_pinned", False):
        return "BLAS pinned to 1 thread (threadpoolctl)"
    return ('BLAS not pinned (threadpoolctl missing: pip install "twip-mpc[bench]"), '
            "timings may vary with the BLAS's threads")


def progress_bar(total: int, desc: str) -> Any:
    """Return a tqdm bar on stderr (drawn only on a terminal) for ``total`` steps."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="case", disable=None, leave=False)


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """Pin BLAS/OpenMP to one thread while benchmarking (no-op without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - bench extra
        yield
        return
    with threadpool_limits(limits=1):
        yield


@dataclass
class RecordedLoop:
    """A closed-loop state sequence replayed through controllers.

    Attributes:
        time: (T,) tick times in [s].
        states: (T, 9) full plant states.
        x_ref: (T, N, 8) body references of the recording controller's horizon.
        reference: The reference generator of the recording, for other controllers.
    """

    time: FloatArray
    states: FloatArray
    x_ref: FloatArray
    reference: CommandReference

    @property
    def q(self) -> FloatArray:
        """(T, 3) generalized coordinates in [rad]."""
        return self.states[:, Q_SLICE]

    @property
    def dq(self) -> FloatArray:
        """(T, 3) rates in [rad/s]."""
        return self.states[:, DQ_SLICE]

    @property
    def yaw(self) -> FloatArray:
        """(T,) yaw in [rad]."""
        return self.states[:, State.PSI]

    def observation(self, i: int) -> Observation:
        """The plant observation of tick ``i``."""
        return Observation(time=float(self.time[i]), state=self.states[i].copy())

    def __len__(self) -> int:
        return len(self.q)


def record_closed_loop(duration: float = 10.0, params: RobotParams | None = None,
                       config: MPCConfig | None = None) -> RecordedLoop:
    """Record the default DMD-MPC balancing from φ = 0.1 rad under ±120 N pushes.

    Args:
        duration: Simulated time in [s] (pushes at 2, 4, 6, 8 s).
        params: Robot parameters.
        config: Controller settings of the recording controller.
    """
    params = params or RobotParams()
    controller = DMDMPC(params, config or MPCConfig())
    plant = TWIPPlant(params)
    reference = CommandReference.for_robot(params)
    top = 2.0 * params.axle_to_com
    pushes = [Push((120.0 * (-1) ** i, 0.0, 0.0), (0.0, 0.02, top), 2.0 * (i + 1), 0.1)
              for i in range(int(duration // 2))]
    obs = plant.reset(make_state(0.1))
    ticks = round(duration / controller.control_period)
    elapsed = controller.config.sampling_period * np.arange(controller.config.horizon)
    times, states, refs = [], [], []
    for _ in range(ticks):
        x_ref = reference.body_reference(np.asarray(obs.time + elapsed, dtype=np.float64),
                                         obs.state)
        times.append(obs.time)
        states.append(obs.state)
        refs.append(x_ref)
        tau = controller.step(obs.q, obs.dq, x_ref, yaw=obs.psi)
        obs = plant.step(tau, controller.control_period, pushes)
    return RecordedLoop(np.array(times), np.array(states), np.array(refs), reference)


def time_replay(step: Callable[[int], tuple[FloatArray, float, float, bool]],
                count: int, repeats: int) -> dict[str, Any]:
    """Replay ``count`` ticks ``repeats`` times after one untimed replay.

    ``step(i)`` returns (τ, build µs, solve µs, ok).
    """
    build, solve, torques = [], [], []
    failures = 0
    for i in range(count):  # warm-up replay, not timed: caches, branch predictors, pages
        step(i)
    for repeat in range(repeats):
        for i in range(count):
            tau, b, s, ok = step(i)
            if repeat == 0:
                torques.append(tau)
                failures += not ok
            build.append(b)
            solve.append(s)
    build_us, solve_us = np.array(build), np.array(solve)
    total = build_us + solve_us
    return {
        "build_median_us": float(np.median(build_us)),
        "build_p99_us": float(np.percentile(build_us, 99)),
        "solve_median_us": float(np.median(solve_us)),
        "solve_p99_us": float(np.percentile(solve_us, 99)),
        "total_median_us": float(np.median(total)),
        "total_p99_us": float(np.percentile(total, 99)),
        "failures": int(failures),
        "samples": len(total),
        "torques": np.array(torques),
    }


#: The DMD-MPC configurations of the step-time benchmark: (formulation, solver).
DMD_CONFIGURATIONS: tuple[tuple[str, str], ...] = (
    ("condensed", "daqp"),
    ("condensed", "quadprog"),
    ("sparse", "osqp"),
    ("sparse", "piqp"),
    ("sparse", "clarabel"),
)


def bench_step_time(recording: RecordedLoop | None = None, repeats: int = 3,
                    configurations: Sequence[tuple[str, str]] = DMD_CONFIGURATIONS,
                    extra: Sequence[tuple[Any, ...]] = ()
                    ) -> dict[str, Any]:
    """Time every DMD-MPC formulation and solver on the same recorded closed loop.

    The reference torques come from a high-accuracy solve (Clarabel, gap and
    feasibility tolerances 1e-10). Returns a report with one entry per configuration.

    Args:
        recording: The state sequence; by default
            [`record_closed_loop`][twip.bench.record_closed_loop] (10 s).
        repeats: Replays per configuration (all timed; torques from the first).
        configurations: (formulation, solver) pairs of the DMD-MPC.
        extra: Further (name, factory, same_qp[, max_ticks]) controllers run through the
            controller protocol, such as baselines; ``same_qp`` marks those that solve
            the same QP (24), whose torques are compared with the high-accuracy solve;
            ``max_ticks`` replays only the first ticks (for the slow cvxpy baselines).
    """
    recording = recording or record_closed_loop()
    default = MPCConfig()
    entries: list[dict[str, Any]] = []
    bar = progress_bar(1 + len(configurations) + len(extra), "step-time")
    with single_thread_blas(), warnings.catch_warnings(), bar:
        warnings.simplefilter("ignore", RuntimeWarning)
        reference = DMDMPC(config=default.replace(solver="clarabel"))
        exact = np.array([
            reference.step(recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
            for i in range(len(recording))
        ])
        bar.update()
        for formulation, solver in configurations:
            controller = DMDMPC(config=default.replace(solver=solver, formulation=formulation))

            def step(i: int, c: DMDMPC = controller) -> tuple[FloatArray, float, float, bool]:
                tau = c.step(recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
                return tau, c.last.build_time_us, c.last.solve_time_us, c.last.success

            step(0)  # compile / allocate outside the timing
            result = time_replay(step, len(recording), repeats)
            torques = result.pop("torques")
            entries.append({
                "controller": "dmd-mpc",
                "formulation": formulation,
                "solver": solver,
                **result,
                "max_torque_error": float(np.max(np.abs(torques - exact))),
                "default": solver == default.solver and formulation == (
                    default.formulation or "condensed"),
            })
            bar.update()
        for name, factory, same_qp, *limit in extra:
            controller = factory()
            count = min(len(recording), limit[0]) if limit else len(recording)

            def step_extra(i: int, c: Any = controller) -> tuple[FloatArray, float, float, bool]:
                tau = c.control(recording.observation(i), recording.reference)
                info = c.info
                return tau, info.build_time_us, info.solve_time_us, info.success

            step_extra(0)
            controller.reset()
            result = time_replay(step_extra, count, 1 if same_qp else repeats)
            torques = result.pop("torques")
            entries.append({
                "controller": name,
                "formulation": getattr(controller, "formulation", "-"),
                "solver": getattr(controller, "solver_name", "-"), **result,
                # the torque error only means something for the same QP (24)
                "max_torque_error": (float(np.max(np.abs(torques - exact[:count])))
                                     if same_qp else None),
                "default": False,
            })
            bar.update()
    return {"benchmark": "step-time", "machine": machine_description(),
            "ticks": len(recording), "repeats": repeats, "entries": entries}


def step_split(recording: RecordedLoop, repeats: int = 3) -> dict[str, float]:
    """Split the default controller's step into preparation, update, solve and Python.

    On the recorded states, each tick is timed four ways in turn: the tick preparation
    alone ([`twip.mpc.horizon.fill_tick`][twip.mpc.horizon.fill_tick]), the one compiled call that
    prepares the
    tick and updates the condensed QP
    ([`twip.mpc.fused.tick_condensed`][twip.mpc.fused.tick_condensed]), the DAQP
    solve of that QP, and the whole [`DMDMPC.step`][twip.mpc.template.MPCTemplate.step]. *Update* is
    the compiled call
    minus the preparation; *Python* is the step minus the compiled call and the solve
    (validation, timing, the fallback logic, the record of the step).

    Returns medians in [µs] (keys ``preparation_us``, ``update_us``, ``solve_us``,
    ``python_us``, ``step_us``) and the step's p99 (``step_p99_us``).
    """
    ctrl = DMDMPC()
    qp, sense = ctrl.qp, ctrl._sense
    W: Any = ctrl._workspace
    views = W.views
    clock = time.perf_counter
    prep, fused, solve, step = [], [], [], []
    from twip.decomposition import VELOCITY_INDEX
    from twip.mpc.fused import tick_condensed

    for repeat in range(repeats + 1):
        for i in range(len(recording)):
            q, dq, x_ref = recording.q[i], recording.dq[i], recording.x_ref[i]
            yaw = float(recording.yaw[i])
            t0 = clock()
            ctrl._tick(q, dq, x_ref, yaw)
            t1 = clock()
            tick_condensed(q, dq, yaw, True, x_ref, W.data, W.layout, VELOCITY_INDEX, sense)
            t2 = clock()
            ctrl.solver.solve_finite(qp.H, qp.g, qp.C, views["daqp_upper"],
                                     views["daqp_lower"], sense)
            t3 = clock()
            ctrl.step(q, dq, x_ref, yaw)
            t4 = clock()
            if repeat:  # the first pass warms up
                prep.append(t1 - t0)
                fused.append(t2 - t1)
                solve.append(t3 - t2)
                step.append(t4 - t3)
    med = {name: 1e6 * float(np.median(values))
           for name, values in (("preparation", prep), ("fused", fused), ("solve", solve),
                                ("step", step))}
    return {
        "preparation_us": med["preparation"],
        "update_us": max(med["fused"] - med["preparation"], 0.0),
        "compiled_call_us": med["fused"],
        "solve_us": med["solve"],
        "python_us": max(med["step"] - med["fused"] - med["solve"], 0.0),
        "step_us": med["step"],
        "step_p99_us": 1e6 * float(np.percentile(step, 99)),
    }


def split_table(split: dict[str, float]) -> str:
    """Return the step split as a markdown table."""
    return "\n".join([
        "| preparation [µs] | update [µs] | solve [µs] | Python [µs] | step median [µs] "
        "| step p99 [µs] |",
        "|---:|---:|---:|---:|---:|---:|",
        f"| {split['preparation_us']:.1f} | {split['update_us']:.1f} | {split['solve_us']:.1f} "
        f"| {split['python_us']:.1f} | {split['step_us']:.1f} | {split['step_p99_us']:.1f} |",
    ])


def markdown_table(report: dict[str, Any]) -> str:
    """Return the step-time report as a markdown table."""
    lines = [
        "| controller | formulation | solver | build median [µs] | solve median [µs] "
        "| total median [µs] | total p99 [µs] | failures | max torque error [N·m] |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for e in report["entries"]:
        name = e["solver"] + (" (default)" if e.get("default") else "")
        error = "—" if e["max_torque_error"] is None else f"{e['max_torque_error']:.2e}"
        lines.append(
            f"| {e['controller']} | {e['formulation']} | {name} | {e['build_median_us']:.1f} "
            f"| {e['solve_median_us']:.1f} | {e['total_median_us']:.1f} | {e['total_p99_us']:.1f} "
            f"| {e['failures']} | {error} |"
        )
    m = report["machine"]
    lines.append("")
    lines.append(f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}; "
                 + ", ".join(f"{k} {v}" for k, v in m["versions"].items()) + ".")
    lines.append(f"{report['ticks']} ticks × {report['repeats']} replays; {blas_note(m)}."
                 + ("" if m.get("cvxpy", False) else " cvxpy not installed: no cvxpy baselines."))
    if report.get("split"):
        lines += ["", "Default controller (condensed, DAQP), split of one step (medians; "
                  "preparation + update is one compiled call):", "",
                  split_table(report["split"])]
    return "\n".join(lines)


def write_report(report: dict[str, Any], out: str | Path, stem: str,
                 table: Callable[[dict[str, Any]], str]) -> Path:
    """Write ``stem.json`` and ``stem.md`` into ``out`` and return the folder."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{stem}.json").write_text(json.dumps(report, indent=2))
    (folder / f"{stem}.md").write_text(table(report) + "\n")
    return folder


def baseline_controllers(params: RobotParams | None = None) -> list[tuple[Any, ...]]:
    """The baselines of the step-time benchmark: (name, factory, solves the same QP)."""
    from twip.controllers import build_controller

    params = params or RobotParams()
    out: list[tuple[Any, ...]] = [
        ("lqr", lambda: build_controller("lqr", params), False),
        ("wholebody-mpc", lambda: build_controller("wholebody-mpc", params), False),
    ]
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        pass
    else:
        # the same QP rebuilt in cvxpy every step, written equation by equation (what a
        # user writes first) and from the sparse matrices; 150 ticks each (they are slow)
        out.append(("dmd-mpc-cvxpy", lambda: build_controller("dmd-mpc-cvxpy", params),
                    True, 150))
        out.append(("dmd-mpc-cvxpy (matrices)",
                    lambda: build_controller("dmd-mpc-cvxpy", params, {"model": "matrices"}),
                    True, 150))
    return out


def speedup_over_cvxpy(report: dict[str, Any]) -> float | None:
    """Return the cvxpy baseline's median step time over the default's, same run.

    The baseline is the QP written equation by equation in cvxpy and rebuilt every step.
    """
    default = next((e for e in report["entries"] if e["default"]), None)
    cvxpy = next((e for e in report["entries"] if e["controller"] == "dmd-mpc-cvxpy"), None)
    if default is None or cvxpy is None:
        return None
    return cvxpy["total_median_us"] / default["total_median_us"]


def main_step_time(out: str | Path = "runs/bench", repeats: int = 3,
                   duration: float = 10.0) -> dict[str, Any]:
    """Run the step-time benchmark, print its table and write JSON and markdown."""
    start = time.perf_counter()
    recording = record_closed_loop(duration)
    report = bench_step_time(recording, repeats=repeats, extra=baseline_controllers())
    with single_thread_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        report["split"] = step_split(recording, repeats)
    report["speedup_over_cvxpy"] = speedup_over_cvxpy(report)
    report["wall_time_s"] = time.perf_counter() - start
    write_report(report, out, "step-time", markdown_table)
    print(markdown_table(report))
    return report


#: Integration methods of the built-in plant compared by the realtime benchmark.
REALTIME_METHODS: tuple[str, ...] = ("RK45", "RK45-compiled")


def bench_realtime(scenarios: Sequence[str] | None = None, controller: str | None = None,
                   methods: Sequence[str] = REALTIME_METHODS) -> dict[str, Any]:
    """Wall time and real-time factor of each scenario on the built-in plant.

    Each scenario runs once per integration method of the plant: ``RK45`` through
    ``solve_ivp`` and the same method compiled (the plant's default).
    """
    from twip.scenarios import SCENARIOS, run_scenario

    names = list(scenarios or SCENARIOS)
    entries = []
    bar = progress_bar(len(names) * len(methods), "realtime")
    with single_thread_blas(), warnings.catch_warnings(), bar:
        warnings.simplefilter("ignore", RuntimeWarning)
        for name, method in ((n, m) for n in names for m in methods):
            bar.update()
            scenario = SCENARIOS[name].replace(plant="builtin",
                                               plant_settings={"builtin": {"method": method}})
            if controller is not None:
                scenario = scenario.replace(controller=controller)
            run_scenario(scenario.replace(duration=0.05))  # compile and load kernels untimed
            start = time.perf_counter()
            run = run_scenario(scenario)
            wall = time.perf_counter() - start
            step = run.log["build_time_us"] + run.log["solve_time_us"]
            entries.append({
                "scenario": name,
                "plant_method": method,
                "controller": run.controller.name,
                "simulated_s": float(run.log.simulated_time),
                "wall_time_s": wall,
                "real_time_factor": float(run.log.simulated_time) / wall,
                "step_median_us": float(np.median(step)),
                "fell": bool(run.log.fell),
            })
    return {"benchmark": "realtime", "machine": machine_description(), "entries": entries}


def realtime_table(report: dict[str, Any]) -> str:
    """Return the realtime report as a markdown table."""
    lines = ["| scenario | plant integrator | controller | simulated [s] | wall [s] "
             "| real-time factor | controller step median [µs] |",
             "|---|---|---|---:|---:|---:|---:|"]
    for e in report["entries"]:
        method = {"RK45": "solve_ivp RK45"}.get(e["plant_method"], e["plant_method"])
        lines.append(f"| {e['scenario']} | {method} | {e['controller']} | {e['simulated_s']:.1f} "
                     f"| {e['wall_time_s']:.2f} | {e['real_time_factor']:.1f} "
                     f"| {e['step_median_us']:.0f} |")
    m = report["machine"]
    lines += ["", f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}; "
                  f"{blas_note(m)}."]
    return "\n".join(lines)


def main_realtime(out: str | Path = "runs/bench") -> dict[str, Any]:
    """Run the realtime benchmark, print its table and write JSON and markdown."""
    report = bench_realtime()
    write_report(report, out, "realtime", realtime_table)
    print(realtime_table(report))
    return report


def main_push_envelope(out: str | Path = "runs/bench", *, plot: bool = True,
                       plant: str = "builtin") -> dict[str, Any]:
    """Run the push-envelope sweep, print its table, write JSON, markdown and the plot.

    Args:
        out: Output folder.
        plot: Also draw ``push-envelope.png``.
        plant: Plant name (``"builtin"`` or ``"mujoco"``).
    """
    from twip.envelope import markdown_table as envelope_table
    from twip.envelope import push_envelope

    start = time.perf_counter()
    with single_thread_blas():
        report = push_envelope(plant=plant)
    wall = time.perf_counter() - start
    report["machine"] = machine_description()
    report["wall_time_s"] = wall
    report["trials_per_minute"] = len(report["trials"]) / wall * 60.0 if wall > 0 else None

    def table(rep: dict[str, Any]) -> str:
        rate = rep["trials_per_minute"]
        return envelope_table(rep) + (
            f"\n\n{len(rep['trials'])} trials in {rep['wall_time_s']:.1f} s wall: "
            f"{rate:.1f} trials per minute on {rep['machine']['cores']} cores.")

    folder = write_report(report, out, "push-envelope", table)
    if plot:
        from twip.plots_bench import plot_push_envelope

        plot_push_envelope(report, folder / "push-envelope.png")
    print(table(report))
    return report
