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
by those of the last grounded estimate of the body's speed and yaw rate (in the air no floor
force acts on the robot, so its horizontal momentum, and with it that estimate, is
what the robot keeps), and the wheel angles by their integral, so that the
odometry continues smoothly on touch-down. Pitch and pitch rate (the IMU's) are
always passed through.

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

from twip.model import State
from twip.params import RobotParams
from twip.simulation import Observation

_WHEELS = slice(State.THETA_R, State.THETA_L + 1)  # [θ_r, θ_l], adjacent in the state
_RATES = slice(State.DTHETA_R, State.DTHETA_L + 1)  # [θ̇_r, θ̇_l]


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
    """Hold the last grounded body speed while a wheel is off the ground.

    Args:
        params: Robot parameters (wheel radius R and track W convert speed and yaw rate
            to wheel rates).
        min_normal_force: Normal force in [N] at or below which a wheel counts as
            airborne when the observation does not say (its contact is NaN).

    Attributes:
        events: Number of lift-offs (ticks at which a wheel left the ground).
        airborne_ticks: Ticks with at least one wheel off the ground.
        longest_airborne: Longest time in [s] with a wheel off the ground.
    """

    def __init__(self, params: RobotParams, min_normal_force: float = 0.0) -> None:
        self.params = params
        self.min_normal_force = float(min_normal_force)
        self.reset(None)

    def reset(self, observation: Observation | None) -> None:
        """Forget the counts; start grounded at ``observation``."""
        self.events = 0
        self.airborne_ticks = 0
        self.longest_airborne = 0.0
        self._airborne_since: float | None = None
        self._last_time: float | None = None
        self._offset = np.zeros(2)  # added to the measured wheel angles after touch-downs
        self._held_rates = np.zeros(2)  # absolute wheel rates of the last grounded tick
        self._angles = np.zeros(2)  # the wheel angles the controller saw last
        if observation is not None:
            self._held_rates = observation.state[_RATES].copy()
            self._angles = observation.state[_WHEELS].copy()
            self._last_time = observation.time

    def grounded(self, observation: Observation) -> bool:
        """Return whether both wheels touch the ground in ``observation``."""
        contact = getattr(observation, "contact", None)
        if isinstance(contact, np.ndarray) and contact.shape == (2,):  # the plants' (2,) flags
            right, left = float(contact[0]), float(contact[1])
            if math.isfinite(right) and math.isfinite(left):
                return right > 0.5 and left > 0.5
        contact = np.asarray(np.full(2, np.nan) if contact is None else contact, float)
        if np.all(np.isfinite(contact)):
            return bool(np.all(contact > 0.5))
        ground = observation.ground
        if ground is None:
            return True
        return bool(np.all(np.asarray(ground.normal) > self.min_normal_force))

    def measure(self, observation: Observation) -> Observation:
        """Return the observation, with held wheel rates while a wheel is airborne."""
        state = observation.state
        t = observation.time
        dt = 0.0 if self._last_time is None else max(0.0, t - self._last_time)
        self._last_time = t
        if self.grounded(observation):
            if self._airborne_since is not None:  # touch-down: keep the odometry continuous
                self._offset = self._angles + dt * self._held_rates - state[_WHEELS]
                self._airborne_since = None
            # rolling: the absolute wheel rates give the body's speed and yaw rate
            self._held_rates = state[_RATES].copy()
            self._angles = state[_WHEELS] + self._offset
            if self._offset[0] == 0.0 and self._offset[1] == 0.0:
                return observation
            seen = state.copy()
            seen[_WHEELS] = self._angles
            return _with_state(observation, seen)
        if self._airborne_since is None:
            self.events += 1
            self._airborne_since = t
        self.airborne_ticks += 1
        self.longest_airborne = max(self.longest_airborne, t - self._airborne_since)
        self._angles = self._angles + dt * self._held_rates
        seen = state.copy()
        seen[_RATES] = self._held_rates
        seen[_WHEELS] = self._angles
        return _with_state(observation, seen)

    def summary(self) -> dict[str, float | int]:
        """Return the lift-off counts for ``summary.json``."""
        return {
            "events": int(self.events),
            "airborne_ticks": int(self.airborne_ticks),
            "longest_airborne_s": float(self.longest_airborne),
        }


def default_sensing(plant_name: str, params: RobotParams) -> ContactAwareSensing | None:
    """Return the default sensing of a plant: contact-aware on MuJoCo and PyBullet, else None."""
    return ContactAwareSensing(params) if plant_name in ("mujoco", "pybullet") else None


__all__ = ["ContactAwareSensing", "default_sensing"]
