"""What the ground-aware wrapper writes into a controller chain's DMD-MPC plan each tick.

[`GroundAwareController`][twip.ground_aware.GroundAwareController] finds, in the chain it
wraps, the DMD-MPC's condensed QP and sets numbers of it before each solve: the torque
bounds (the grip limit μ_s n̂_j R, in the plant's units: the radius correction's ρ in the
chain divides it, through the writers of [`twip.actuator_health`][twip.actuator_health]),
the motor-speed limit (23d) and the friction cone's measured load (23b). The QP's
structure is built once; only these numbers change.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twip.actuator_health import (
    TorqueBounds,
    find_torque_bounds,
    release_torque_bounds,
    update_torque_bounds,
)


def find_wrapped(controller: Any, kind: type) -> Any:
    """Return the first controller of type ``kind`` in a chain of wrappers, or None."""
    seen = 0
    while controller is not None and seen < 64:
        if isinstance(controller, kind):
            return controller
        controller = controller.__dict__.get("controller") if hasattr(controller,
                                                                      "__dict__") else None
        seen += 1
    return None


class PlanTorqueBounds:
    """The torque bounds of a DMD-MPC's condensed QP in a chain, in the MPC's own units.

    Found and written by the same helpers the actuator-health wrapper uses
    ([`find_torque_bounds`][twip.actuator_health.find_torque_bounds],
    [`update_torque_bounds`][twip.actuator_health.update_torque_bounds]: a limit in the
    plant's units, divided by the radius correction's ρ in the chain).
    """

    def __init__(self, qp: Any, bounds: TorqueBounds) -> None:
        self.qp = qp
        self._bounds = bounds
        self.scale = bounds.scale
        # the last limit set in the plant's units, in the MPC's, and the ratio between
        self.limit = self.bound = math.inf
        self.ratio = 1.0

    @classmethod
    def find(cls, controller: Any) -> PlanTorqueBounds | None:
        """Return the bounds of the first controller in the chain with a condensed QP."""
        from twip.mpc.condensed import CondensedQP
        from twip.mpc.controller import DMDMPC

        bounds = find_torque_bounds(controller)
        qp = getattr(find_wrapped(controller, DMDMPC), "qp", None)
        if bounds is None or not isinstance(qp, CondensedQP):
            return None
        return cls(qp, bounds)

    def set(self, limit: float) -> None:
        """Bound both torques of every step by ±``limit`` in [N·m] (the plant's units)."""
        # the radius ratio the correction applied on the last tick (it is read again,
        # from the estimate of this tick, after this bound is set: one tick of lag)
        rho = self._bounds.ratio
        update_torque_bounds(self._bounds, np.array((limit, limit)), writer="ground_aware")
        self.limit, self.bound, self.ratio = float(limit), float(limit / rho), rho

    def release(self) -> None:
        """Drop this writer's limit (the QP's own bounds or another writer's hold)."""
        release_torque_bounds(self._bounds, "ground_aware")
        self.limit = self.bound = math.inf


class PlanSpeedLimit:
    """The motor-speed limit (23d) of a chain's DMD-MPC, set per tick in the plan's units.

    The condensed QP reads ω_max from its own attribute (the plain-numpy tick) and from
    the compiled tick's workspace scalars; both are written.
    """

    #: Index of ω_max in the compiled tick's scalars (`twip.mpc.fused.build_workspace`).
    SCALAR = 2

    def __init__(self, mpc: Any) -> None:
        self.mpc = mpc
        self.qp = mpc.qp
        self.nominal = float(mpc.params.max_motor_speed)
        workspace = getattr(mpc, "_workspace", None)
        self._scalars = None if workspace is None else workspace.views["scalars"]
        #: The last limit set in [rad/s] (the plan's units).
        self.limit = self.nominal

    @classmethod
    def find(cls, controller: Any) -> PlanSpeedLimit | None:
        """Return the limit of the chain's DMD-MPC with a condensed QP, or None."""
        from twip.mpc.condensed import CondensedQP
        from twip.mpc.controller import DMDMPC

        mpc = find_wrapped(controller, DMDMPC)
        qp = getattr(mpc, "qp", None)
        if not isinstance(qp, CondensedQP) or not mpc.config.motor_speed_limit:
            return None
        return cls(mpc)

    def set(self, ratio: float) -> None:
        """Set the plan's limit to ``ratio`` × ω_max (ratio: ρ̂ = R̂/R₀; 1 the nominal)."""
        ratio = ratio if math.isfinite(ratio) and ratio > 0.0 else 1.0
        self.limit = ratio * self.nominal
        self.qp.max_motor_speed = self.limit
        if self._scalars is not None:
            self._scalars[self.SCALAR] = self.limit


def find_measured_cone(controller: Any) -> Any:
    """Return the condensed QP with a measured-load cone of the chain's DMD-MPC, or None."""
    from twip.mpc.condensed import CondensedQP
    from twip.mpc.controller import DMDMPC

    qp = getattr(find_wrapped(controller, DMDMPC), "qp", None)
    if isinstance(qp, CondensedQP) and qp.measured_load and qp.config.friction_cone:
        return qp
    return None


__all__ = ["PlanSpeedLimit", "PlanTorqueBounds", "find_measured_cone", "find_wrapped"]
