"""Upkie's own balancer behind twip's controller protocol, to run beside twip in the zoo.

The `upkie` package on the package index (Apache-2.0) ships the balancer its robots
run, `upkie.controllers.MPCBalancer`: a linear MPC of the wheeled inverted pendulum
(ProxQP through qpmpc) that returns a **ground velocity**, which upkie's environments
turn into equal wheel-velocity commands for the wheels' servos (`UpkieGyropod`, no
yaw) and its simulator into torques by the servo law
τ = k_d (ω* − ω) clipped to the joint's effort limit (`PyBulletBackend`,
k_d = `torque_control_kd` = 1 N·m·s/rad, at every simulator substep; the real
robot's servos run it at 40 kHz). [`UpkieBalancer`][twip.zoo_upkie.UpkieBalancer]
is that chain and nothing else, with upkie's own defaults (its `MPCBalancer()` and
`UpkieBaseVelocity` settings: 50 steps of 20 ms, leg length 0.58 m, ground
acceleration ≤ 10 m/s², speed ≤ 3 m/s, the balancer at 200 Hz, the servo law at
1 kHz); only the interface is adapted: it reads
what upkie's spine would give it from twip's [`Observation`][twip.simulation.Observation]
and returns twip's torques.

The adapted interface (twip's conventions: docs/conventions.md):

- ``base_orientation.pitch`` = φ, the pitch of the line from the axle to the CoM,
  + leaning forward (the pendulum angle of upkie's model), and
  ``angular_velocity[1]`` = φ̇. (The body frame's pitch φ − δ, what upkie's IMU
  measures, is 0.023 rad off on upkie with its legs locked straight: its CoM sits
  6 mm behind the axle, and fed that the balancer rolls backwards at 0.18 m/s for
  ever, an offset of the locked posture, not of the balancer);
- ``wheel_odometry`` = R·mean(θ_j − φ_b) and R·mean(θ̇_j − φ̇), φ_b = φ − δ the body's
  pitch (δ = ``com_pitch_offset``): the encoders' wheel angles relative to the body,
  as upkie's spine integrates them, in [m] and [m/s];
- ``floor_contact.contact``: both wheels touch (``Observation.contact``; unknown counts
  as touching);
- the command: each wheel's servo torque k_d (v*/R − (θ̇_j − φ̇)) within ±τ_max rolls
  the wheel forward, so twip's torque on the body is its negative.

Needs the ``peers`` extra (``upkie``, ``qpmpc``, ``proxsuite``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twip.control import FloatArray, StepInfo
from twip.exceptions import ParameterError
from twip.params import RobotParams
from twip.references import ReferenceGenerator
from twip.simulation import Observation

#: upkie's balancer rate (its environments' default 200 Hz) as a period in [s].
UPKIE_CONTROL_PERIOD: float = 0.005
#: Period of the wheel servo law in [s] (a simulator substep of 1 ms; the servo of a
#: wheel in the air is unstable held for a whole 5 ms balancer period).
SERVO_PERIOD: float = 0.001
#: upkie's simulated wheel servo gain k_d in [N·m·s/rad] (``torque_control_kd``).
UPKIE_WHEEL_DAMPING: float = 1.0


class UpkieBalancer:
    """upkie's `MPCBalancer` driving twip's plants (see the module docstring).

    Args:
        params: The robot (its wheel radius R in [m], τ_max in [N·m], δ in [rad]).
        control_period: Period of upkie's balancer in [s] (upkie's 5 ms), a whole
            multiple of ``servo_period``.
        servo_period: Period of [`control`][twip.zoo_upkie.UpkieBalancer.control], the
            servo law, in [s].
        wheel_damping: The servo gain k_d in [N·m·s/rad] (upkie's 1.0).
        **balancer_settings: Keyword arguments of `MPCBalancer` (its defaults
            otherwise).

    Raises:
        ImportError: If ``upkie`` (the ``peers`` extra) is not installed.
        ParameterError: If a period or ``wheel_damping`` is not finite and > 0, or the
            balancer's period not a whole multiple of the servo's.
    """

    name = "upkie-mpc-balancer"
    #: The module it runs (from the ``upkie`` package).
    requires = "upkie.controllers.mpc_balancer"

    def __init__(self, params: RobotParams, *, control_period: float = UPKIE_CONTROL_PERIOD,
                 servo_period: float = SERVO_PERIOD, wheel_damping: float = UPKIE_WHEEL_DAMPING,
                 **balancer_settings: Any) -> None:
        from upkie.controllers.mpc_balancer import MPCBalancer

        for field, value in (("control_period", control_period),
                             ("servo_period", servo_period),
                             ("wheel_damping", wheel_damping)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(field, value, "a finite number > 0")
        ratio = control_period / servo_period
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError("control_period", control_period,
                                 f"a whole multiple of servo_period = {servo_period} s")
        self.params = params
        self.balancer_period = float(control_period)
        self.control_period = float(servo_period)
        self._every = round(ratio)
        self._tick = 0
        self._command = 0.0
        self.wheel_damping = float(wheel_damping)
        self.balancer = MPCBalancer(**balancer_settings)
        self._info = StepInfo(status="solved")

    def reset(self) -> None:
        """Reset upkie's balancer (its commanded velocity and solver)."""
        self.balancer.reset()
        self._tick, self._command = 0, 0.0

    @property
    def info(self) -> StepInfo:
        """Report of the last step (upkie's balancer gives no timings)."""
        return self._info

    def spine_observation(self, observation: Observation) -> dict[str, Any]:
        """Return what upkie's spine would report of ``observation`` (module docstring)."""
        p = self.params
        phi, rate = float(observation.phi), float(observation.state[6])
        body = phi - p.com_pitch_offset
        angles, rates = observation.state[4:6], observation.state[7:9]
        contact = np.asarray(observation.contact, dtype=float)
        grounded = bool(np.all(np.isnan(contact) | (contact > 0.5)))
        return {
            "base_orientation": {"pitch": phi, "angular_velocity": [0.0, rate, 0.0]},
            "wheel_odometry": {
                "position": p.wheel_radius * float(np.mean(angles - body)),
                "velocity": p.wheel_radius * float(np.mean(rates - rate)),
            },
            "floor_contact": {"contact": grounded},
        }

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Return twip's torques ``[τ_r, τ_l]`` in [N·m] on the body (target speed 0)."""
        p = self.params
        if self._tick % self._every == 0:  # upkie's balancer: its ground velocity [m/s]
            self._command = self.balancer.step(0.0, self.spine_observation(observation),
                                               self.balancer_period)
        self._tick += 1
        command = self._command
        motor_speed = observation.state[7:9] - observation.state[6]
        wheel = np.clip(self.wheel_damping * (command / p.wheel_radius - motor_speed),
                        -p.max_torque, p.max_torque)
        return np.asarray(-wheel, dtype=np.float64)
