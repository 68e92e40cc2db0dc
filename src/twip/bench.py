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
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import TWIPPlant, make_state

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
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "versions": versions,
    }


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
        q: (T, 3) generalized coordinates in [rad].
        dq: (T, 3) rates in [rad/s].
        yaw: (T,) yaw in [rad].
        x_ref: (T, N, 8) body references.
    """

    q: FloatArray
    dq: FloatArray
    yaw: FloatArray
    x_ref: FloatArray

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
    reference = CommandReference(com_height=params.axle_to_com)
    top = 2.0 * params.axle_to_com
    pushes = [Push((120.0 * (-1) ** i, 0.0, 0.0), (0.0, 0.02, top), 2.0 * (i + 1), 0.1)
              for i in range(int(duration // 2))]
    obs = plant.reset(make_state(0.1))
    ticks = round(duration / controller.control_period)
    elapsed = controller.config.sampling_period * np.arange(controller.config.horizon)
    q, dq, yaw, refs = [], [], [], []
    for _ in range(ticks):
        x_ref = reference.body_reference(obs.time + elapsed, obs.state)
        q.append(obs.q)
        dq.append(obs.dq)
        yaw.append(obs.psi)
        refs.append(x_ref)
        tau = controller.step(obs.q, obs.dq, x_ref, yaw=obs.psi)
        obs = plant.step(tau, controller.control_period, pushes)
    return RecordedLoop(np.array(q), np.array(dq), np.array(yaw), np.array(refs))


def time_replay(step: Callable[[int], tuple[FloatArray, float, float, bool]],
                count: int, repeats: int) -> dict[str, Any]:
    """Replay ``count`` ticks ``repeats`` times; ``step(i)`` returns (τ, build µs, solve µs, ok)."""
    build, solve, torques = [], [], []
    failures = 0
    for repeat in range(repeats):
        for i in range(count):
            tau, b, s, ok = step(i)
            if repeat == 0:
                torques.append(tau)
                failures += not ok
            build.append(b)
            solve.append(s)
    b, s = np.array(build), np.array(solve)
    total = b + s
    return {
        "build_median_us": float(np.median(b)),
        "build_p99_us": float(np.percentile(b, 99)),
        "solve_median_us": float(np.median(s)),
        "solve_p99_us": float(np.percentile(s, 99)),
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
                    extra: Sequence[tuple[str, Callable[[], Any]]] = ()) -> dict[str, Any]:
    """Time every DMD-MPC formulation and solver on the same recorded closed loop.

    The reference torques come from a high-accuracy solve (Clarabel, gap and
    feasibility tolerances 1e-10). Returns a report with one entry per configuration.

    Args:
        recording: The state sequence; by default :func:`record_closed_loop` (10 s).
        repeats: Replays per configuration (all timed; torques from the first).
        configurations: (formulation, solver) pairs of the DMD-MPC.
        extra: Further (name, factory) controllers with a ``step(q, dq, x_ref, yaw)``
            method, such as baselines.
    """
    recording = recording or record_closed_loop()
    default = MPCConfig()
    entries: list[dict[str, Any]] = []
    with single_thread_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        reference = DMDMPC(config=default.replace(solver="clarabel"))
        exact = np.array([
            reference.step(recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
            for i in range(len(recording))
        ])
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
        for name, factory in extra:
            controller = factory()

            def step_extra(i: int, c: Any = controller) -> tuple[FloatArray, float, float, bool]:
                tau = c.step(recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
                info = c.info
                return tau, info.build_time_us, info.solve_time_us, info.success

            result = time_replay(step_extra, len(recording), 1)
            torques = result.pop("torques")
            entries.append({"controller": name,
                            "formulation": getattr(controller, "formulation", "-"),
                            "solver": getattr(controller, "solver_name", "-"), **result,
                            "max_torque_error": float(np.max(np.abs(torques - exact))),
                            "default": False})
    return {"benchmark": "step-time", "machine": machine_description(),
            "ticks": len(recording), "repeats": repeats, "entries": entries}


def markdown_table(report: dict[str, Any]) -> str:
    """Return the step-time report as a markdown table."""
    lines = [
        "| controller | formulation | solver | build median [µs] | solve median [µs] "
        "| total median [µs] | total p99 [µs] | failures | max torque error [N·m] |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for e in report["entries"]:
        name = e["solver"] + (" (default)" if e.get("default") else "")
        lines.append(
            f"| {e['controller']} | {e['formulation']} | {name} | {e['build_median_us']:.1f} "
            f"| {e['solve_median_us']:.1f} | {e['total_median_us']:.1f} | {e['total_p99_us']:.1f} "
            f"| {e['failures']} | {e['max_torque_error']:.2e} |"
        )
    m = report["machine"]
    lines.append("")
    lines.append(f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}; "
                 + ", ".join(f"{k} {v}" for k, v in m["versions"].items()) + ".")
    lines.append(f"{report['ticks']} ticks × {report['repeats']} replays; BLAS pinned to 1 thread.")
    return "\n".join(lines)


def write_report(report: dict[str, Any], out: str | Path, stem: str,
                 table: Callable[[dict[str, Any]], str]) -> Path:
    """Write ``stem.json`` and ``stem.md`` into ``out`` and return the folder."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{stem}.json").write_text(json.dumps(report, indent=2))
    (folder / f"{stem}.md").write_text(table(report) + "\n")
    return folder


def main_step_time(out: str | Path = "runs/bench", repeats: int = 3) -> dict[str, Any]:
    """Run the step-time benchmark, print its table and write JSON and markdown."""
    start = time.perf_counter()
    report = bench_step_time(repeats=repeats)
    report["wall_time_s"] = time.perf_counter() - start
    write_report(report, out, "step-time", markdown_table)
    print(markdown_table(report))
    return report
