r"""The MuJoCo plant on the user's own robot model file (URDF or MJCF).

[`ImportedMujocoPlant`][twip.plants.mujoco.imported.ImportedMujocoPlant] simulates the very model a
user gives
(``twip run --plant mujoco --model robot.urdf``): its bodies, masses, inertias and
geometry as MuJoCo compiles them, with every joint but the two wheels' locked at the
posture of the import
([`twip.robot_import.prepare_robot`][twip.robot_import.prepare.prepare_robot]). A standalone robot
file lacks what the plant needs, so the plant adds, and lists in
[`ImportedMujocoPlant.added`][twip.plants.mujoco.imported.ImportedMujocoPlant]:

* a floor (a plane through the world origin) and a free joint on the body (unless the
  model has one);
* a motor on each wheel joint, ``[right, left]``, whose gear is the adapter's torque
  map (joint torque −s_j per unit τ_j, so that the control is twip's τ_j on the body);
  the model's own actuators, sensors, keyframes, tendons and equalities are removed;
* the contact (``contact``, see [`CONTACT_MODES`][twip.robot_import.CONTACT_MODES]):
  ``"model"`` (the default) keeps the file's own collision geometry (tyres, and a body
  that can touch the floor), against the floor only (no self-collision), with the
  file's contact softness or MuJoCo's defaults (``solref`` 0.02 s, ``solimp``
  0.9/0.95/1 mm) unless ``solref``/``solimp`` are given; ``"spheres"`` replaces it by
  a hidden sphere of radius R per wheel at the middle of its contact patch (the paper's
  point contact) with twip's stiff contact of the twip-built plant; friction μ either
  way (the floor's and the wheels' sliding friction);
* the plant's integrator and timestep (the model's ``<option>`` is replaced) and two
  cameras ``"track"`` and ``"side"`` for videos.

Settling: the wheel axes are aligned by the import (within 2° and 5 mm, see
[`twip.robot_import.axle`][twip.robot_import.axle]), so both wheels touch at φ = 0; the
plant is reset at the rest depth where the floor carries the robot's weight (a
bisection on the free joint's vertical acceleration, as the twip-built plant), so it
starts settled on both wheels, at rest, at time 0.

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
from twip.plants._importing import import_plant_model
from twip.plants.mujoco.ground import RollingResistance
from twip.plants.mujoco.model import (
    _UP,
    CAMERA_NAME,
    DEFAULT_NOSLIP_ITERATIONS,
    DEFAULT_SOLIMP,
    SIDE_CAMERA_NAME,
)
from twip.plants.mujoco.plant import FloatArray, MujocoPlant, check_simulation_settings
from twip.robot_import import CONTACT_MODES, ImportedRobot, prepare_robot
from twip.robot_import.geometry import collision_geoms, read_wheel, wheel_contact
from twip.robot_import.loading import subtree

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
        wheels: The two wheel links, as
            [`twip.robot_import.import_robot`][twip.robot_import.derive.import_robot].
        body: The body link, as ``import_robot``.
        posture: The locked joints' angles in [rad] or [m], as ``import_robot``.
        contact: ``"model"`` (the file's collision geometry) or ``"spheres"`` (see above).
        solref: Contact softness for the floor and the robot's collision geoms (as
            [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant]); None: the file's own
            or MuJoCo's defaults with ``contact="model"``, twip's stiff contact with
            ``"spheres"``.
        solimp: Contact impedance, as ``solref``.
        timestep: MuJoCo's timestep in [s], as
            [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant].
        integrator: MuJoCo's integrator, as ``MujocoPlant``.
        noslip_iterations: MuJoCo's no-slip iterations, as ``MujocoPlant``.
        saturate: Clip the torques at the limits, as ``MujocoPlant``.

    Attributes:
        params: The robot's parameters as imported from the model (what the plant is).
        imported: The [`ImportedRobot`][twip.robot_import.conventions.ImportedRobot] of the model.
        adapter: The raw-readings adapter the plant observes through.
        added: What the plant added to the model file, in words.

    Limitations: the floor is flat (no ``incline``) and the plant applies no rolling
    resistance of its own (the twip-built [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant]
    does);
    a condim-6 contact of the user's file still gives MuJoCo's own rolling friction.
    """

    _compiled_observation = False  # observed through the adapter, in Python

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        model: str | Path,
        wheels: Sequence[str] | None = None,
        body: str | None = None,
        posture: Mapping[str, float] | None = None,
        contact: str = "model",
        timestep: float = 0.0005,
        integrator: str = "RK4",
        solref: Sequence[float] | None = None,
        solimp: Sequence[float] | None = None,
        noslip_iterations: int = DEFAULT_NOSLIP_ITERATIONS,
        saturate: bool = True,
    ) -> None:
        if contact not in CONTACT_MODES:
            raise ParameterError("contact", contact, f"one of {', '.join(CONTACT_MODES)}")
        self.contact = contact
        #: Whether the contact softness is the plant's (given, or "spheres"), not the file's.
        self._own_softness = contact == "spheres" or solref is not None or solimp is not None
        solref, solimp = check_simulation_settings(
            timestep, integrator, solref, DEFAULT_SOLIMP if solimp is None else solimp,
            noslip_iterations)
        self.model_path = Path(model)
        self.imported: ImportedRobot = import_plant_model(
            self.model_path, params, wheels=wheels, body=body, posture=posture)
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
        #: Per geom id: the wheel [right = 0, left = 1] whose floor contacts it makes, or -1.
        self._geom_wheel = np.full(m.ngeom, -1, dtype=np.intp)
        for j, b in enumerate(self._wheels):
            self._geom_wheel[collision_geoms(m, subtree(m, b))] = j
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
        # pushes act at points of the CoM-line frame, whose origin is the axle midpoint
        self._bind_forces(self._upright @ self._com_frame, self._axle)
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
        if prepared.axle.corrected:
            self.added.append(prepared.axle.describe())
        compiled = spec.compile()
        data = mujoco.MjData(compiled)
        mujoco.mj_forward(compiled, data)
        self._set_up_contact(spec, compiled, data, conventions)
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
        gears = [self.adapter.commands(np.eye(2)[j])[self.adapter.wheel_order[j]] for j in range(2)]
        for j, joint in enumerate(conventions.wheel_joints):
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

    def _set_up_contact(self, spec, compiled, data, conventions) -> None:
        """Add the floor and make the contact of the ``contact`` mode (module docstring).

        ``compiled`` must be ``spec`` compiled, unchanged since (the geoms' ids are its).
        """
        p = self.params
        wheel_ids = [int(compiled.jnt_bodyid[compiled.joint(w).id])
                     for w in conventions.wheel_joints]
        wheel_bodies = {b for w in wheel_ids for b in subtree(compiled, w)}
        colliding = set(collision_geoms(compiled, range(compiled.nbody)))
        softness = "MuJoCo's defaults or the file's"
        if self._own_softness:
            softness = f"solref {list(self.solref)}, solimp {list(self.solimp)}"
        keep = self.contact == "model"
        for geom in spec.geoms:
            g = int(geom.id)  # the id in ``compiled``
            if not (keep and g in colliding):
                geom.contype, geom.conaffinity = 0, 0
                continue
            # against the floor only (no self-collision); the wheels' friction is μ
            geom.contype, geom.conaffinity = 1, 0
            if int(compiled.geom_bodyid[g]) in wheel_bodies:
                geom.friction = [p.friction_coefficient, *list(geom.friction)[1:]]
            if self._own_softness:
                geom.solref, geom.solimp = list(self.solref), list(self.solimp)
        floor = spec.worldbody.add_geom(
            name=IMPORTED_FLOOR_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.5],
            rgba=[0.72, 0.74, 0.76, 1.0], contype=1, conaffinity=1,
            friction=[p.friction_coefficient, 0.0, 0.0])
        if self._own_softness:
            floor.solref, floor.solimp = list(self.solref), list(self.solimp)
        self.added.append("a floor (plane z = 0)")
        if keep:
            self.added.append(
                f"contact: the model's {len(colliding)} collision geom(s) against the floor "
                f"only (wheel friction {p.friction_coefficient:g}; softness {softness})")
            return
        wheels = [read_wheel(compiled, data, compiled.joint(w).id)
                  for w in conventions.wheel_joints]
        mid = 0.5 * (wheels[0].centre + wheels[1].centre)
        axle = wheels[1].centre - wheels[0].centre
        axle /= np.linalg.norm(axle)
        for j, wheel in enumerate(wheels):
            patch = wheel_contact(compiled, data, wheel, axle, mid)
            point = wheel.centre if patch is None else (
                wheel.centre + (patch.axial - (wheel.centre - mid) @ axle) * axle)
            bid = int(compiled.jnt_bodyid[wheel.joint])
            local = data.xmat[bid].reshape(3, 3).T @ (point - data.xpos[bid])
            spec.body(compiled.body(bid).name).add_geom(
                name=IMPORTED_CONTACT_NAMES[j], type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[p.wheel_radius, 0.0, 0.0], pos=list(local), contype=1, conaffinity=1,
                group=3, mass=0.0, density=0.0, rgba=[0.9, 0.5, 0.1, 0.3],
                friction=[p.friction_coefficient, 0.0, 0.0], solref=list(self.solref),
                solimp=list(self.solimp))
        self.added.append(
            f"contact: the model's geoms off; spheres of radius {p.wheel_radius:g} m at the "
            f"middle of each wheel's contact patch (friction {p.friction_coefficient:g}; "
            f"{softness})")

    def _wheel_contacts(self) -> list[list[int]]:
        """Return, per wheel, the indices of its active contacts with the floor.

        A wheel's contacts are those of any collision geom of its bodies (a tyre may be
        several geoms), looked up in one pass over the contact arrays.
        """
        d = self.data
        count = int(d.ncon)
        if count == 0:
            return [[], []]
        first = np.asarray(d.contact.geom1[:count])
        second = np.asarray(d.contact.geom2[:count])
        other = np.where(first == self._floor, second,
                         np.where(second == self._floor, first, -1))
        owner = np.where(other >= 0, self._geom_wheel[np.maximum(other, 0)], -1)
        return [np.flatnonzero(owner == j).tolist() for j in range(2)]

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


__all__ = [
    "IMPORTED_CONTACT_NAMES",
    "IMPORTED_FLOOR_NAME",
    "IMPORTED_MOTOR_NAMES",
    "ImportedMujocoPlant",
]
