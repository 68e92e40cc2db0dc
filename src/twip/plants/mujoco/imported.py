r"""The MuJoCo plant on the user's own robot model file (URDF or MJCF).

[`ImportedMujocoPlant`][twip.plants.mujoco.imported.ImportedMujocoPlant] simulates the very model a
user gives
(``twip run --plant mujoco --model robot.urdf``): its bodies, masses, inertias and
geometry as MuJoCo compiles them, with every joint but the two wheels' locked at the
posture of the import ([`twip.robot_import.prepare_robot`][twip.robot_import.prepare_robot]). A
standalone robot
file lacks what the plant needs, so the plant adds, and lists in
[`ImportedMujocoPlant.added`][twip.plants.mujoco.imported.ImportedMujocoPlant]:

* a floor (a plane through the world origin) and a free joint on the body (unless the
  model has one);
* a motor on each wheel joint, ``[right, left]``, whose gear is the adapter's torque
  map (joint torque −s_j per unit τ_j, so that the control is twip's τ_j on the body);
  the model's own actuators, sensors, keyframes, tendons and equalities are removed;
* contact on the wheels only: every geom of the model stops colliding, and each wheel
  gets a hidden contact sphere of radius R at its centre (a point contact as in the
  paper; a cylinder's line contact drags when the robot turns), friction μ;
* the plant's integrator and timestep (the model's ``<option>`` is replaced) and two
  cameras ``"track"`` and ``"side"`` for videos.

Observation: the plant reads the body frame's pitch and the wheel encoders as a real
robot would, and converts them with [`twip.adapter.RobotAdapter`][twip.adapter.RobotAdapter] (wheel
order,
per-wheel axis sign, absolute wheel angles, CoM pitch offset); pushes act at points
given in the CoM-line frame, whose origin is the axle midpoint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np

from twip.adapter import RobotAdapter
from twip.exceptions import ParameterError
from twip.model import STATE_SIZE, State
from twip.params import RobotParams
from twip.plants.mujoco.ground import RollingResistance
from twip.plants.mujoco.model import (
    _UP,
    CAMERA_NAME,
    DEFAULT_NOSLIP_ITERATIONS,
    DEFAULT_SOLIMP,
    SIDE_CAMERA_NAME,
)
from twip.plants.mujoco.plant import FloatArray, MujocoPlant, check_simulation_settings
from twip.robot_import import ImportedRobot, import_robot, prepare_robot

#: Name of the floor geom the plant adds.
IMPORTED_FLOOR_NAME: str = "twip_floor"
#: Names of the contact spheres the plant adds to the wheels ``[right, left]``.
IMPORTED_CONTACT_NAMES: tuple[str, str] = ("twip_right_contact", "twip_left_contact")
#: Names of the motors the plant adds ``[right, left]``.
IMPORTED_MOTOR_NAMES: tuple[str, str] = ("twip_right_motor", "twip_left_motor")


def _rot_y(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ImportedMujocoPlant(MujocoPlant):
    """The user's robot model file simulated by MuJoCo, behind the Plant protocol.

    Args:
        params: Parameters that supply what the import cannot derive (wheel radius,
            torque and speed limits, friction); the masses, inertias and lengths are
            the model's own. None imports everything from the model.
        model: URDF or MJCF file of the robot.
        wheels: As in [`import_robot`][twip.robot_import.import_robot] (likewise ``body``
            and ``posture``).
        timestep: As in [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant] (likewise
            ``integrator``, ``solref``, ``solimp``, ``noslip_iterations``, ``saturate``).

    Attributes:
        params: The robot's parameters as imported from the model (what the plant is).
        imported: The [`ImportedRobot`][twip.robot_import.ImportedRobot] of the model.
        adapter: The raw-readings adapter the plant observes through.
        added: What the plant added to the model file, in words.

    Limitations: the floor is flat (no ``incline``) and the plant applies no rolling
    resistance of its own (the twip-built [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant]
    does);
    a condim-6 contact of the user's file still gives MuJoCo's own rolling friction.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        model: str | Path,
        wheels: Sequence[str] | None = None,
        body: str | None = None,
        posture: Mapping[str, float] | None = None,
        timestep: float = 0.0005,
        integrator: str = "RK4",
        solref: Sequence[float] | None = None,
        solimp: Sequence[float] = DEFAULT_SOLIMP,
        noslip_iterations: int = DEFAULT_NOSLIP_ITERATIONS,
        saturate: bool = True,
    ) -> None:
        solref, solimp = check_simulation_settings(timestep, integrator, solref, solimp,
                                                   noslip_iterations)
        given = {}
        if params is not None:
            given = dict(
                wheel_radius=params.wheel_radius,
                max_torque=params.max_torque,
                max_motor_speed=params.max_motor_speed,
                friction_coefficient=params.friction_coefficient,
            )
        self.model_path = Path(model)
        self.imported: ImportedRobot = import_robot(
            self.model_path, wheels=wheels, body=body, posture=posture, **given
        )
        conventions = self.imported.conventions
        self.params = self.imported.params
        self.adapter = RobotAdapter.from_conventions(conventions)
        self.timestep = float(timestep)
        self.integrator = integrator
        self.saturate = saturate
        self.solref = solref
        self.solimp = solimp
        self.added: list[str] = []
        spec = self._build_spec(conventions, int(noslip_iterations))
        self.xml = spec.to_xml()
        self._bind(spec.compile(), conventions.body, conventions.wheel_joints,
                   IMPORTED_CONTACT_NAMES, IMPORTED_FLOOR_NAME)
        m = self.model
        raw = [conventions.wheel_joints[conventions.wheel_order.index(i)] for i in range(2)]
        raw_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in raw]
        self._raw_qpos = [int(m.jnt_qposadr[j]) for j in raw_ids]
        self._raw_dof = [int(m.jnt_dofadr[j]) for j in raw_ids]
        free = [j for j in range(m.njnt) if m.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_FREE)]
        self._free_qpos, self._free_dof = int(m.jnt_qposadr[free[0]]), int(m.jnt_dofadr[free[0]])
        self._axle = np.array(conventions.axle_in_body)
        self._upright = np.array(conventions.upright_in_body)
        self._com_frame = _rot_y(conventions.com_pitch_offset)
        # a flat floor and no rolling resistance: the couples of twip.plants.mujoco.ground
        # assume twip's own body frame (axle along its y axis), which a user's file need not
        # have (see the class docstring)
        self.incline = 0.0
        self.slope = "floor"
        self.plane = np.eye(3)
        self._rolling = RollingResistance(
            self.params.replace(rolling_resistance_viscous=0.0,
                                rolling_resistance_coefficient=0.0),
            0.0, self._body, self._wheels, self._hinge_dof)
        if self._free_dof != 0:
            raise ParameterError("model", str(model), "a robot whose body is the first to move")
        self.static_sink = self._find_static_sink()
        self.reset(np.zeros(STATE_SIZE))

    # --- assembly ---------------------------------------------------------------------------
    def _build_spec(self, conventions, noslip_iterations: int):
        p = self.params
        prepared = prepare_robot(
            self.model_path,
            wheels=conventions.wheel_joints,
            body=conventions.body,
            posture=conventions.posture,
        )
        spec = prepared.spec
        self.added.extend(prepared.notes)
        if prepared.locked:
            self.added.append(
                "locked joints "
                + ", ".join(f"{n} = {prepared.posture.get(n, 0.0):g}" for n in prepared.locked)
            )
        compiled = spec.compile()
        data = mujoco.MjData(compiled)
        mujoco.mj_forward(compiled, data)
        geoms = list(spec.geoms)
        for geom in geoms:
            geom.contype = 0
            geom.conaffinity = 0
        self.added.append(f"contact off for the model's {len(geoms)} geom(s)")
        body = spec.body(conventions.body)
        if prepared.free_joint is None:
            body.add_freejoint(name="twip_root")
            self.added.append(f"a free joint on {conventions.body!r}")
        spec.option.timestep = self.timestep
        spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{self.integrator.upper()}")
        spec.option.noslip_iterations = noslip_iterations
        spec.option.gravity = [0.0, 0.0, -p.gravity]
        spec.visual.global_.offwidth = 1920
        spec.visual.global_.offheight = 1088
        spec.worldbody.add_geom(
            name=IMPORTED_FLOOR_NAME,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.5],
            rgba=[0.72, 0.74, 0.76, 1.0],
            contype=1,
            conaffinity=1,
            friction=[p.friction_coefficient, 0.0, 0.0],
            solref=list(self.solref),
            solimp=list(self.solimp),
        )
        self.added.append("a floor (plane z = 0)")
        gears = [self.adapter.commands(np.eye(2)[j])[self.adapter.wheel_order[j]] for j in range(2)]
        for j, joint in enumerate(conventions.wheel_joints):
            jid = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, joint)
            bid = int(compiled.jnt_bodyid[jid])
            axis, anchor = data.xaxis[jid], data.xanchor[jid]
            com = data.xipos[bid]
            centre = anchor + ((com - anchor) @ axis) * axis
            local = data.xmat[bid].reshape(3, 3).T @ (centre - data.xpos[bid])
            wheel = spec.body(compiled.body(bid).name)
            wheel.add_geom(
                name=IMPORTED_CONTACT_NAMES[j],
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[p.wheel_radius, 0.0, 0.0],
                pos=list(local),
                contype=1,
                conaffinity=1,
                group=3,
                mass=0.0,
                density=0.0,
                rgba=[0.9, 0.5, 0.1, 0.3],
                friction=[p.friction_coefficient, 0.0, 0.0],
                solref=list(self.solref),
                solimp=list(self.solimp),
            )
            spec.add_actuator(
                name=IMPORTED_MOTOR_NAMES[j],
                target=joint,
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
                gear=[gears[j], 0, 0, 0, 0, 0],
                ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE
                if self.saturate
                else mujoco.mjtLimited.mjLIMITED_FALSE,
                ctrlrange=[-p.max_torque, p.max_torque],
            )
        self.added.append(
            f"contact spheres of radius {p.wheel_radius:g} m at the wheel centres (friction "
            f"{p.friction_coefficient:g})"
        )
        self.added.append(
            f"motors [right, left] on {list(conventions.wheel_joints)} with gear "
            f"{[float(g) for g in gears]} (control = twip's tau on the body)"
        )
        height = 0.45 * p.axle_to_com
        axle = np.array(conventions.axle_in_body)
        for name, azimuth in ((CAMERA_NAME, 35.0), (SIDE_CAMERA_NAME, 0.0)):
            az, el = math.radians(azimuth), math.radians(12.0)
            distance = max(1.0, 5.0 * p.axle_to_com)
            back = np.array(
                [math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)]
            )
            right = np.cross(_UP, back)
            right /= np.linalg.norm(right)
            up = np.cross(back, right)
            self._add_camera(body, name, axle, height, distance, back, right, up)
        return spec

    @staticmethod
    def _add_camera(body, name, axle, height, distance, back, right, up) -> None:
        camera = body.add_camera(
            name=name,
            mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
            pos=list(axle + np.array([0.0, 0.0, height]) + distance * back),
        )
        camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        camera.alt.xyaxes = [*right, *up]

    # --- state through the adapter ----------------------------------------------------------
    def _set_state(self, state: FloatArray, sink: float) -> None:
        """Write twip's ``state`` into the model through the adapter (no mj_forward)."""
        p, d = self.params, self.data
        R, W = p.wheel_radius, p.wheel_distance
        raw = self.adapter.raw(state)
        psi, pitch = float(raw["yaw"]), float(raw["body_pitch"])
        dphi = float(raw["body_pitch_rate"])
        dtheta = state[[State.DTHETA_R, State.DTHETA_L]]
        v = 0.5 * R * float(dtheta[0] + dtheta[1])
        yaw_rate = R / W * float(dtheta[0] - dtheta[1])
        upright_world = _rot_z(psi) @ _rot_y(pitch)
        rotation = upright_world @ self._upright.T
        axle = np.array([state[State.X], state[State.Y], R - sink])
        origin = axle - rotation @ self._axle
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rotation.reshape(-1))
        c, s = math.cos(psi), math.sin(psi)
        omega = np.array([-dphi * s, dphi * c, yaw_rate])
        d.qpos[:] = self.model.qpos0
        d.qvel[:] = 0.0
        a, b = self._free_qpos, self._free_dof
        d.qpos[a : a + 3] = origin
        d.qpos[a + 3 : a + 7] = quat
        d.qvel[b : b + 3] = np.array([v * c, v * s, 0.0]) + np.cross(omega, origin - axle)
        d.qvel[b + 3 : b + 6] = rotation.T @ omega
        for i in range(2):
            d.qpos[self._raw_qpos[i]] = self.model.qpos0[self._raw_qpos[i]] + raw["encoders"][i]
            d.qvel[self._raw_dof[i]] = raw["encoder_rates"][i]
        d.act[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.time = self._time
        self._phi, self._psi = pitch, psi

    def _upright_world(self) -> FloatArray:
        return self.data.xmat[self._body].reshape(3, 3) @ self._upright

    def _read_state(self) -> tuple[FloatArray, FloatArray]:
        """Return twip's state (9,) through the adapter and the heading rotation (3, 3)."""
        d = self.data
        rotation = d.xmat[self._body].reshape(3, 3)  # the floor is the world's xy plane
        omega = rotation @ d.qvel[self._free_dof + 3 : self._free_dof + 6]
        psi, pitch, pitch_rate, heading = self._attitude(rotation @ self._upright, omega)
        position = d.xpos[self._body] + rotation @ self._axle
        encoders = [d.qpos[a] - self.model.qpos0[a] for a in self._raw_qpos]
        rates = [d.qvel[b] for b in self._raw_dof]
        state = self.adapter.state(
            body_pitch=pitch,
            body_pitch_rate=pitch_rate,
            encoders=encoders,
            encoder_rates=rates,
            yaw=psi,
            position=(float(position[0]), float(position[1])),
        )
        return state, heading

    def _axle_point(self) -> FloatArray:
        d = self.data
        return d.xpos[self._body] + d.xmat[self._body].reshape(3, 3) @ self._axle

    def _apply_pushes(self, rows: FloatArray) -> None:
        """Set the body's ``xfrc_applied``: points in the CoM-line frame at the axle midpoint."""
        d = self.data
        wrench = d.xfrc_applied[self._body]
        wrench[:] = 0.0
        if len(rows) == 0:
            return
        rotation = d.xmat[self._body].reshape(3, 3)
        frame = rotation @ self._upright @ self._com_frame
        axle = frame[:, 1]
        psi = math.atan2(-axle[0], axle[1])
        heading = _rot_z(psi)
        origin = d.xpos[self._body] + rotation @ self._axle
        com = d.xipos[self._body]
        for row in rows:
            force = heading @ row[:3]
            point = origin + frame @ row[3:]
            wrench[:3] += force
            wrench[3:] += np.cross(point - com, force)


__all__ = [
    "IMPORTED_CONTACT_NAMES",
    "IMPORTED_FLOOR_NAME",
    "IMPORTED_MOTOR_NAMES",
    "ImportedMujocoPlant",
]
