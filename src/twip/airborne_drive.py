r"""A wheel off the ground is driven to its rolling rate, not with the plan's torque.

The actuation stage between the controller and the plant
([`ClosedLoop`][twip.closed_loop.ClosedLoop]'s ``actuation``), the counterpart of
[`ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing] on the way in. A wheel
in the air transmits no ground force: the motor's torque only spins it (on cookie of
[`twip.zoo`][twip.zoo], 1.7 N·m on a 4.4·10⁻⁴ kg·m² wheel is 38 rad/s per 10 ms tick),
and the spin it stores kicks the robot when the wheel lands (267 N of ground force on
cookie's right wheel at 2.51 s of its station keeping, then the other wheel lifted, and
it fell). [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive] replaces the
torque of a wheel it judges airborne by the torque that brings the wheel to the rate at
which it would roll under the body's motion, in one tick:

$$
\tau_j = \frac{I_w}{h}\,\bigl(\dot\theta_j - \dot\theta_j^*\bigr), \qquad
\dot\theta^*_{r,l} = \frac{v \pm W\dot\psi/2}{R},
$$

clipped to ±τ_max, with I_w a wheel's spin inertia, h the time since the last
observation, v and ψ̇ the plant's reading of the axle midpoint's forward speed and yaw
rate ([`Observation.body_velocity`][twip.simulation.Observation]: the IMU's), θ̇_j the
wheel's absolute rate. Its sign: the torque on the body, the wheel gets −τ_j, so a wheel
spinning forward of its rolling rate gets a τ_j > 0 that slows it.

**Only one wheel at a time.** With both wheels off the ground (a push that lifts the
whole robot: zoo-19 at 300 paper-equivalent newtons) the controller's torques pass: in
the air their reaction on the body is its only pitch control, and the robot lands on
both wheels at once. Driving them to their rolling rates there left zoo-19's body
unchecked; it fell 0.14 s into the push, which it survives with the torques passed.

**When a wheel is airborne.** A contact flag read at the end of a tick is not enough:
MuJoCo's contact opens and closes within a tick while the wheel still carries the load
on average (docs/robots.md, "cookie's hop measured"); the paper's robot on MuJoCo falls
if every such tick's torque is replaced. So a wheel counts as airborne when its flag
([`Observation.contact`][twip.simulation.Observation]) says so at the tick's end **and**
over the last tick its rate changed as a free wheel's would: the ground force the wheel's
own dynamics imply, $R f_j = -(I_w \ddot\theta_j + \tau_j + b(\dot\theta_j -
\dot\phi))$ (the wheel's equation of [`twip.model`][twip.model], rolling resistance
aside, b the motor's viscous friction), carried less than
[`FREE_WHEEL_FRACTION`][twip.airborne_drive.FREE_WHEEL_FRACTION] of the torque applied
to it: $|R f_j| < 0.2\,|\tau_j|$ (a rolling wheel under a steady torque passes
nearly all of it to the ground). The test uses what a real robot has: the encoders, the
torque it applied and the IMU; the contact flag is the plant's, as
[`ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing]'s.

On the zoo's tuning robots this saves cookie's station keeping with the observer's
time constant of [`default_tuning`][twip.tuning.default_tuning] (docs/robots.md, "A wheel
in the air driven to its rolling rate"); every other tuning robot still stands.
[`default_actuation`][twip.airborne_drive.default_actuation] gives it on MuJoCo and
PyBullet ([`run_scenario`][twip.scenarios.run_scenario]: ``twip run`` and the zoo).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError
from twip.model import State
from twip.params import RobotParams
from twip.simulation import Observation

FloatArray = NDArray[np.float64]

#: A wheel whose implied ground force carried less than this fraction of the torque
#: applied to it over the last tick (``|R f| < 0.2 |τ|``), with its contact flag off, is
#: airborne (chosen on the zoo's tuning robots: 0.2 and 0.5 keep all of them standing;
#: docs/robots.md).
FREE_WHEEL_FRACTION: float = 0.2

_RATES = [State.DTHETA_R, State.DTHETA_L]


class AirborneWheelDrive:
    """Drive a wheel that is off the ground to its rolling rate (module docstring).

    Args:
        params: The robot (wheel radius R, track W, wheel inertia I_w, motor friction b,
            torque limit τ_max).
        free_wheel_fraction: ``|R f| / |τ|`` below which a wheel with its contact flag
            off is airborne, in (0, 1).

    Attributes:
        replaced: Ticks x wheels whose torque was replaced.
        ticks: Ticks commanded.
    """

    def __init__(self, params: RobotParams,
                 free_wheel_fraction: float = FREE_WHEEL_FRACTION) -> None:
        fraction = float(free_wheel_fraction)
        if not (math.isfinite(fraction) and 0.0 < fraction < 1.0):
            raise ParameterError("free_wheel_fraction", free_wheel_fraction,
                                 "a fraction of the wheel's torque in (0, 1), e.g. 0.2")
        self.params = params
        self.free_wheel_fraction = fraction
        self.reset(None)

    def reset(self, observation: Observation | None) -> None:
        """Forget the last observation and the counts; start from ``observation``."""
        self._last = observation
        self.replaced = 0
        self.ticks = 0

    def airborne(self, previous: Observation, observation: Observation) -> NDArray[np.bool_]:
        """Return ``[right, left]``: whether each wheel was off the ground over the last tick.

        Args:
            previous: The observation at the tick's start.
            observation: The one at its end (its ``applied_torque`` acted in between).
        """
        contact = observation.contact
        torque = observation.applied_torque
        h = observation.time - previous.time
        off = np.zeros(2, dtype=bool)
        if contact is None or torque is None or not h > 0.0:
            return off
        p = self.params
        rates = observation.state[_RATES]
        acceleration = (rates - previous.state[_RATES]) / h
        torque = np.asarray(torque, dtype=float)
        relative = rates - observation.state[State.DPHI]
        ground_torque = np.abs(p.wheel_inertia * acceleration + torque
                               + p.motor_viscous_friction * relative)  # |R f_j|
        flags = np.asarray(contact, dtype=float)
        return (flags < 0.5) & (ground_torque < self.free_wheel_fraction * np.abs(torque))

    def command(self, tau: FloatArray, observation: Observation) -> FloatArray:
        """Return the torques ``[τ_r, τ_l]`` in [N·m] on the body to apply from ``observation``.

        ``tau`` (the controller's) passes through unless exactly one wheel was airborne over
        the last tick and the plant reports the body's motion; that wheel's torque is then
        the one that brings it to its rolling rate (module docstring).
        """
        previous, self._last = self._last, observation
        self.ticks += 1
        contact = observation.contact
        if previous is None or contact is None or (contact[0] >= 0.5 and contact[1] >= 0.5):
            return tau  # most ticks: both wheels down
        off = self.airborne(previous, observation)
        body = observation.body_velocity
        if not off.any() or off.all() or body is None or not np.all(np.isfinite(body)):
            return tau  # both wheels up: the torques' reaction is the body's only control
        p = self.params
        speed, yaw_rate = float(body[0]), float(body[1])
        half = 0.5 * p.wheel_distance * yaw_rate
        rolling = np.array([(speed + half) / p.wheel_radius, (speed - half) / p.wheel_radius])
        h = observation.time - previous.time
        drive = p.wheel_inertia / h * (observation.state[_RATES] - rolling)
        out = np.array(tau, dtype=float)
        out[off] = np.clip(drive[off], -p.max_torque, p.max_torque)
        self.replaced += int(off.sum())
        return out

    def summary(self) -> dict[str, Any]:
        """Return the counts for a run's ``summary.json``."""
        return {"ticks": self.ticks, "replaced": self.replaced,
                "free_wheel_fraction": self.free_wheel_fraction}


def default_actuation(plant_name: str, params: RobotParams) -> AirborneWheelDrive | None:
    """Return the default actuation stage of a plant: the airborne drive on MuJoCo and PyBullet.

    None elsewhere (the built-in plant's wheels do not leave the ground; the torque passes).
    """
    if plant_name not in ("mujoco", "pybullet"):
        return None
    return AirborneWheelDrive(params)


__all__ = ["FREE_WHEEL_FRACTION", "AirborneWheelDrive", "default_actuation"]
