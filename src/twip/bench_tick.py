"""The compiled tick: each controller's step beside the compiled floor, and its torques.

`replay_controllers` replays a recorded closed loop through the default DMD-MPC,
the offset-free design (`twip.compensation.DisturbanceObserver` around it; also with
the bound of (19) that does not follow the body, ``feedback_lean_reach`` unset), the
LQR and the whole-body MPC and returns their torques; ``benchmarks/record_torques.py``
saves them, and the tests compare today's code with a recording made before the
compiled tick (to 1e-9 N·m).

`bench_compiled_tick` times, tick by tick in turn on the same recorded states,
the compiled floor (`twip.mpc.fused.tick_solve_condensed`, the one call of the
default step), `twip.mpc.DMDMPC.step`, the controller protocol's ``control`` of
the plain and the offset-free design, the whole-body MPC and the LQR, and reports the
medians, p99 and the ratios of the issue's targets.
"""

from __future__ import annotations

import gc
import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.bench import RecordedLoop, machine_description, record_closed_loop, single_thread_blas
from twip.bench_peers import TwipEntries
from twip.compensation import DisturbanceObserver
from twip.controllers.lqr import LQRController
from twip.controllers.wholebody_mpc import WholeBodyMPC
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import CommandReference

FloatArray = NDArray[np.float64]

#: The controllers of `replay_controllers`: name -> factory of the robot parameters.
REPLAYED: dict[str, Any] = {
    "dmd_mpc": DMDMPC,
    "offset_free": lambda p: DisturbanceObserver(DMDMPC(p), p),
    # the one-sided bound that does not follow the body (feedback_lean_reach unset):
    # the offset-free torques before the reach, kept to show that rule is unchanged
    "offset_free_fixed_bound": lambda p: DisturbanceObserver(
        DMDMPC(p, MPCConfig(feedback_lean_reach=None)), p),
    "lqr": LQRController,
    "wholebody_mpc": WholeBodyMPC,
}


def recording_from_arrays(time_s: FloatArray, states: FloatArray, x_ref: FloatArray,
                          params: RobotParams | None = None) -> RecordedLoop:
    """A `RecordedLoop` from saved arrays, with the recording's reference generator."""
    p = params or RobotParams()
    reference = CommandReference(com_height=p.axle_to_com, wheel_radius=p.wheel_radius)
    return RecordedLoop(np.asarray(time_s), np.asarray(states), np.asarray(x_ref), reference)


def replay_controllers(recording: RecordedLoop, params: RobotParams | None = None
                       ) -> dict[str, FloatArray]:
    """Return each controller's torques (T, 2) in [N·m] on the recorded states.

    ``dmd_mpc_step`` is the DMD-MPC's `twip.mpc.DMDMPC.step` on the recorded
    body references; the others run the controller protocol's ``control``.
    """
    p = params or RobotParams()
    out: dict[str, FloatArray] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        controller = DMDMPC(p)
        out["dmd_mpc_step"] = np.array([
            controller.step(recording.q[i], recording.dq[i], recording.x_ref[i],
                            recording.yaw[i]) for i in range(len(recording))])
        for name, factory in REPLAYED.items():
            controller = factory(p)
            out[name] = np.array([controller.control(recording.observation(i),
                                                     recording.reference)
                                  for i in range(len(recording))])
    return out


def bench_compiled_tick(recording: RecordedLoop | None = None, repeats: int = 3
                        ) -> dict[str, Any]:
    """Time the compiled floor and every controller's tick, interleaved, on one recording.

    Returns ``{entries: {name: {median_us, p99_us}}, ratios: {...}}`` with the ratios
    of the issue's targets: step / floor, offset-free / plain (controller protocol),
    whole-body / step, and the p99 / median of the step.
    """
    recording = recording or record_closed_loop()
    p = RobotParams()
    twip = TwipEntries(MPCConfig().horizon)
    plain, offset_free = DMDMPC(p), DisturbanceObserver(DMDMPC(p), p)
    wholebody, lqr = WholeBodyMPC(p), LQRController(p)
    q = [np.ascontiguousarray(v) for v in recording.q]
    dq = [np.ascontiguousarray(v) for v in recording.dq]
    yaw = [float(v) for v in recording.yaw]
    x_ref = [np.ascontiguousarray(v) for v in recording.x_ref]
    observations = [recording.observation(i) for i in range(len(recording))]
    reference = recording.reference
    entries: dict[str, Any] = {
        "floor": lambda i: twip.floor(q[i], dq[i], x_ref[i], yaw[i]),
        "step": lambda i: twip.step(q[i], dq[i], x_ref[i], yaw[i]),
        "control": lambda i: plain.control(observations[i], reference),
        "offset_free": lambda i: offset_free.control(observations[i], reference),
        "wholebody_step": lambda i: wholebody.step(q[i], dq[i], x_ref[i], yaw[i]),
        "lqr": lambda i: lqr.control(observations[i], reference),
    }
    times: dict[str, list[float]] = {name: [] for name in entries}
    iterations: list[int] = []  # the step's DAQP iterations, tick by tick (the tail's cause)
    passes = {name: 0 for name in entries}  # GC passes that started inside a timed call
    current: list[str | None] = [None]

    def count_pass(phase: str, info: dict[str, Any]) -> None:
        if phase == "start" and current[0] is not None:
            passes[current[0]] += 1

    clock = time.perf_counter
    gc.callbacks.append(count_pass)
    try:
        with single_thread_blas(), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for repeat in range(repeats + 1):
                for controller in (twip.controller, plain, offset_free, wholebody, lqr):
                    controller.reset()
                for i in range(len(q)):
                    for name, step in entries.items():
                        current[0] = name
                        start = clock()
                        step(i)
                        elapsed = clock() - start
                        current[0] = None
                        if repeat:  # the first replay warms up
                            times[name].append(elapsed)
                            if name == "step":
                                iterations.append(twip.controller.last.iterations)
    finally:
        gc.callbacks.remove(count_pass)
    stats = {}
    for name, values in times.items():
        us = 1e6 * np.array(values)
        stats[name] = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
    med = {name: value["median_us"] for name, value in stats.items()}
    ratios = {
        "step / floor": med["step"] / med["floor"],
        "step p99 / median": stats["step"]["p99_us"] / med["step"],
        "offset-free / plain (control)": med["offset_free"] / med["control"],
        "offset-free / step": med["offset_free"] / med["step"],
        "whole-body / step": med["wholebody_step"] / med["step"],
        "lqr / step": med["lqr"] / med["step"],
    }
    return {"benchmark": "compiled-tick", "machine": machine_description(),
            "ticks": len(q), "repeats": repeats, "entries": stats, "ratios": ratios,
            "step_tail": step_tail(np.array(times["step"]), np.array(iterations), repeats,
                                   passes)}


def step_tail(seconds: FloatArray, iterations: NDArray[np.int64], repeats: int,
              passes: dict[str, int]) -> dict[str, Any]:
    """Where the step's p99 comes from: the QP's work, the host, or the garbage collector.

    Args:
        seconds: The step's times (repeats × ticks,) in [s], replay by replay.
        iterations: DAQP's iterations of each of those ticks.
        repeats: The timed replays.
        passes: Per entry, the GC passes that started inside its timed calls.

    Returns:
        ``p99_over_median_of_tick_minima``: the p99 / median of each tick's fastest time
        over the replays (the tail that the ticks' own work makes, the host's noise
        mostly removed); ``tail_share_above_one_iteration``: the share of the ticks at or
        above the p99 whose QP took more than one DAQP iteration (against
        ``share_above_one_iteration`` of all ticks); ``gc_passes``: ``passes``.
    """
    us = 1e6 * seconds
    minima = us.reshape(repeats, -1).min(axis=0)
    tail = us >= np.percentile(us, 99)
    return {
        "p99_over_median_of_tick_minima": float(np.percentile(minima, 99) / np.median(minima)),
        "tail_share_above_one_iteration": float(np.mean(iterations[tail] > 1)),
        "share_above_one_iteration": float(np.mean(iterations > 1)),
        "gc_passes": dict(passes),
    }


def compiled_tick_table(report: dict[str, Any]) -> str:
    """Markdown table of `bench_compiled_tick`: medians, p99, then the ratios."""
    lines = ["| entry | median [µs] | p99 [µs] |", "|---|---|---|"]
    for name, value in report["entries"].items():
        lines.append(f"| {name} | {value['median_us']:.1f} | {value['p99_us']:.1f} |")
    lines += ["", "| ratio | value |", "|---|---|"]
    lines += [f"| {name} | {value:.2f} |" for name, value in report["ratios"].items()]
    tail = report.get("step_tail")
    if tail is not None:
        passes = sum(tail["gc_passes"].values())
        lines += ["", "| step's tail | value |", "|---|---|",
                  f"| p99 / median of each tick's fastest replay | "
                  f"{tail['p99_over_median_of_tick_minima']:.2f} |",
                  f"| ticks >= p99 with > 1 DAQP iteration | "
                  f"{100 * tail['tail_share_above_one_iteration']:.0f} % "
                  f"(all ticks: {100 * tail['share_above_one_iteration']:.0f} %) |",
                  f"| GC passes inside timed calls (all entries) | {passes} |"]
    return "\n".join(lines)
