r"""The PyBullet plant on the user's own URDF: `ImportedPybulletPlant`.

``twip run --plant pybullet --model robot.urdf`` simulates the very file a user gives,
with the conventions the importer found
([`twip.robot_import.import_robot`][twip.robot_import.derive.import_robot], the same as
the imported MuJoCo plant, [`twip.plants.mujoco.imported`][twip.plants.mujoco.imported]):

* **Locked joints**: every joint but the two wheel hinges is made ``fixed`` in a copy
  of the file, at the import's posture (the file's zero posture unless told): the
  joint's origin is composed with its rotation (revolute) or translation (prismatic)
  by the posture's value, so that the locked limbs sit where the importer locked
  them. The copy's mesh paths point back to the file's directory (``package://NAME/``
  to the folder NAME above it); its visual elements are dropped.
* **Body and wheels**: the body must be the file's root link (PyBullet's base); the
  wheels ``[right, left]`` are the importer's wheel joints, their torque the
  adapter's map (joint torque $-s_j \tau_j$ for twip's $\tau_j$ on the body, with
  the importer's axis signs), their viscous friction b on the hinge speed (the
  file's joint damping is the importer's ``motor_viscous_friction``; PyBullet's own
  is set to 0).
* **Inertia** from the file (``URDF_USE_INERTIA_FROM_FILE``); no damping; no
  self-collision; the file's collision geometry against Bullet's plane z = 0 with the
  wheels' friction μ, no rolling or spinning friction, no restitution.
* **Observation** through [`twip.adapter.RobotAdapter`][twip.adapter.RobotAdapter]:
  the pitch of the upright body frame and the raw encoders, converted as the imported
  MuJoCo plant does; pushes act at points of the CoM-line frame, whose origin is the
  axle midpoint.

Limitations (as the imported MuJoCo plant): a flat floor, no rolling resistance; the
wheel axes are used as they are in the file (the importer's alignment of a skewed
axle within 2° is not applied to the copy); the body must be the root link.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pybullet
from numpy.typing import ArrayLike

from twip.adapter import RobotAdapter
from twip.exceptions import ParameterError
from twip.model import STATE_SIZE, State, TWIPModel
from twip.params import RobotParams
from twip.plants._importing import import_plant_model
from twip.plants.pybullet.model import (
    BASE_LINK,
    DEFAULT_SOLVER_ITERATIONS,
    DEFAULT_TIMESTEP,
    RobotHandles,
)
from twip.plants.pybullet.plant import (
    FloatArray,
    PybulletPlant,
    _rotation,
    check_engine_settings,
)
from twip.robot_import import ImportedRobot
from twip.simulation import Observation, check_state

_MOVABLE = ("revolute", "continuous", "prismatic")


def _rot_y(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rpy_matrix(rpy: Sequence[float] | FloatArray) -> FloatArray:
    """URDF's fixed-axis roll-pitch-yaw: R = R_z(yaw) R_y(pitch) R_x(roll)."""
    roll, pitch, yaw = (float(v) for v in rpy)
    c, s = math.cos(roll), math.sin(roll)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return _rot_z(yaw) @ _rot_y(pitch) @ rx


def _matrix_rpy(R: FloatArray) -> tuple[float, float, float]:
    """The URDF roll-pitch-yaw of a rotation matrix (the inverse of `_rpy_matrix`)."""
    pitch = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    if abs(math.cos(pitch)) > 1e-9:
        return (math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0]))
    return (math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0)  # gimbal lock: yaw folded in roll


def _axis_rotation(axis: FloatArray, angle: float) -> FloatArray:
    """Rodrigues' rotation (3, 3) by ``angle`` in [rad] about the unit ``axis``."""
    a = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _floats(text: str | None, default: tuple[float, float, float]) -> FloatArray:
    return np.array([float(v) for v in text.split()] if text else default)


def lock_joints(urdf: str, wheels: Sequence[str], posture: Mapping[str, float],
                directory: Path, sphere_radius: float | None = None
                ) -> tuple[str, list[str], str]:
    """Return a copy of a URDF's text with every joint but ``wheels`` fixed at ``posture``.

    Args:
        urdf: The URDF's text.
        wheels: The wheel joints' names (kept movable).
        posture: Locked joints' values in [rad] (revolute) or [m] (prismatic); a
            missing joint is locked at 0 (the file's zero posture).
        directory: The file's directory: relative mesh paths are made absolute in it.
        sphere_radius: If given, R in [m]: each wheel link's collision geometry is
            replaced by a sphere of that radius on its hinge axis, at the wheel's CoM
            projected on the axis (the wheel centre of the import).

    Returns:
        The text, the names of the joints it locked, and the root link's name.

    Raises:
        ParameterError: If the text is not a URDF with one root link.
    """
    try:
        root = ElementTree.fromstring(urdf)
    except ElementTree.ParseError as exc:
        raise ParameterError("model", urdf[:40], f"a URDF file ({exc})") from None
    if root.tag != "robot":
        raise ParameterError("model", f"<{root.tag}>",
                             "a URDF file, whose root is <robot> (an MJCF model runs on "
                             "the MuJoCo plant: --plant mujoco)")
    locked = []
    children = set()
    for joint in root.iter("joint"):
        child = joint.find("child")
        if child is not None:
            children.add(child.get("link"))
        name, kind = joint.get("name", ""), joint.get("type", "")
        if name in wheels and sphere_radius is not None and child is not None:
            _sphere_wheel(root, joint, str(child.get("link")), sphere_radius)
        if name in wheels or kind not in _MOVABLE:
            continue
        origin = joint.find("origin")
        if origin is None:
            origin = ElementTree.SubElement(joint, "origin")
        xyz = _floats(origin.get("xyz"), (0.0, 0.0, 0.0))
        R = _rpy_matrix(_floats(origin.get("rpy"), (0.0, 0.0, 0.0)))
        axis_element = joint.find("axis")
        axis = _floats(None if axis_element is None else axis_element.get("xyz"),
                       (1.0, 0.0, 0.0))
        value = float(posture.get(name, 0.0))
        if kind == "prismatic":
            xyz = xyz + R @ (value * axis / np.linalg.norm(axis))
        else:
            R = R @ _axis_rotation(axis, value)
        origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
        origin.set("rpy", " ".join(repr(float(v)) for v in _matrix_rpy(R)))
        joint.set("type", "fixed")
        locked.append(name)
    roots = [link.get("name", "") for link in root.iter("link")
             if link.get("name") not in children]
    if len(roots) != 1:
        raise ParameterError("model", roots, "a URDF with exactly one root link")
    for link in root.iter("link"):  # the plant draws nothing: no visual meshes to find
        for visual in link.findall("visual"):
            link.remove(visual)
    for mesh in root.iter("mesh"):
        mesh.set("filename", _mesh_path(mesh.get("filename", ""), directory))
    return ElementTree.tostring(root, encoding="unicode"), locked, roots[0]


def _mesh_path(filename: str, directory: Path) -> str:
    """Return a mesh's path for a copy of the URDF written elsewhere.

    A relative path is made absolute in the file's ``directory``; ``package://NAME/rest``
    is ``rest`` under the nearest folder NAME that holds the file (a ROS package's
    layout, ``NAME/urdf/robot.urdf``), else left as it is; other URIs are kept.
    """
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        for folder in (directory, *directory.parents):
            if folder.name == package and (folder / rest).exists():
                return str(folder / rest)
        return filename
    if filename and "://" not in filename and not Path(filename).is_absolute():
        return str((directory / filename).resolve())
    return filename


def _sphere_wheel(root: ElementTree.Element, joint: ElementTree.Element, link_name: str,
                  radius: float) -> None:
    """Replace the collision geometry of wheel link ``link_name`` by a sphere on its axis."""
    axis_element = joint.find("axis")
    axis = _floats(None if axis_element is None else axis_element.get("xyz"), (1.0, 0.0, 0.0))
    axis = axis / np.linalg.norm(axis)
    for link in root.iter("link"):
        if link.get("name") != link_name:
            continue
        inertial = link.find("inertial")
        origin = None if inertial is None else inertial.find("origin")
        com = _floats(None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0))
        centre = (com @ axis) * axis  # the link frame's origin is on the hinge axis
        for collision in link.findall("collision"):
            link.remove(collision)
        collision = ElementTree.SubElement(link, "collision")
        ElementTree.SubElement(collision, "origin",
                               xyz=" ".join(repr(float(v)) for v in centre))
        geometry = ElementTree.SubElement(collision, "geometry")
        ElementTree.SubElement(geometry, "sphere", radius=repr(float(radius)))


#: How the imported PyBullet plant's wheels touch the floor: ``"spheres"`` (a sphere of
#: radius R per wheel, the twip-built plant's contact: Bullet's cylinder contact slides
#: and jitters on a plane) or ``"model"`` (the file's own collision geometry).
PYBULLET_CONTACT_MODES: tuple[str, ...] = ("spheres", "model")


class ImportedPybulletPlant(PybulletPlant):
    """The user's URDF simulated by PyBullet, behind the Plant protocol (module doc).

    Args:
        params: Parameters that supply what the import cannot derive (wheel radius,
            torque and speed limits, friction), as
            [`ImportedMujocoPlant`][twip.plants.mujoco.imported.ImportedMujocoPlant];
            None imports everything from the file.
        model: The URDF file.
        wheels: The two wheel joints, as
            [`import_robot`][twip.robot_import.derive.import_robot].
        body: The body link, as ``import_robot`` (it must be the file's root link).
        posture: The locked joints' values in [rad] or [m], as ``import_robot``.
        contact: ``"spheres"`` (the default) or ``"model"``, see
            [`PYBULLET_CONTACT_MODES`][twip.plants.pybullet.imported.PYBULLET_CONTACT_MODES].
        timestep: Largest integration substep in [s], as
            [`PybulletPlant`][twip.plants.pybullet.PybulletPlant].
        solver_iterations: Iterations of Bullet's constraint solver per substep.
        saturate: Clip the torques to ±τ_max.

    Attributes:
        params: The robot's parameters as imported (what the plant is).
        imported: The importer's [`ImportedRobot`][twip.robot_import.conventions.ImportedRobot].
        adapter: The raw-readings adapter the plant observes through.
        locked: The joints the plant made fixed.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        model: str | Path,
        wheels: Sequence[str] | None = None,
        body: str | None = None,
        posture: Mapping[str, float] | None = None,
        contact: str = "spheres",
        timestep: float = DEFAULT_TIMESTEP,
        solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
        saturate: bool = True,
    ) -> None:
        check_engine_settings(timestep, solver_iterations)
        if contact not in PYBULLET_CONTACT_MODES:
            raise ParameterError("contact", contact,
                                 f"one of {', '.join(PYBULLET_CONTACT_MODES)}")
        self.contact = contact
        self.model_path = Path(model)
        self.imported: ImportedRobot = import_plant_model(
            self.model_path, params, wheels=wheels, body=body, posture=posture)
        conventions = self.imported.conventions
        self.params = self.imported.params
        self.adapter = RobotAdapter.from_conventions(conventions)
        self._model = TWIPModel(self.params)
        self.incline = 0.0
        self.timestep = float(timestep)
        self.solver_iterations = solver_iterations
        self.saturate = saturate
        self.client = -1
        text, self.locked, root = lock_joints(
            self.model_path.read_text(), conventions.wheel_joints, conventions.posture,
            self.model_path.parent, self.params.wheel_radius if contact == "spheres" else None)
        if root != conventions.body:
            raise ParameterError("body", conventions.body,
                                 f"the URDF's root link {root!r} (PyBullet's base)")
        handles, links = self._load(text, conventions.wheel_joints)
        self._attach(handles, links)
        # no rolling resistance of the plant's own (module doc)
        self._rolling_active = False
        self._joint_gears = [float(self.adapter.commands(np.eye(2)[j])[
            self.adapter.wheel_order[j]]) for j in range(2)]
        self._axle = np.array(conventions.axle_in_body)
        self._upright = np.array(conventions.upright_in_body)
        self._com_frame = _rot_y(conventions.com_pitch_offset)
        info = pybullet.getDynamicsInfo(self.robot, BASE_LINK, **self._kw)
        self._inertial_position = np.array(info[3])
        self._inertial_rotation = _rotation(info[4])
        self.reset(np.zeros(STATE_SIZE))

    def _load(self, text: str, wheels: Sequence[str]) -> tuple[RobotHandles, list[int]]:
        """Connect a DIRECT client, load the locked copy on a floor, return the wheel links."""
        p = self.params
        client = pybullet.connect(pybullet.DIRECT)
        kw = {"physicsClientId": client}
        pybullet.setGravity(0.0, 0.0, -p.gravity, **kw)
        pybullet.setPhysicsEngineParameter(fixedTimeStep=self.timestep, numSubSteps=0,
                                           numSolverIterations=self.solver_iterations,
                                           deterministicOverlappingPairs=1,
                                           solverResidualThreshold=0.0, **kw)
        floor_shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, **kw)
        floor = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=floor_shape,
                                         **kw)
        with tempfile.TemporaryDirectory() as directory:
            path = Path(directory) / "robot.urdf"
            path.write_text(text)
            robot = pybullet.loadURDF(str(path), [0.0, 0.0, 1.0],
                                      flags=pybullet.URDF_USE_INERTIA_FROM_FILE, **kw)
        names = {pybullet.getJointInfo(robot, j, **kw)[1].decode(): j
                 for j in range(pybullet.getNumJoints(robot, **kw))}
        links = [names[w] for w in wheels]
        pybullet.changeDynamics(floor, BASE_LINK, lateralFriction=1.0, rollingFriction=0.0,
                                spinningFriction=0.0, restitution=0.0, **kw)
        for link in [BASE_LINK, *names.values()]:
            friction = p.friction_coefficient if link in links else 0.5
            pybullet.changeDynamics(robot, link, linearDamping=0.0, angularDamping=0.0,
                                    jointDamping=0.0, lateralFriction=friction,
                                    rollingFriction=0.0, spinningFriction=0.0,
                                    restitution=0.0, **kw)
        pybullet.setJointMotorControlArray(robot, links, pybullet.VELOCITY_CONTROL,
                                           forces=[0.0, 0.0], **kw)
        return RobotHandles(client=client, robot=robot, floor=floor), links

    # --- the body frame ------------------------------------------------------------------
    def _body_frame(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return the body link's rotation (3, 3), origin, CoM velocity and angular rate."""
        rotation, com, velocity, omega = self._base()  # the base's inertial frame
        body = rotation @ self._inertial_rotation.T
        return body, com - body @ self._inertial_position, velocity, omega

    def _push_frame(self, rotation: FloatArray, com: FloatArray
                    ) -> tuple[FloatArray, FloatArray]:
        """The CoM-line frame at the axle midpoint (module doc)."""
        body = rotation @ self._inertial_rotation.T
        origin = com - body @ self._inertial_position
        return origin + body @ self._axle, body @ self._upright @ self._com_frame

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Put the plant in ``state`` (9,) at ``time`` in [s], as `PybulletPlant.reset`."""
        state = check_state(state)
        p = self.params
        R, W = p.wheel_radius, p.wheel_distance
        raw = self.adapter.raw(state)
        psi, pitch = float(raw["yaw"]), float(raw["body_pitch"])
        dphi = float(raw["body_pitch_rate"])
        dtheta = state[[State.DTHETA_R, State.DTHETA_L]]
        v = 0.5 * R * float(dtheta[0] + dtheta[1])
        yaw_rate = R / W * float(dtheta[0] - dtheta[1])
        body = _rot_z(psi) @ _rot_y(pitch) @ self._upright.T
        axle = np.array([state[State.X], state[State.Y], R])
        com = axle + body @ (self._inertial_position - self._axle)
        quaternion = _quaternion(body @ self._inertial_rotation)
        c, s = math.cos(psi), math.sin(psi)
        omega = np.array([-dphi * s, dphi * c, yaw_rate])
        velocity = np.array([v * c, v * s, 0.0]) + np.cross(omega, com - axle)
        pybullet.resetBasePositionAndOrientation(self.robot, list(com), quaternion, **self._kw)
        pybullet.resetBaseVelocity(self.robot, list(velocity), list(omega), **self._kw)
        raw_links = [self._wheel_links[self.adapter.wheel_order.index(i)] for i in range(2)]
        for i, link in enumerate(raw_links):
            pybullet.resetJointState(self.robot, link, float(raw["encoders"][i]),
                                     float(raw["encoder_rates"][i]), **self._kw)
        pybullet.performCollisionDetection(**self._kw)
        self._time = float(time)
        self._phi, self._psi = pitch, psi
        self._applied = np.zeros(2)
        self._stepped = False
        return self.observe()

    def _read_state(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return the state (9,), the heading rotation, the axle's and the angular velocity.

        The state is read through the adapter (the raw encoders, the upright frame's
        pitch); the velocities are in the world frame, in [m/s] and [rad/s].
        """
        body, origin, com_velocity, omega = self._body_frame()
        psi, pitch, pitch_rate, heading = self._attitude(body @ self._upright, omega)
        com = np.array(pybullet.getBasePositionAndOrientation(self.robot, **self._kw)[0])
        axle = origin + body @ self._axle
        axle_velocity = com_velocity - np.cross(omega, com - axle)
        raw_links = [self._wheel_links[self.adapter.wheel_order.index(i)] for i in range(2)]
        joints = pybullet.getJointStates(self.robot, raw_links, **self._kw)
        state = self.adapter.state(
            body_pitch=pitch, body_pitch_rate=pitch_rate,
            encoders=[joints[0][0], joints[1][0]], encoder_rates=[joints[0][1], joints[1][1]],
            yaw=psi, position=(float(axle[0]), float(axle[1])))
        return state, heading, axle_velocity, omega


def _quaternion(R: FloatArray) -> list[float]:
    """PyBullet's quaternion ``(x, y, z, w)`` of a rotation matrix (3, 3)."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0,
                      R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0,
                      R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0,
                      R[1, 0] - R[0, 1])
    return [x, y, z, w]


__all__ = ["PYBULLET_CONTACT_MODES", "ImportedPybulletPlant", "lock_joints"]
