"""Open-loop agreement of the MuJoCo plant with the built-in plant, by integrator and timestep.

Run with ``python benchmarks/compare_plants_openloop.py`` (needs ``pip install
"twip-mpc[mujoco]"``). From the same initial state and with the same constant torques for
0.5 s (stepped at 100 Hz), it prints the largest difference between
:class:`twip.plants.mujoco.MujocoPlant` and :class:`twip.TWIPPlant` (RK45 with
rtol = 1e-10, atol = 1e-12) in φ, θ_j, x, y and ψ, and the MuJoCo plant's wall time,
for two cases:

* ``fall``: φ0 = 0.1 rad, τ = 0 — falls forward to φ ≈ 0.61 rad.
* ``turn``: φ0 = 0.1 rad, θ̇ = (3, −1) rad/s, τ = (0.5, −0.5) N·m — falls while
  turning left.

The contact time constant follows the timestep (:func:`default_solref`: 1 ms, or two
timesteps when longer) unless a row sets it; the last rows show that the difference
shrinks in proportion to the time constant, i.e. it is the soft contact's.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from twip import RobotParams, State, TWIPPlant, make_state
from twip.plants.mujoco import MujocoPlant

PERIOD: float = 0.01  # [s], 100 Hz
DURATION: float = 0.5  # [s]
CASES: dict[str, tuple[np.ndarray, tuple[float, float]]] = {
    "fall": (make_state(0.1), (0.0, 0.0)),
    "turn": (make_state(0.1, dtheta=(3.0, -1.0)), (0.5, -0.5)),
}
#: Plant settings to compare: (label, keyword arguments of MujocoPlant).
CONFIGURATIONS: list[tuple[str, dict]] = [
    ("RK4 0.25 ms", {"integrator": "RK4", "timestep": 0.00025}),
    ("RK4 0.5 ms (default)", {"integrator": "RK4", "timestep": 0.0005}),
    ("RK4 1 ms", {"integrator": "RK4", "timestep": 0.001}),
    ("RK4 2 ms", {"integrator": "RK4", "timestep": 0.002}),
    ("Euler 0.5 ms", {"integrator": "Euler", "timestep": 0.0005}),
    ("Euler 0.1 ms", {"integrator": "Euler", "timestep": 0.0001}),
    ("implicitfast 0.5 ms", {"integrator": "implicitfast", "timestep": 0.0005}),
    ("RK4 0.5 ms, no noslip", {"integrator": "RK4", "noslip_iterations": 0}),
    ("RK4 0.25 ms, tc 0.5 ms", {"timestep": 0.00025, "solref": (0.0005, 1.0)}),
    ("RK4 0.1 ms, tc 0.2 ms", {"timestep": 0.0001, "solref": (0.0002, 1.0)}),
]


def trajectory(plant, state: np.ndarray, tau: tuple[float, float]) -> np.ndarray:
    """Return the states (51, 9) of ``plant`` over the run."""
    states = [plant.reset(state).state]
    for _ in range(round(DURATION / PERIOD)):
        states.append(plant.step(tau, PERIOD).state)
    return np.array(states)


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args()
    import mujoco

    params = RobotParams()
    print(f"platform : {platform.platform()}")
    print(f"mujoco   : {mujoco.__version__}, numpy {np.__version__}")
    print(f"open loop for {DURATION} s at {1 / PERIOD:.0f} Hz; max |MuJoCo - built-in|")
    references = {
        name: trajectory(TWIPPlant(params, rtol=1e-10, atol=1e-12), state, tau)
        for name, (state, tau) in CASES.items()
    }
    header = (
        f"{'configuration':24s} {'case':5s} {'phi [rad]':>10s} {'theta [rad]':>11s} "
        f"{'x [m]':>9s} {'y [m]':>9s} {'psi [rad]':>10s} {'wall [s]':>9s}"
    )
    print(header)
    print("-" * len(header))
    for label, settings in CONFIGURATIONS:
        for name, (state, tau) in CASES.items():
            plant = MujocoPlant(params, **settings)
            start = time.perf_counter()
            simulated = trajectory(plant, state, tau)
            wall = time.perf_counter() - start
            error = np.max(np.abs(simulated - references[name]), axis=0)
            theta = max(error[State.THETA_R], error[State.THETA_L])
            print(
                f"{label:24s} {name:5s} {error[State.PHI]:10.1e} {theta:11.1e} "
                f"{error[State.X]:9.1e} {error[State.Y]:9.1e} {error[State.PSI]:10.1e} "
                f"{wall:9.3f}"
            )


if __name__ == "__main__":
    main()
