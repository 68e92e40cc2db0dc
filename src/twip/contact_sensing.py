r"""Sensing that stops trusting the wheels while they are off the ground.

The controller reads the body's speed from the wheel rates,
$v = R(\dot\theta_r + \dot\theta_l)/2$, which holds only while the wheels roll on
the floor. When a hard brake or a push lifts the wheels, they spin freely under the
motor torque, the "speed" read from them is fiction, and the controller answers it
with more torque: the robot hops back and forth.
[`ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing] (a
[`twip.closed_loop.Sensing`][twip.closed_loop.Sensing]) passes the observation through while both
wheels
touch the ground, and while a wheel is airborne it replaces the (absolute) wheel rates
by those of the body's speed, and the wheel angles by their integral, so that the
odometry continues smoothly on touch-down. Pitch and pitch rate (the IMU's) are
always passed through.

The speed in the air is either the last grounded one (``airborne_speed="held"``, the
default, and ``twip run``'s: in the air no floor force acts on the robot, so its
horizontal momentum is what it keeps) or the plant's own reading of the axle midpoint's
speed, where it reports one ([`Observation.body_velocity`][twip.simulation.Observation]
``[0]``: MuJoCo, PyBullet; ``airborne_speed="body"``, the robustness study's true-state
rows). The held speed is right for a real flight and wrong for a wheel whose contact
opens and closes within a tick: a contact flag read at the end of the tick says
"airborne" on ticks whose substeps mostly carried the load, the floor keeps braking the
robot, and the held speed goes stale. On MuJoCo's nominal study trials 400 and 401 (the
paper's robot, true state) the flags chatter through the first push's catch; the held
speed stayed at −0.12 m/s while the robot ran at −2.4 m/s, then jumped, and (19) asked
for a 1.06 rad lean: both fell. With the body's speed they stand, and so does PyBullet's
delay-row trial 400 (which falls without contact-aware sensing). ``twip run`` keeps the
held speed: on the zoo of [`twip.zoo`][twip.zoo] the body's speed raises the plain
design's push envelopes more than the default design's, and lowers the latter's on the
paper's robot (172 → 158 N) and zoo-08 (188 → 172 N), below 0.9 of the plain one's
(docs/robustness.md, "Contact-aware sensing in the true-state rows").

The yaw rate is the gyroscope's where the plant reports the body's motion
([`Observation.body_velocity`][twip.simulation.Observation]: MuJoCo, PyBullet), the same
IMU that gives the pitch rate: the wheel rates the controller sees keep their mean (the
odometry's speed) and their difference becomes $W\dot\psi/R$, so that the
controller's $R(\dot\theta_r - \dot\theta_l)/W$ is the body's yaw rate. The wheels'
difference is the yaw rate only while both roll: when a braking push saturates the
friction, one wheel slips more than the other and the difference reads a yaw rate the
body does not have (4.3 rad/s against the body's −0.3 rad/s on zoo-14 of
[`twip.zoo`][twip.zoo], and held at that value while a wheel then lifts); the yaw loop
answers it with a torque difference (20.6 against 4.8 N·m) that lifts a wheel and spins
the robot over. With the gyroscope's rate the zoo's zoo-03, zoo-14 and zoo-21 stand
(docs/robots.md). ``gyro_yaw_rate=False`` gives the wheels' difference as before.

Contact comes from [`Observation.contact`][twip.simulation.Observation] (1 touching, 0 airborne);
where it is
unknown (NaN) a wheel counts as touching while its normal force is above
``min_normal_force``. Each lift-off is counted
([`ContactAwareSensing.summary`][twip.contact_sensing.ContactAwareSensing.summary], in
``summary.json`` as ``contact``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ConfigError
from twip.model import State
from twip.params import RobotParams
from twip.sensors import wheel_rates
from twip.simulation import Observation, wheel_contact

#: The choices of ``ContactAwareSensing(airborne_speed=)``.
AIRBORNE_SPEEDS: tuple[str, ...] = ("held", "body")
_WHEELS = slice(State.THETA_R, State.THETA_L + 1)  # [θ_r, θ_l], adjacent in the state
_RATES = slice(State.DTHETA_R, State.DTHETA_L + 1)  # [θ̇_r, θ̇_l]
FloatArray = NDArray[np.float64]


def _check_airborne_speed(airborne_speed: object) -> None:
    """Refuse an ``airborne_speed`` that is not one of `AIRBORNE_SPEEDS` (`ConfigError`)."""
    if airborne_speed not in AIRBORNE_SPEEDS:
        raise ConfigError(f"airborne_speed must be one of {', '.join(AIRBORNE_SPEEDS)}, "
                          f"got {airborne_speed!r}")


def _with_state(observation: Observation, state: np.ndarray) -> Observation:
    """Return ``observation`` with ``state`` (9,) in place of its state.

    As ``dataclasses.replace``, whose per-field pass costs about three times the
    constructor's on every tick after the first touch-down; it stays the way for a
    subclass (whose fields the constructor below would not know).
    """
    if type(observation) is not Observation:
        return dataclasses.replace(observation, state=state)
    return Observation(time=observation.time, state=state, ground=observation.ground,
                       slip=observation.slip, applied_torque=observation.applied_torque,
                       contact=observation.contact, body_velocity=observation.body_velocity)


class ContactAwareSensing:
    """Do not trust the wheel rates while a wheel is off the ground: hold or take the body's speed.

    Args:
        params: Robot parameters (wheel radius R and track W convert speed and yaw rate
            to wheel rates).
        min_normal_force: Normal force in [N] at or below which a wheel counts as
            airborne when the observation does not say (its contact is NaN).
        gyro_yaw_rate: Give the controller the gyroscope's yaw rate (the plant's
            ``body_velocity[1]``, where it reports one) in the wheel rates' difference.
        airborne_speed: The speed behind the wheel rates while a wheel is airborne:
            ``"held"`` (the last grounded speed) or ``"body"`` (the plant's
            ``body_velocity[0]`` in [m/s] where it reports a finite one, else the held
            speed).

    Attributes:
        events: Number of lift-offs (ticks at which a wheel left the ground).
        airborne_ticks: Ticks with at least one wheel off the ground.
        longest_airborne: Longest time in [s] with a wheel off the ground.
    """

    def __init__(self, params: RobotParams, min_normal_force: float = 0.0,
                 gyro_yaw_rate: bool = True, airborne_speed: str = "held") -> None:
        _check_airborne_speed(airborne_speed)
        self.params = params
        self.min_normal_force = float(min_normal_force)
        self.gyro_yaw_rate = bool(gyro_yaw_rate)
        self.airborne_speed = airborne_speed
        self.reset(None)

    def reset(self, observation: Observation | None) -> None:
        """Forget the counts; start grounded at ``observation``."""
        self.events = 0
        self.airborne_ticks = 0
        self.longest_airborne = 0.0
        self._airborne_since: float | None = None
        self._last_time: float | None = None
        self._offset = np.zeros(2)  # added to the measured wheel angles after touch-downs
        # absolute wheel rates of the last grounded tick ("held"), or of the last airborne
        # tick's body speed ("body")
        self._held_rates = np.zeros(2)
        self._angles = np.zeros(2)  # the wheel angles the controller saw last
        if observation is not None:
            self._held_rates = observation.state[_RATES].copy()
            self._angles = observation.state[_WHEELS].copy()
            self._last_time = observation.time

    def grounded(self, observation: Observation) -> bool:
        """Return whether both wheels touch the ground in ``observation``."""
        touching = wheel_contact(observation)  # the plants' (2,) flags
        if touching is not None:
            return touching[0] and touching[1]
        contact = getattr(observation, "contact", None)
        contact = np.asarray(np.full(2, np.nan) if contact is None else contact, float)
        if np.all(np.isfinite(contact)):
            return bool(np.all(contact > 0.5))
        ground = observation.ground
        if ground is None:
            return True
        return bool(np.all(np.asarray(ground.normal) > self.min_normal_force))

    def _gyro_state(self, observation: Observation,
                    rates: FloatArray | None = None) -> FloatArray | None:
        """A copy of the state whose wheel rates' difference is the gyroscope's yaw rate.

        The rates' mean is that of ``rates`` (default: the state's). None when the plant
        reports no body motion or ``gyro_yaw_rate`` is off.
        """
        body = observation.body_velocity
        if body is None or not self.gyro_yaw_rate:
            return None
        state = observation.state.copy()
        pair = state[_RATES] if rates is None else rates  # [θ̇_r, θ̇_l] in [rad/s]
        mean = 0.5 * (float(pair[0]) + float(pair[1]))
        state[State.DTHETA_R], state[State.DTHETA_L] = wheel_rates(
            mean, float(body[1]), self.params.wheel_radius, self.params.wheel_distance)
        return state

    def _airborne_rates(self, observation: Observation) -> FloatArray:
        """The wheel rates [θ̇_r, θ̇_l] in [rad/s] behind the controller's view in the air.

        Their difference is the held one (the gyroscope's yaw rate replaces it where the
        plant reports one); their mean is the plant's body speed over R where
        ``airborne_speed`` is ``"body"`` and the plant reports a finite one, else held.
        """
        body = observation.body_velocity
        held = self._held_rates
        if self.airborne_speed != "body" or body is None or not math.isfinite(float(body[0])):
            return held
        mean = float(body[0]) / self.params.wheel_radius
        return held - 0.5 * (float(held[0]) + float(held[1])) + mean

    def measure(self, observation: Observation) -> Observation:
        """Return the observation; while a wheel is airborne, rates of the held or body speed.

        The yaw rate in the wheel rates is the gyroscope's where the plant reports it
        (see the module).
        """
        gyro = self._gyro_state(observation)
        state = observation.state if gyro is None else gyro
        t = observation.time
        dt = 0.0 if self._last_time is None else max(0.0, t - self._last_time)
        self._last_time = t
        if self.grounded(observation):
            if self._airborne_since is not None:  # touch-down: keep the odometry continuous
                self._offset = self._angles + dt * self._held_rates - state[_WHEELS]
                self._airborne_since = None
            # rolling: the absolute wheel rates give the body's speed (and, without
            # the gyroscope, its yaw rate)
            self._held_rates = state[_RATES].copy()
            self._angles = state[_WHEELS] + self._offset
            if self._offset[0] == 0.0 and self._offset[1] == 0.0:
                return observation if gyro is None else _with_state(observation, gyro)
            seen = state.copy() if gyro is None else gyro
            seen[_WHEELS] = self._angles
            return _with_state(observation, seen)
        if self._airborne_since is None:
            self.events += 1
            self._airborne_since = t
        self.airborne_ticks += 1
        self.longest_airborne = max(self.longest_airborne, t - self._airborne_since)
        self._held_rates = self._airborne_rates(observation)
        self._angles = self._angles + dt * self._held_rates
        # in the air the gyroscope still measures the body's yaw; the speed is held or the
        # body's (airborne_speed)
        airborne = self._gyro_state(observation, self._held_rates)
        if airborne is None:
            airborne = state.copy()
            airborne[_RATES] = self._held_rates
        airborne[_WHEELS] = self._angles
        return _with_state(observation, airborne)

    def summary(self) -> dict[str, float | int]:
        """Return the lift-off counts for ``summary.json``."""
        return {
            "events": int(self.events),
            "airborne_ticks": int(self.airborne_ticks),
            "longest_airborne_s": float(self.longest_airborne),
        }


def default_sensing(plant_name: str, params: RobotParams,
                    airborne_speed: str = "held") -> ContactAwareSensing | None:
    """Return the default sensing of a plant: contact-aware on MuJoCo and PyBullet, else None.

    ``airborne_speed`` as [`ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing]'s.

    Raises:
        ConfigError: If ``airborne_speed`` is not one of `AIRBORNE_SPEEDS` (on every plant).
    """
    _check_airborne_speed(airborne_speed)
    if plant_name not in ("mujoco", "pybullet"):
        return None
    return ContactAwareSensing(params, airborne_speed=airborne_speed)


__all__ = ["AIRBORNE_SPEEDS", "ContactAwareSensing", "default_sensing"]
