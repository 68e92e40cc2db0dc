r"""The one adapter between a robot's raw readings and twip's conventions.

A real robot (or a robot model file simulated as it is) reports its body-frame pitch,
its wheel encoders in its driver's order and sign, and takes motor commands in the
same order and sign. twip's models and controllers use the conventions of the paper
([`twip.simulation.Observation`][twip.simulation.Observation],
[`twip.mpc.controller.DMDMPC.step`][twip.mpc.template.MPCTemplate.step]).
[`RobotAdapter`][twip.adapter.RobotAdapter] converts between the two, once, in both directions:

============================  ======================================  ======  ===============
twip quantity                 from raw readings                       unit    order / sign
============================  ======================================  ======  ===============
pitch φ (CoM-line lean)       φ_body + δ (``com_pitch_offset``)        rad     + leans forward
pitch rate φ̇                 φ̇_body                                  rad/s   + forward
wheel angle θ_j (absolute)    φ_body + s_j·q_raw[order[j]]            rad     [right, left],
                                                                              + rolls forward
wheel rate θ̇_j               φ̇_body + s_j·q̇_raw[order[j]]           rad/s   [right, left]
yaw ψ, x, y                   as given (axle midpoint, world)         rad, m  + counter-clockwise
torque τ_j (motor on body)    raw command u[order[j]] = −s_j·τ_j/g_j  N·m     [right, left]
============================  ======================================  ======  ===============

Here q_raw are the encoder (joint) angles in the raw order, s_j the per-wheel axis sign
(+1 when a positive joint angle rolls wheel j forward, i.e. its hinge axis points
left), and g_j the gear of the raw command (1 for a joint torque). The wheel receives
−τ_j about the left-pointing axle: τ_j is the reaction torque of the motor on the body,
as in the paper's eq. (2).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.exceptions import ParameterError, ShapeError
from twip.model import STATE_SIZE, State
from twip.params import RobotParams

FloatArray = NDArray[np.float64]

#: Relative difference in total mass above which
#: [`warn_if_default_controller`][twip.adapter.warn_if_default_controller] warns.
MASS_MISMATCH: float = 0.03


@dataclass(frozen=True)
class RobotAdapter:
    """Raw robot readings to twip's [`Observation`][twip.simulation.Observation] state, and back.

    Args:
        wheel_order: Index in the raw order of ``[right, left]`` (``(1, 0)`` for a
            driver that lists the left wheel first).
        axis_sign: Per wheel ``[right, left]``: +1 if a positive raw angle rolls the
            wheel forward, −1 if backward.
        com_pitch_offset: δ in [rad]: angle of the axle-to-CoM line from the body
            frame's long axis, + forward (see [`twip.params.RobotParams`][twip.params.RobotParams]).
        gear: Per raw command ``[raw 0, raw 1]``: joint torque per unit command (1).
    """

    wheel_order: tuple[int, int] = (0, 1)
    axis_sign: tuple[float, float] = (1.0, 1.0)
    com_pitch_offset: float = 0.0
    gear: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        if sorted(self.wheel_order) != [0, 1]:
            raise ParameterError("wheel_order", self.wheel_order, "(0, 1) or (1, 0)")
        if any(s not in (1.0, -1.0) for s in self.axis_sign) or len(self.axis_sign) != 2:
            raise ParameterError("axis_sign", self.axis_sign, "two signs, each +1 or -1")
        if not abs(self.com_pitch_offset) < 0.5 * math.pi:
            raise ParameterError("com_pitch_offset", self.com_pitch_offset, "(-pi/2, pi/2) rad")
        if len(self.gear) != 2 or not all(math.isfinite(g) and g != 0 for g in self.gear):
            raise ParameterError("gear", self.gear, "two finite non-zero gears")

    @classmethod
    def from_conventions(cls, conventions: object) -> RobotAdapter:
        """Return the adapter of `twip.robot_import.RobotConventions`."""
        return cls(
            wheel_order=tuple(conventions.wheel_order),  # type: ignore[attr-defined]
            axis_sign=tuple(conventions.axis_sign),  # type: ignore[attr-defined]
            com_pitch_offset=float(conventions.com_pitch_offset),  # type: ignore[attr-defined]
        )

    def _raw_pair(self, values: ArrayLike, name: str) -> FloatArray:
        raw = np.asarray(values, dtype=np.float64)
        if raw.shape != (2,):
            raise ShapeError(f"{name} {raw!r}: expected 2 numbers in the robot's raw order")
        return raw[list(self.wheel_order)] * np.asarray(self.axis_sign)

    def state(
        self,
        *,
        body_pitch: float,
        body_pitch_rate: float,
        encoders: ArrayLike,
        encoder_rates: ArrayLike,
        yaw: float = 0.0,
        position: Sequence[float] = (0.0, 0.0),
    ) -> FloatArray:
        """Return twip's full state (9,) from raw readings.

        Args:
            body_pitch: Pitch of the body frame about the axle in [rad], + forward, 0
                when the body frame stands upright as in the model file.
            body_pitch_rate: Its rate in [rad/s].
            encoders: Wheel joint angles in [rad] relative to the body, raw order and sign.
            encoder_rates: Their rates in [rad/s], raw order and sign.
            yaw: Heading ψ of the axle in [rad], + counter-clockwise from above.
            position: Axle midpoint ``[x, y]`` in the world in [m].
        """
        q = self._raw_pair(encoders, "encoders")
        dq = self._raw_pair(encoder_rates, "encoder_rates")
        state = np.zeros(STATE_SIZE)
        state[State.X], state[State.Y] = position
        state[State.PSI] = yaw
        state[State.PHI] = body_pitch + self.com_pitch_offset
        state[State.DPHI] = body_pitch_rate
        state[[State.THETA_R, State.THETA_L]] = body_pitch + q
        state[[State.DTHETA_R, State.DTHETA_L]] = body_pitch_rate + dq
        return state

    def raw(self, state: ArrayLike) -> dict[str, Any]:
        """Return the raw readings of twip's state (9,): the inverse of `state`."""
        s = np.asarray(state, dtype=np.float64)
        body_pitch = float(s[State.PHI]) - self.com_pitch_offset
        rel = s[[State.THETA_R, State.THETA_L]] - body_pitch
        rel_rate = s[[State.DTHETA_R, State.DTHETA_L]] - float(s[State.DPHI])
        encoders, rates = np.zeros(2), np.zeros(2)
        for j in range(2):
            encoders[self.wheel_order[j]] = self.axis_sign[j] * rel[j]
            rates[self.wheel_order[j]] = self.axis_sign[j] * rel_rate[j]
        return {
            "body_pitch": body_pitch,
            "body_pitch_rate": float(s[State.DPHI]),
            "encoders": encoders,
            "encoder_rates": rates,
            "yaw": float(s[State.PSI]),
            "position": (float(s[State.X]), float(s[State.Y])),
        }

    def commands(self, tau: ArrayLike) -> FloatArray:
        """Return raw motor commands (raw order) for twip's torques ``[τ_r, τ_l]`` in [N·m]."""
        torque = np.asarray(tau, dtype=np.float64)
        if torque.shape != (2,):
            raise ShapeError(f"torques {torque!r}: expected [tau_r, tau_l] in N·m")
        out = np.zeros(2)
        for j in range(2):
            raw = self.wheel_order[j]
            out[raw] = -self.axis_sign[j] * torque[j] / self.gear[raw]
        return out

    def torques(self, commands: ArrayLike) -> FloatArray:
        """Return twip's torques ``[τ_r, τ_l]`` of raw commands: the inverse of `commands`."""
        raw = np.asarray(commands, dtype=np.float64)
        return np.array(
            [
                -self.axis_sign[j] * raw[self.wheel_order[j]] * self.gear[self.wheel_order[j]]
                for j in range(2)
            ]
        )


_WARNED: set[tuple[float, float]] = set()


def warn_if_default_controller(
    controller_params: RobotParams | None, plant_params: RobotParams
) -> str | None:
    """Warn once, loudly, when a controller with default parameters runs another robot.

    Returns the message (or None) so that a command line can print it too.
    """
    if controller_params is None:
        return None
    default = RobotParams()
    if controller_params != default:
        return None
    mismatch = abs(plant_params.total_mass - default.total_mass) / default.total_mass
    if mismatch <= MASS_MISMATCH:
        return None
    message = (
        f"THE CONTROLLER USES THE PACKAGE'S DEFAULT ROBOT ({default.total_mass:g} kg, the "
        f"paper's) BUT THE PLANT'S ROBOT WEIGHS {plant_params.total_mass:.4g} kg "
        f"({mismatch:.0%} off the controller's): build the controller with the plant's RobotParams "
        "(twip run --robot robot.toml, or build_controller(name, params))"
    )
    key = (plant_params.total_mass, controller_params.total_mass)
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(message, UserWarning, stacklevel=2)
    return message


__all__ = ["MASS_MISMATCH", "RobotAdapter", "warn_if_default_controller"]
