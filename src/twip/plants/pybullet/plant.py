r"""The PyBullet plant: `PybulletPlant`, its stepping loop and its observation.

A second engine the project did not write, behind the [`Plant`][twip.simulation.Plant]
protocol, on the multibody of [`build_robot`][twip.plants.pybullet.model.build_robot]. As on the
MuJoCo plant, nothing assumes rolling without slipping: the wheels touch the floor
through Bullet's frictional contacts.

* **Integration**: Bullet's semi-implicit Euler with its rigid-contact solver at a
  fixed 0.5 ms by default. Torques are held constant over a step (zero-order hold);
  every push start and end falls on a substep boundary: each interval between two
  such times is cut into equal substeps no longer than ``timestep``.
* **Per substep** the plant sets the joint torques $-\tau_j - b(\dot\theta_j -
  \dot\phi)$ (the motor on the body, its viscous friction on the hinge speed), the
  pushes (``applyExternalForce`` in the world frame at the world point) and the
  rolling-resistance couples of the built-in model,
  `twip.model.rolling_forces`, on the wheels about the axle (reacted by the
  ground, as on the MuJoCo plant; only on a wheel that touched the floor at the start
  of the interval). Bullet clears external forces after every step.

Observation, in the conventions of the MuJoCo plant and docs/conventions.md: the body
orientation is $R_z(\psi) R_x(\rho) R_y(\phi)$; pitch φ positive leans forward,
yaw ψ positive counter-clockwise seen from above, both unwrapped; θ_j = φ + hinge
angle (``[right, left]``, positive rolling forward); x, y the axle midpoint; the
ground forces are the floor's contact forces on the wheels in the heading frame
(forward, left, up); the slip is the speed of the wheel's material point at its
contact; the body velocity is the axle midpoint's speed along the heading and the
yaw rate.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pybullet
from numpy.typing import ArrayLike, NDArray

from twip.disturbances import Push, breakpoints, push_rows
from twip.exceptions import ParameterError
from twip.model import STATE_SIZE, GroundForces, State, TWIPModel, rolling_forces
from twip.params import RobotParams
from twip.plants.pybullet.model import (
    BASE_LINK,
    DEFAULT_SOLVER_ITERATIONS,
    DEFAULT_TIMESTEP,
    WHEEL_LINKS,
    RobotHandles,
    build_robot,
)
from twip.simulation import IntegrationError, Observation, check_state
from twip.validation import plant_step_inputs

FloatArray = NDArray[np.float64]
_UP: FloatArray = np.array([0.0, 0.0, 1.0])


def _wrap(angle: float) -> float:
    """Return ``angle`` in [rad] wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _rotation(quaternion: Sequence[float]) -> FloatArray:
    """Return the rotation matrix (3, 3) of a PyBullet quaternion ``(x, y, z, w)``."""
    return np.array(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)


def _yaw_pitch_quaternion(psi: float, phi: float) -> list[float]:
    """Return the PyBullet quaternion ``(x, y, z, w)`` of R_z(ψ) R_y(φ), angles in [rad]."""
    cy, sy = math.cos(psi / 2.0), math.sin(psi / 2.0)
    cp, sp = math.cos(phi / 2.0), math.sin(phi / 2.0)
    # (cy + sy k)(cp + sp j) = cy cp + cy sp j + sy cp k + sy sp (k j = -i)
    return [-sy * sp, cy * sp, sy * cp, cy * cp]


def check_engine_settings(timestep: float, solver_iterations: int) -> None:
    """Refuse a substep that is not a number > 0 s or an iteration count that is not >= 1.

    Raises:
        ParameterError: Naming the setting, the value got and what is expected.
    """
    if isinstance(timestep, bool) or not (
        isinstance(timestep, (int, float)) and math.isfinite(timestep) and timestep > 0
    ):
        raise ParameterError("timestep", timestep, "a substep > 0 s (0.001 s recommended)")
    if (isinstance(solver_iterations, bool) or not isinstance(solver_iterations, int)
            or solver_iterations < 1):
        raise ParameterError("solver_iterations", solver_iterations, "an integer >= 1")


class PybulletPlant:
    """The robot simulated by PyBullet, behind the [`Plant`][twip.simulation.Plant] protocol.

    Each plant owns one DIRECT physics client, disconnected by `close` (or when the
    plant is garbage collected).

    Args:
        params: Robot parameters (the defaults if None).
        timestep: Largest integration substep in [s] (0.5 ms by default).
        solver_iterations: Iterations of Bullet's constraint solver per substep.
        saturate: Clip torques to ``±params.max_torque`` as a real motor would.
        incline: Slope of the floor in [rad] (0: flat), rising along +x; gravity is
            tilted and the observation is in the floor's frame.

    Attributes:
        params: Robot parameters.
        client: The PyBullet physics client id.
        robot: The robot's multibody id.
        floor: The floor's multibody id.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        timestep: float = DEFAULT_TIMESTEP,
        solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
        saturate: bool = True,
        incline: float = 0.0,
    ) -> None:
        self.params = params if params is not None else RobotParams()
        check_engine_settings(timestep, solver_iterations)
        # validates the incline; its constants give the rolling resistance
        self._model = TWIPModel(self.params, incline=incline)
        self.incline = self._model.incline
        self.timestep = float(timestep)
        self.solver_iterations = solver_iterations
        self.saturate = saturate
        self.client = -1
        handles = build_robot(self.params, timestep=self.timestep,
                              solver_iterations=solver_iterations, incline=self.incline)
        self._attach(handles, WHEEL_LINKS)
        self.reset(np.zeros(STATE_SIZE))

    def _attach(self, handles: RobotHandles, wheel_links: Sequence[int]) -> None:
        """Take the client, robot and floor of ``handles``; ``wheel_links`` ``[right, left]``."""
        self.client, self.robot, self.floor = handles.client, handles.robot, handles.floor
        self._kw = {"physicsClientId": self.client}
        self._wheel_links = [int(link) for link in wheel_links]
        #: Joint torque per unit τ_j of wheel j: −1, the joint's positive torque on the wheel.
        self._joint_gears = [-1.0, -1.0]
        self._rolling_active = (self.params.rolling_resistance_viscous > 0.0
                                or self.params.rolling_resistance_coefficient > 0.0)
        self._time = 0.0
        self._phi = 0.0
        self._psi = 0.0
        self._applied = np.zeros(2)
        self._stepped = False

    # --- lifetime --------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the physics client (the plant cannot step afterwards)."""
        if getattr(self, "client", -1) >= 0:
            try:
                pybullet.disconnect(physicsClientId=self.client)
            except Exception:
                pass
            self.client = -1

    def __del__(self) -> None:
        self.close()

    # --- protocol -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Current plant time in [s]."""
        return self._time

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Put the plant in ``state`` (9,) at ``time`` in [s] and observe it.

        The wheels roll without slipping in the state set (the axle moves at
        v = R(θ̇_r + θ̇_l)/2, turning at ψ̇ = R(θ̇_r − θ̇_l)/W), their centres at
        height R (Bullet's contact is rigid). Until the first `step` the ground
        forces are unknown (None): Bullet solves them only when it steps.

        Raises:
            ShapeError: If ``state`` is not a finite (9,) array.
        """
        state = check_state(state)
        p = self.params
        R, W, L = p.wheel_radius, p.wheel_distance, p.axle_to_com
        psi, phi = float(state[State.PSI]), float(state[State.PHI])
        dphi = float(state[State.DPHI])
        dtheta = state[[State.DTHETA_R, State.DTHETA_L]]
        theta = state[[State.THETA_R, State.THETA_L]]
        v = 0.5 * R * float(dtheta[0] + dtheta[1])
        yaw_rate = R / W * float(dtheta[0] - dtheta[1])
        quaternion = _yaw_pitch_quaternion(psi, phi)
        arm = _rotation(quaternion) @ np.array([0.0, 0.0, L])  # axle midpoint to CoM
        axle = np.array([state[State.X], state[State.Y], R])
        c, s = math.cos(psi), math.sin(psi)
        omega = np.array([-dphi * s, dphi * c, yaw_rate])
        velocity = np.array([v * c, v * s, 0.0]) + np.cross(omega, arm)
        pybullet.resetBasePositionAndOrientation(self.robot, list(axle + arm), quaternion,
                                                 **self._kw)
        pybullet.resetBaseVelocity(self.robot, list(velocity), list(omega), **self._kw)
        for j, link in enumerate(self._wheel_links):
            pybullet.resetJointState(self.robot, link, float(theta[j] - phi),
                                     float(dtheta[j] - dphi), **self._kw)
        pybullet.performCollisionDetection(**self._kw)  # the contacts, without forces yet
        self._time = float(time)
        self._phi, self._psi = phi, psi
        self._applied = np.zeros(2)
        self._stepped = False
        return self.observe()

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Simulate ``duration`` in [s] with torques ``tau`` in [N·m] held constant.

        Args:
            tau: Motor torques ``[τ_r, τ_l]`` on the body in [N·m].
            duration: Step length in [s].
            pushes: Pushes on the body; each one acts over exactly its window.

        Raises:
            ShapeError: If ``tau`` is not two finite numbers.
            ParameterError: If ``duration`` is not a finite number > 0.
            IntegrationError: If the simulation produced a non-finite state.
        """
        torque, duration = plant_step_inputs(tau, duration,
                                             self.params.max_torque if self.saturate else None)
        t0, t1 = self._time, self._time + float(duration)
        for a, b in itertools.pairwise(breakpoints(pushes, t0, t1)):
            rows = push_rows(pushes, 0.5 * (a + b))
            touching = self._wheel_touching()
            count = max(1, math.ceil((b - a) / self.timestep - 1e-9))
            pybullet.setTimeStep((b - a) / count, **self._kw)
            for _ in range(count):
                self._apply_loads(torque, rows, touching)
                pybullet.stepSimulation(**self._kw)
        pybullet.setTimeStep(self.timestep, **self._kw)
        self._time = t1
        self._applied = torque
        self._stepped = True
        observation = self.observe()
        if not np.all(np.isfinite(observation.state)):
            raise IntegrationError(f"PyBullet's simulation diverged on [{t0}, {t1}] s")
        return observation

    def observe(self) -> Observation:
        """Return the current observation in the paper's conventions."""
        state, heading, axle_velocity, omega = self._read_state()
        contacts = self._contacts()
        return Observation(
            time=self._time,
            state=state,
            ground=self._ground_forces(contacts, heading) if self._stepped else None,
            slip=self._slip_speeds(contacts),
            applied_torque=self._applied.copy(),
            contact=np.array([1.0 if found else 0.0 for found in contacts]),
            body_velocity=np.array([float(heading[:, 0] @ axle_velocity), float(omega[2])]),
        )

    # --- internals -------------------------------------------------------------------------
    def _base(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return the body's rotation (3, 3), CoM position, CoM velocity and angular rate."""
        com, quaternion = pybullet.getBasePositionAndOrientation(self.robot, **self._kw)
        velocity, omega = pybullet.getBaseVelocity(self.robot, **self._kw)
        return _rotation(quaternion), np.array(com), np.array(velocity), np.array(omega)

    def _read_state(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return the state (9,), the heading rotation, the axle's and the angular velocity.

        The heading rotation's columns are forward, left, up; the axle midpoint's velocity
        is in [m/s], the body's angular velocity in [rad/s], both in the world frame.
        """
        rotation, com, com_velocity, omega = self._base()
        arm = rotation @ np.array([0.0, 0.0, self.params.axle_to_com])
        axle_point = com - arm
        axle_velocity = com_velocity - np.cross(omega, arm)
        psi, phi, dphi, heading = self._attitude(rotation, omega)
        joints = pybullet.getJointStates(self.robot, self._wheel_links, **self._kw)
        state = np.zeros(STATE_SIZE)
        state[State.X], state[State.Y] = axle_point[0], axle_point[1]
        state[State.PSI], state[State.PHI], state[State.DPHI] = psi, phi, dphi
        state[State.THETA_R] = phi + joints[0][0]
        state[State.THETA_L] = phi + joints[1][0]
        state[State.DTHETA_R] = dphi + joints[0][1]
        state[State.DTHETA_L] = dphi + joints[1][1]
        return state, heading, axle_velocity, omega

    def _attitude(self, upright: FloatArray, omega: FloatArray
                  ) -> tuple[float, float, float, FloatArray]:
        """Return (ψ, pitch, pitch rate, heading rotation) of a frame upright at zero pitch.

        Args:
            upright: The frame's axes (forward, left along the axle, up) as columns, in
                the world (the floor's) frame.
            omega: The body's angular velocity in the world frame in [rad/s].

        ψ and the pitch are unwrapped against the last reading; the heading rotation has
        the columns forward, left, up.
        """
        axle = upright[:, 1]
        psi = self._psi + _wrap(math.atan2(-axle[0], axle[1]) - self._psi)
        c, s = math.cos(psi), math.sin(psi)
        forward, left = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        top = forward @ upright  # first row of R_z(ψ)ᵀR = (cos φ, 0, sin φ)
        phi = self._phi + _wrap(math.atan2(top[2], top[0]) - self._phi)
        self._phi, self._psi = phi, psi
        roll_cos = math.sqrt(max(1.0 - axle[2] ** 2, 1e-12))
        return psi, phi, float(omega @ left) / roll_cos, np.column_stack([forward, left, _UP])

    def _apply_loads(self, torque: FloatArray, rows: FloatArray, touching: list[bool]) -> None:
        """Set the joint torques, the pushes and the rolling resistance for one substep."""
        kw = self._kw
        joints = pybullet.getJointStates(self.robot, self._wheel_links, **kw)
        b = self.params.motor_viscous_friction
        gear = self._joint_gears
        # the motor's τ_j acts on the body (joint torque gear_j τ_j); friction on the hinge
        pybullet.setJointMotorControlArray(
            self.robot, self._wheel_links, pybullet.TORQUE_CONTROL,
            forces=[gear[j] * float(torque[j]) - b * joints[j][1] for j in range(2)], **kw)
        if len(rows) == 0 and not (self._rolling_active and any(touching)):
            return
        rotation, com, _, omega = self._base()
        if len(rows):
            origin, frame = self._push_frame(rotation, com)
            ahead = np.cross(frame[:, 1], _UP)  # the heading's forward axis (unit at zero roll)
            forward = ahead / max(float(np.linalg.norm(ahead)), 1e-12)
            heading = np.column_stack([forward, np.cross(_UP, forward), _UP])
            for row in rows:
                pybullet.applyExternalForce(
                    self.robot, BASE_LINK, list(heading @ row[:3]),
                    list(origin + frame @ row[3:]), pybullet.WORLD_FRAME, **kw)
        if self._rolling_active:
            axle = rotation[:, 1]
            pitch_rate = float(omega @ axle)
            forces = rolling_forces(self._model.constants, pitch_rate + joints[0][1],
                                    pitch_rate + joints[1][1])
            for j, link in enumerate(self._wheel_links):
                if touching[j]:
                    couple = -self.params.wheel_radius * float(forces[j]) * axle
                    pybullet.applyExternalTorque(self.robot, link, list(couple),
                                                 pybullet.WORLD_FRAME, **kw)

    def _push_frame(self, rotation: FloatArray, com: FloatArray
                    ) -> tuple[FloatArray, FloatArray]:
        """Return the origin (3,) and axes (3, 3) of the frame push points are given in.

        Here the body frame at the axle midpoint (its z axis is the CoM line), from the
        base's rotation and CoM position in the world frame.
        """
        return com - rotation @ np.array([0.0, 0.0, self.params.axle_to_com]), rotation

    def _contacts(self) -> list[list[tuple]]:  # type: ignore[type-arg]
        """Return, per wheel ``[right, left]``, its contact points with the floor."""
        points = pybullet.getContactPoints(bodyA=self.robot, bodyB=self.floor, **self._kw)
        return [[c for c in points if c[3] == link] for link in self._wheel_links]

    def _wheel_touching(self) -> list[bool]:
        """Return whether each wheel touches the floor now."""
        return [bool(found) for found in self._contacts()]

    def _ground_forces(self, contacts: list[list[tuple]],  # type: ignore[type-arg]
                       heading: FloatArray) -> GroundForces:
        """Return the floor's forces on the wheels in the heading frame (forward, left, up)."""
        tangential, normal, lateral = np.zeros(2), np.zeros(2), 0.0
        for j, points in enumerate(contacts):
            for c in points:
                # contactNormalOnB points from the floor (B) to the wheel (A); the friction
                # impulses act on A along lateralFrictionDir1/2
                force = (c[9] * np.array(c[7]) + c[10] * np.array(c[11])
                         + c[12] * np.array(c[13]))
                local = heading.T @ force
                tangential[j] += local[0]
                lateral += local[1]
                normal[j] += local[2]
        return GroundForces(tangential=tangential, normal=normal, lateral=float(lateral))

    def _slip_speeds(self, contacts: list[list[tuple]]) -> FloatArray:  # type: ignore[type-arg]
        """Return the tangential speed in [m/s] of each wheel's material at its contact."""
        slip = np.zeros(2)
        links = pybullet.getLinkStates(self.robot, self._wheel_links, computeLinkVelocity=1,
                                       **self._kw)
        for j, points in enumerate(contacts):
            if not points:
                continue
            # the wheel's CoM, its velocity and angular velocity
            centre, velocity, omega = (np.array(links[j][0]), np.array(links[j][6]),
                                       np.array(links[j][7]))
            point = np.array(points[0][5])
            material = velocity + np.cross(omega, point - centre)
            normal = np.array(points[0][7])
            slip[j] = float(np.linalg.norm(material - (material @ normal) * normal))
        return slip
