r"""A wheel off the ground is kept near its rolling rate, not spun up by the plan's torque.

The actuation stage between the controller and the plant
([`ClosedLoop`][twip.closed_loop.ClosedLoop]'s ``actuation``), the counterpart of
[`ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing] on the way in. A wheel
in the air transmits no ground force: the motor's torque only spins it (on cookie of
[`twip.zoo`][twip.zoo], 1.7 N·m on a 4.4·10⁻⁴ kg·m² wheel is 38 rad/s per 10 ms tick),
and the spin it stores kicks the robot when the wheel lands (267 N of ground force on
cookie's right wheel at 2.51 s of its station keeping, then the other wheel lifted, and
it fell). [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive] bounds the
torque of a wheel it judges airborne to those that leave the wheel, one tick later,
within a rim speed δ of the rate at which it would roll under the body's motion:

$$
\tau_j^* = \frac{I_w}{h}\,\bigl(\dot\theta_j - \dot\theta_j^*\bigr)
          - b\,(\dot\theta_j - \dot\phi), \qquad
\dot\theta^*_{r,l} = \frac{v \pm W\dot\psi/2}{R}, \qquad
\tau_j \in \Bigl[\tau_j^* - \frac{I_w \delta}{h R},\; \tau_j^* + \frac{I_w \delta}{h R}\Bigr],
$$

the controller's torque clipped to that band and to ±τ_max. τ*_j is the torque that
lands the free wheel (the wheel's equation of [`twip.model`][twip.model] with no ground
force: I_w Δθ̇ = −(τ + b(θ̇ − φ̇)) h) on its rolling rate; I_w is a wheel's spin inertia,
b the motor's viscous friction, h the time since the last observation, v and ψ̇ the
plant's reading of the axle midpoint's forward speed and yaw rate
([`Observation.body_velocity`][twip.simulation.Observation]: the plant's truth, as its
contact flag is; a robot would use its estimator's), θ̇_j the wheel's absolute rate.
Its sign: the torque on the body, the wheel gets −τ_j, so a wheel spinning forward of
its rolling rate gets τ_j > 0, which slows it. δ =
[`LANDING_SLIP`][twip.airborne_drive.LANDING_SLIP] · √(gL) (``landing_slip``): within it
the controller's torque passes and its reaction still acts on the body; δ = 0 holds the
wheel at its rolling rate.

**When a wheel is airborne.** A contact flag read at the end of a tick is not enough:
MuJoCo's contact opens and closes within a tick while the wheel still carries the load
on average (docs/robots.md, "cookie's hop measured"); the paper's robot on MuJoCo falls
if every such tick's torque is replaced. So a wheel becomes airborne when its flag
([`Observation.contact`][twip.simulation.Observation]) is off at the tick's end **and**
over the last tick its rate changed as a free wheel's would: the ground force the
wheel's own equation implies, $R f_j = -(I_w \ddot\theta_j + \tau_j + b(\dot\theta_j -
\dot\phi))$ (rolling resistance aside), carried less than
[`FREE_WHEEL_FRACTION`][twip.airborne_drive.FREE_WHEEL_FRACTION] of the torque applied
to it, $|R f_j| < 0.2\,|\tau_j|$ (a rolling wheel under a steady torque passes nearly
all of it to the ground). It stays airborne while its flag stays off: held near its
rolling rate its torque is small, and the test can no longer tell it from a rolling one.

**Only one wheel at a time.** With both flags off (a push that lifts the whole robot:
zoo-19 at 300 paper-equivalent newtons) the controller's torques pass: in the air their
reaction on the body is its only pitch control, and the robot lands on both wheels at
once. Holding them at their rolling rates there left zoo-19's body unchecked; it fell
0.14 s into the push, which it survives with the torques passed.

**Opt-in, not a default.** Give it to a run: ``run_scenario(scenario,
actuation=AirborneWheelDrive(params))`` or ``ClosedLoop(..., actuation=...)``. On the zoo
of [`twip.zoo`][twip.zoo] (docs/robots.md, "A wheel in the air kept near its rolling
rate"):

- it saves cookie's station keeping, with the observer's τ_d at 0.5 s (a ``[tuning]``
  override; the derived 0.417 s falls), narrowly: a push 5 % lighter or a τ_d 5 %
  shorter fells it again;
- as a default it kept every robot of the issue's zoo standing (29 of 29), but on a fresh
  family (seed 1, 24 robots nobody had run) it fell three that stand without it (20 of
  24 against 23 of 24). On them one wheel stays up for 0.3–0.4 s while the body pitches:
  the wheel's torque is then the body's pitch control, and holding the wheel near its
  rolling rate takes it away. A wider band (δ = 1.0 √(gL)) keeps those three up but no
  longer saves cookie.

With an actuation delay the one-tick law oscillates (a delay of one tick) or diverges
(two): use it only where the torque acts over the tick it was computed for.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError
from twip.model import State
from twip.params import RobotParams
from twip.sensors import wheel_rates
from twip.simulation import Observation

FloatArray = NDArray[np.float64]

#: A wheel whose implied ground force carried less than this fraction of the torque
#: applied to it over the last tick (``|R f| < 0.2 |τ|``), with its contact flag off, is
#: airborne (chosen on the zoo's tuning robots: 0.2 and 0.5 keep all of them standing;
#: docs/robots.md).
FREE_WHEEL_FRACTION: float = 0.2

#: The rim speed, in units of the robot's √(gL), by which an airborne wheel may leave its
#: rolling rate under the controller's torque (``landing_slip`` of
#: [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive]; cookie of the zoo: 0.037 m/s).
#: Chosen on the tuning set, where the verdicts are not monotone in it (docs/robots.md).
LANDING_SLIP: float = 0.02

_RATES = [State.DTHETA_R, State.DTHETA_L]


class AirborneWheelDrive:
    """Keep a wheel that is off the ground near its rolling rate (module docstring).

    Args:
        params: The robot (wheel radius R, track W, wheel inertia I_w, motor friction b,
            torque limit τ_max, axle-to-CoM L).
        free_wheel_fraction: ``|R f| / |τ|`` below which a wheel with its contact flag
            off becomes airborne, in (0, 1).
        landing_slip: δ, the rim speed in [m/s] by which an airborne wheel may leave its
            rolling rate (None: [`LANDING_SLIP`][twip.airborne_drive.LANDING_SLIP] · √(gL)).

    Attributes:
        replaced: Wheel-ticks held (a wheel judged airborne, its torque bounded).
        ticks: Ticks commanded.
    """

    def __init__(self, params: RobotParams,
                 free_wheel_fraction: float = FREE_WHEEL_FRACTION,
                 landing_slip: float | None = None) -> None:
        fraction = float(free_wheel_fraction)
        if not (math.isfinite(fraction) and 0.0 < fraction < 1.0):
            raise ParameterError("free_wheel_fraction", free_wheel_fraction,
                                 "a fraction of the wheel's torque in (0, 1), e.g. 0.2")
        slip = (LANDING_SLIP * math.sqrt(params.gravity * params.axle_to_com)
                if landing_slip is None else float(landing_slip))
        if not (math.isfinite(slip) and slip >= 0.0):
            raise ParameterError("landing_slip", landing_slip,
                                 "a rim speed in m/s >= 0 (0: the wheel held at its rolling rate)")
        self.params = params
        self.free_wheel_fraction = fraction
        self.landing_slip = slip
        self.reset(None)

    def reset(self, observation: Observation | None) -> None:
        """Forget the last observation and the counts; start from ``observation``."""
        self._last = observation
        self._held = np.zeros(2, dtype=bool)  # judged airborne, its flag still off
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

        ``tau`` (the controller's) passes through unless one wheel is airborne while the
        other's flag is on and the plant reports the body's motion; that wheel's torque is
        then clipped to the band around the one that lands it on its rolling rate
        (module docstring).
        """
        previous, self._last = self._last, observation
        self.ticks += 1
        contact = observation.contact
        if previous is None or contact is None or (contact[0] >= 0.5 and contact[1] >= 0.5):
            self._held[:] = False
            return tau  # most ticks: both wheels down
        down = np.asarray(contact, dtype=float) >= 0.5
        # once judged airborne a wheel stays so while its flag is off: driven to its rolling
        # rate its torque is near 0, and the free-wheel test cannot tell it from a rolling one
        off = (self.airborne(previous, observation) | self._held) & ~down
        self._held = off
        body = observation.body_velocity
        if not down.any() or not off.any() or body is None or not np.all(np.isfinite(body)):
            return tau  # both wheels up: the torques' reaction is the body's only control
        p = self.params
        rolling = np.array(wheel_rates(float(body[0]) / p.wheel_radius, float(body[1]),
                                       p.wheel_radius, p.wheel_distance))
        h = observation.time - previous.time
        rates = observation.state[_RATES]
        # the free wheel's equation over h: I_w Δθ̇ = -(τ + b(θ̇ - φ̇)) h, Δθ̇ = θ̇* - θ̇
        drive = (p.wheel_inertia / h * (rates - rolling)
                 - p.motor_viscous_friction * (rates - observation.state[State.DPHI]))
        out = np.array(tau, dtype=float)
        band = p.wheel_inertia / h * self.landing_slip / p.wheel_radius  # torque per δ
        out[off] = np.clip(np.clip(out[off], drive[off] - band, drive[off] + band),
                           -p.max_torque, p.max_torque)
        self.replaced += int(off.sum())
        return out

    def summary(self) -> dict[str, Any]:
        """Return the counts for a run's ``summary.json`` (``replaced``: wheel-ticks held)."""
        return {"ticks": self.ticks, "replaced": self.replaced,
                "free_wheel_fraction": self.free_wheel_fraction,
                "landing_slip": self.landing_slip}


__all__ = ["FREE_WHEEL_FRACTION", "LANDING_SLIP", "AirborneWheelDrive"]
