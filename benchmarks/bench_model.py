"""Benchmark of the full-order model: one state derivative, and 20 s of closed loop.

Run with ``python benchmarks/bench_model.py``. Prints the machine, the median and p99
time of one :meth:`twip.TWIPModel.state_derivative` call, and the wall time of 20 s
of simulation with :class:`twip.TWIPPlant` at 100 Hz under a discrete LQR designed on
:meth:`twip.TWIPModel.linearize`, starting from φ = 0.1 rad. BLAS is pinned to one
thread.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.linalg import expm, solve_discrete_are
from threadpoolctl import threadpool_limits

from twip import RobotParams, State, TWIPModel, TWIPPlant, make_state

SAMPLING_PERIOD: float = 0.01  # [s], 100 Hz
DURATION: float = 20.0  # [s]
INITIAL_PITCH: float = 0.1  # [rad]


def cpu_model() -> str:
    """Return the CPU model name from /proc/cpuinfo, or the platform's guess."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def print_machine() -> None:
    """Print the platform, CPU and library versions."""
    print(f"platform : {platform.platform()}")
    print(f"cpu      : {cpu_model()}")
    print(f"python   : {platform.python_version()} ({platform.python_implementation()})")
    print(f"numpy    : {np.__version__}")
    print(f"scipy    : {scipy.__version__}")


def time_state_derivative(model: TWIPModel, repetitions: int) -> np.ndarray:
    """Return the durations in [s] of ``repetitions`` state-derivative calls."""
    state = make_state(0.1, psi=0.3, dphi=0.2, dtheta=(3.0, 2.0))
    tau = np.array([1.0, -0.5])
    pushes = np.array([[20.0, 0.0, 0.0, 0.0, 0.0, 1.0]])
    f = model.state_derivative
    for _ in range(1000):  # warm up
        f(0.0, state, tau, pushes)
    out = np.empty(repetitions)
    clock = time.perf_counter_ns
    for i in range(repetitions):
        start = clock()
        f(0.0, state, tau, pushes)
        out[i] = clock() - start
    return out * 1e-9


def zero_order_hold(A: np.ndarray, B: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the zero-order-hold discretization (A_d, B_d) of ẋ = A x + B u."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    exponential = expm(block * period)
    return exponential[:n, :n], exponential[:n, n:]


def lqr_gain(model: TWIPModel, period: float) -> np.ndarray:
    """Return the discrete LQR gain K (2, 6) of u = −K [q, q̇] at upright."""
    A, B = model.linearize()
    A_d, B_d = zero_order_hold(A, B, period)
    Q = np.diag([100.0, 1.0, 1.0, 1.0, 0.1, 0.1])
    R = np.diag([1.0, 1.0])
    P = solve_discrete_are(A_d, B_d, Q, R)
    return np.linalg.solve(R + B_d.T @ P @ B_d, B_d.T @ P @ A_d)


def simulate(params: RobotParams, gain: np.ndarray, method: str = "RK45"
             ) -> tuple[float, np.ndarray]:
    """Run the closed loop for DURATION seconds; return (wall time in [s], final state)."""
    plant = TWIPPlant(params, method=method)
    plant.reset(make_state(INITIAL_PITCH))
    plant.step([0.0, 0.0], SAMPLING_PERIOD)  # load compiled kernels outside the timing
    observation = plant.reset(make_state(INITIAL_PITCH))
    limit = params.max_torque
    steps = round(DURATION / SAMPLING_PERIOD)
    start = time.perf_counter()
    for _ in range(steps):
        x = np.concatenate([observation.q, observation.dq])
        tau = np.clip(-gain @ x, -limit, limit)
        observation = plant.step(tau, SAMPLING_PERIOD)
    return time.perf_counter() - start, observation.state


def main() -> None:
    """Run the benchmark and print a table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repetitions", type=int, default=100_000)
    args = parser.parse_args()
    with threadpool_limits(limits=1, user_api="blas"):
        print_machine()
        params = RobotParams()
        model = TWIPModel(params)
        durations = time_state_derivative(model, args.repetitions)
        gain = lqr_gain(model, SAMPLING_PERIOD)
        wall, final = simulate(params, gain)
        wall_compiled, final_compiled = simulate(params, gain, "RK45-compiled")
    median, p99 = np.percentile(durations, [50, 99])
    print()
    print(f"{'benchmark':<44} {'value':>12}")
    print(f"{'-' * 44} {'-' * 12}")
    print(f"{'state_derivative median':<44} {median * 1e6:>9.2f} µs")
    print(f"{'state_derivative p99':<44} {p99 * 1e6:>9.2f} µs")
    print(f"{'(repetitions)':<44} {args.repetitions:>12d}")
    label = f"TWIPPlant {DURATION:g} s at {1 / SAMPLING_PERIOD:g} Hz, LQR (wall)"
    print(f"{label:<44} {wall:>10.3f} s")
    print(f"{'real-time factor':<44} {DURATION / wall:>11.1f}x")
    label = "same, plant method RK45-compiled (wall)"
    print(f"{label:<44} {wall_compiled:>10.3f} s")
    print(f"{'real-time factor':<44} {DURATION / wall_compiled:>11.1f}x")
    print(f"{'final state difference, the two methods':<44} "
          f"{np.max(np.abs(final - final_compiled)):>12.2e}")
    print(f"{'final |phi| [rad]':<44} {abs(final[State.PHI]):>12.2e}")
    print(f"{'final x [m]':<44} {final[State.X]:>12.2e}")


if __name__ == "__main__":
    main()
