"""Open-loop agreement of the MuJoCo plant with the built-in plant on rolling resistance and slope.

Run with ``python benchmarks/compare_ground_openloop.py``. From the same state and
constant torques for 1 s (stepped at 100 Hz), prints the largest difference between
the two plants in φ [rad], v [m/s] and x [m], and how far each plant moved, for:
near-steady states (each plant's unstable equilibrium, slightly off so that it
moves): rolling at 1 m/s leaning 0.8° with the torque that holds the speed, with and
without rolling resistance; held still and driven up a 5° slope. The largest |φ|
shows that no case falls over (where MuJoCo's body would hit the floor).
"""

from __future__ import annotations

import math

import numpy as np

from twip import RobotParams, State, TWIPPlant, make_state
from twip.plants.mujoco import MujocoPlant

PERIOD: float = 0.01  # [s]
DURATION: float = 1.0  # [s]


def trajectory(plant, state: np.ndarray, tau: tuple[float, float]) -> np.ndarray:
    """Return the states of ``plant`` over the run."""
    states = [plant.reset(state).state]
    for _ in range(round(DURATION / PERIOD)):
        states.append(plant.step(tau, PERIOD).state)
    return np.array(states)


def main() -> None:
    """Print the table."""
    base = RobotParams()
    no_rolling = base.replace(rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0)
    R = base.wheel_radius
    slope = math.radians(5.0)
    hold = -R * base.total_mass * base.gravity * math.sin(slope) / 2.0  # per wheel [N·m]
    print(f"{'case':38s} {'max|phi|':>9s} {'max|dphi|':>10s} {'max|dv|':>9s} {'max|dx|':>9s} "
          f"{'x builtin':>10s} {'x mujoco':>9s}")
    for label, params, incline, phi0, speed0, tau in (
        ("1 m/s, no rolling resistance", no_rolling, 0.0, 0.0135, 1.0, (-0.5, -0.5)),
        ("1 m/s, rolling resistance", base, 0.0, 0.0135, 1.0, (-0.996, -0.996)),
        ("held on 5 deg, rolling resistance", base, slope, 0.1105, 0.0, (hold, hold)),
        ("0.5 m/s up 5 deg, rolling resistance", base, slope, 0.1115, 0.5,
         (hold - 0.6, hold - 0.6)),
    ):
        state = make_state(phi0, dtheta=(speed0 / R, speed0 / R))
        builtin = trajectory(TWIPPlant(params, incline=incline, rtol=1e-10, atol=1e-12),
                             state, tau)
        mujoco = trajectory(MujocoPlant(params, incline=incline), state, tau)

        def speed(states: np.ndarray) -> np.ndarray:
            return 0.5 * R * (states[:, State.DTHETA_R] + states[:, State.DTHETA_L])

        dphi = np.max(np.abs(builtin[:, State.PHI] - mujoco[:, State.PHI]))
        dv = np.max(np.abs(speed(builtin) - speed(mujoco)))
        dx = np.max(np.abs(builtin[:, State.X] - mujoco[:, State.X]))
        largest = np.max(np.abs(builtin[:, State.PHI]))
        print(f"{label:38s} {largest:9.3f} {dphi:10.2e} {dv:9.2e} {dx:9.2e} "
              f"{builtin[-1, State.X]:10.4f} {mujoco[-1, State.X]:9.4f}")


if __name__ == "__main__":
    main()
