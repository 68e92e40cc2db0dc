r"""Fallback policies of the MPCs: what to apply when a tick's QP gives no usable plan.

A tick falls back when the solver reports a failure, raises, or reports success with a
non-finite or malformed solution, and when the measurement itself is not finite. Two
policies, chosen by the MPC setting ``fallback``:

- ``"lqr"`` (the default): the discrete LQR of [`twip.controllers.lqr`][twip.controllers.lqr]
  designed on
  the controller's own [`RobotParams`][twip.params.RobotParams] and control period. It keeps
  feedback on the measured state, so a long solver outage during a push is survived.
- ``"shifted-plan"``: the last good plan, replayed open loop and shifted by its age
  ([`twip.control.ShiftedPlan`][twip.control.ShiftedPlan]); zero torque before the first plan.
  Without
  feedback, about 20 failed ticks in a row during a 120 N push make the robot fall.

Whatever the policy, a non-finite torque is never returned: a measurement that is not
finite (the LQR cannot use it) holds the last applied torque, zero before the first.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from twip.control import ShiftedPlan
from twip.exceptions import ParameterError
from twip.params import RobotParams

FloatArray = NDArray[np.float64]

#: The fallback policies an MPC accepts (setting ``fallback``).
FALLBACKS: tuple[str, ...] = ("lqr", "shifted-plan")


class FallbackPolicy(Protocol):
    """What an MPC applies on a failed tick."""

    name: str
    #: Whether [`store`][twip.controllers.fallback.FallbackPolicy.store] uses the plans (else the
    #: MPC need not form them).
    needs_plan: bool

    def clear(self) -> None:
        """Forget any stored plan (at reset)."""
        ...

    def store(self, plan: FloatArray) -> None:
        """Keep the torque plan (steps, 2) in [N·m] of a successful tick."""
        ...

    def next_torque(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray,
                    yaw: float | None) -> FloatArray:
        """Return the torques ``[τ_r, τ_l]`` in [N·m] of a failed tick (may be non-finite)."""
        ...


class ShiftedPlanFallback:
    """The open-loop policy: `twip.control.ShiftedPlan` behind `FallbackPolicy`.

    Args:
        sampling_period: The plan's step Δt in [s].
        control_period: The control loop's period T in [s].
    """

    name = "shifted-plan"
    needs_plan = True

    def __init__(self, sampling_period: float, control_period: float) -> None:
        self.plan = ShiftedPlan(sampling_period, control_period)

    def clear(self) -> None:
        """Forget the plan."""
        self.plan.clear()

    def store(self, plan: FloatArray) -> None:
        """Keep a new plan of torques (steps, 2) in [N·m]."""
        self.plan.store(plan)

    def next_torque(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray,
                    yaw: float | None) -> FloatArray:
        """Return the plan's torques for now (the measurement is not used)."""
        del q, dq, x_ref, yaw
        return self.plan.next_torque()


class LQRFallback:
    """The feedback policy: the LQR baseline on the MPC's own model.

    Args:
        params: The MPC's robot parameters (the LQR is designed on them).
        control_period: The control loop's period T in [s] (the LQR's sampling period).
    """

    name = "lqr"
    needs_plan = False

    def __init__(self, params: RobotParams, control_period: float) -> None:
        from twip.controllers.lqr import LQRConfig, LQRController

        self.lqr = LQRController(params, LQRConfig(control_period=control_period))

    def clear(self) -> None:
        """Nothing to forget (the LQR is memoryless)."""

    def store(self, plan: FloatArray) -> None:
        """Ignore the plan (the LQR needs none)."""
        del plan

    def next_torque(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray,
                    yaw: float | None) -> FloatArray:
        """Return the LQR's saturated torques on the measurement and the reference's row k = 1."""
        return self.lqr.compute_torque(q, dq, x_ref[0], yaw)


def build_fallback(name: str, params: RobotParams, sampling_period: float,
                   control_period: float) -> FallbackPolicy:
    """Return the fallback policy ``name`` (see [`FALLBACKS`][twip.controllers.fallback.FALLBACKS]).

    Raises:
        ParameterError: If the name is unknown.
    """
    if name == "lqr":
        return LQRFallback(params, control_period)
    if name == "shifted-plan":
        return ShiftedPlanFallback(sampling_period, control_period)
    raise ParameterError("fallback", name, f"one of {', '.join(FALLBACKS)}")
