r"""Friction feedforward: cancel the friction the MPC's model lacks, from the robot's parameters.

The paper's prediction model (Sections II–III) has no friction, but the robot has two
kinds ([`twip.params.RobotParams`][twip.params.RobotParams]): the motors' viscous friction
$b(\dot\theta_j - \dot\phi)$, internal between body and wheel, and the wheels'
rolling resistance $F_j$, a couple $-R F_j$ on wheel j from the ground.
Both are robot parameters a user knows, so the controller adds to its planned torque

$$
\tau_j = \tau_j^{plan} - b(\dot\theta_j - \dot\phi) - R\,F_j(R\dot\theta_j).
$$

The first term cancels the motor friction exactly: it acts on the same path as the
motor torque (+ on the body, − on the wheel). The second cancels the rolling couple on
the wheel's spin; since that couple is reacted by the ground, not by the body, the
body then feels −R F_j, which the MPC's pitch feedback takes up, as it takes up a push
(the body still leans into the motion). Without it, in station keeping with the
absolute position reference the robot drives back after a push against a drag its
model lacks and is still moving when the next push comes (docs/fidelity.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.model import TWIPModel, rolling_forces
from twip.params import RobotParams
from twip.validation import as_vector

FloatArray = NDArray[np.float64]


class FrictionFeedforward:
    """The feedforward torque of the module docstring, for a robot of ``params``.

    Args:
        params: Robot parameters (motor friction and rolling resistance).
        motor: Cancel the motors' viscous friction.
        rolling: Cancel the rolling resistance's couple on the wheels.
    """

    def __init__(self, params: RobotParams, *, motor: bool = True, rolling: bool = True) -> None:
        self.params = params
        self.motor = bool(motor)
        self.rolling = bool(rolling)
        self._model = TWIPModel(params)

    def torque(self, dq: ArrayLike) -> FloatArray:
        """Return the torques ``[τ_r, τ_l]`` in [N·m] to add to the plan.

        Args:
            dq: ``[φ̇, θ̇_r, θ̇_l]`` in [rad/s] (measured).
        """
        dq = as_vector(dq, 3, "dq = [dphi, dtheta_r, dtheta_l]")
        dphi, dth_r, dth_l = float(dq[0]), float(dq[1]), float(dq[2])
        out_r = out_l = 0.0
        if self.motor:
            b = self.params.motor_viscous_friction
            out_r -= b * (dth_r - dphi)
            out_l -= b * (dth_l - dphi)
        if self.rolling:
            f_r, f_l = rolling_forces(self._model.constants, dth_r, dth_l)
            R = self.params.wheel_radius
            out_r -= R * f_r
            out_l -= R * f_l
        return np.array((out_r, out_l))

    def apply(self, tau: ArrayLike, dq: ArrayLike) -> FloatArray:
        """Return ``tau`` plus the feedforward, clipped to ``±params.max_torque``, in [N·m]."""
        limit = self.params.max_torque
        total = np.asarray(tau, dtype=np.float64) + self.torque(dq)
        return np.array((min(max(float(total[0]), -limit), limit),
                         min(max(float(total[1]), -limit), limit)))
