r"""Import a robot model file (URDF or MJCF) as [`RobotParams`][twip.params.RobotParams].

[`import_robot`][twip.robot_import.import_robot] reads the file with MuJoCo's own compiler
(``mujoco.MjSpec``; a
URDF is read with ``fusestatic="false"`` so that its base link survives), finds or is
told the two wheel joints and the body, locks every other joint at a posture (default:
the model's zero posture, ``qpos0``) and derives every field of ``RobotParams`` from
the compiled model. Each value comes with the place it was read from
([`ImportedRobot.sources`][twip.robot_import.ImportedRobot]); whatever cannot be derived raises
[`RobotImportError`][twip.exceptions.RobotImportError] naming the missing element and the option
that supplies it.

Frames (all derived from the model at the locked posture):

* the **axle** runs through the two wheel centres (each wheel's CoM projected on its
  hinge axis); its direction $a$ points from the right wheel to the left one.
  The right wheel is the one on the body frame's −y side (x forward, y left, z up,
  as ROS REP 103 and twip);
* the **upright body frame** $(f, a, u)$: $u$ is the body frame's z axis
  made normal to the axle, $f = a \times u$ points forward;
* the **CoM-line frame** is the upright body frame turned about the axle by the CoM
  pitch offset $\delta = \operatorname{atan2}(c\cdot f, c\cdot u)$, where
  $c$ is the axle-to-CoM vector of the body (every body but the wheels'
  subtrees, locked joints included); its z axis points from the axle to the CoM, and
  twip's pitch φ is the lean of that axis. $L = |c_\perp|$.

The body inertia is the MuJoCo composite inertia of the body's bodies about their
common CoM, expressed in the CoM-line frame; its diagonal becomes
``body_inertia_xx/yy/zz`` and the products of inertia that ``RobotParams`` cannot hold
are reported in [`ImportedRobot.dropped`][twip.robot_import.ImportedRobot] with their size.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import RobotImportError
from twip.params import ROBOT_TABLE, RobotParams

FloatArray = NDArray[np.float64]

#: TOML table of an imported robot file that holds the conventions (beside ``[robot]``).
CONVENTIONS_TABLE: str = "robot_model"
#: Relative size below which an off-diagonal inertia product counts as zero.
SYMMETRY_TOLERANCE: float = 1e-9
#: Largest angle in [rad] between a wheel hinge axis and the axle (camber is refused).
AXIS_TOLERANCE: float = math.radians(1.0)


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError(
            "importing a robot model needs MuJoCo, which is not installed: "
            'pip install "twip-mpc[mujoco]"'
        ) from exc
    return mujoco


@dataclass(frozen=True)
class RobotConventions:
    """How the model's raw readings map to twip's conventions (the adapter's constants).

    Attributes:
        model: Path of the model file.
        body: Name of the body (pendulum) in the model.
        wheel_joints: Names of the wheel hinge joints, ``[right, left]`` (twip's order).
        wheel_order: Index in the raw (model-file, driver) order of ``[right, left]``:
            ``(0, 1)`` when the file lists the right wheel first, ``(1, 0)`` when left.
        axis_sign: Per wheel ``[right, left]``: +1 when a positive joint angle rolls the
            wheel forward (its hinge axis points left, along the axle), −1 otherwise.
        com_pitch_offset: δ in [rad], see
            [`twip.params.RobotParams.com_pitch_offset`][twip.params.RobotParams].
        posture: Locked joints and the angle [rad] or position [m] they are locked at.
        axle_in_body: Axle midpoint in the body frame in [m] (3,).
        upright_in_body: The upright body frame's axes (forward, left, up) as the
            columns of a (3, 3) rotation, in body-frame coordinates.
        suggested_sampling_period: Prediction step Δt in [s] for the MPC, scaled from the
            paper's 0.1 s by the pendulum time constant √(L/g) (0.1 s at most, in steps
            of 0.01 s): a small robot falls faster than a 0.1 s model step resolves.
    """

    model: str
    body: str
    wheel_joints: tuple[str, str]
    wheel_order: tuple[int, int]
    axis_sign: tuple[float, float]
    com_pitch_offset: float
    posture: Mapping[str, float] = field(default_factory=dict)
    axle_in_body: tuple[float, float, float] = (0.0, 0.0, 0.0)
    upright_in_body: tuple[tuple[float, ...], ...] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    suggested_sampling_period: float = 0.1

    def to_dict(self) -> dict[str, Any]:
        """Return the conventions as a TOML-ready dict."""
        return {
            "model": self.model,
            "body": self.body,
            "wheel_joints": list(self.wheel_joints),
            "wheel_order": list(self.wheel_order),
            "axis_sign": list(self.axis_sign),
            "com_pitch_offset": self.com_pitch_offset,
            "posture": dict(self.posture),
            "axle_in_body": list(self.axle_in_body),
            "upright_in_body": [list(r) for r in self.upright_in_body],
            "suggested_sampling_period": self.suggested_sampling_period,
        }

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> RobotConventions:
        """Build the conventions from `to_dict`'s output."""
        return cls(
            model=str(mapping["model"]),
            body=str(mapping["body"]),
            wheel_joints=tuple(mapping["wheel_joints"]),  # type: ignore[arg-type]
            wheel_order=tuple(int(i) for i in mapping["wheel_order"]),  # type: ignore[arg-type]
            axis_sign=tuple(float(s) for s in mapping["axis_sign"]),  # type: ignore[arg-type]
            com_pitch_offset=float(mapping["com_pitch_offset"]),
            posture={str(k): float(v) for k, v in dict(mapping.get("posture", {})).items()},
            axle_in_body=tuple(float(v) for v in mapping["axle_in_body"]),  # type: ignore[arg-type]
            upright_in_body=tuple(
                tuple(float(v) for v in row) for row in mapping["upright_in_body"]
            ),  # type: ignore[arg-type]
            suggested_sampling_period=float(mapping.get("suggested_sampling_period", 0.1)),
        )


def suggested_sampling_period(params: RobotParams) -> float:
    """Return the MPC step Δt in [s]: the paper's 0.1 s scaled by √(L/g), at most 0.1 s."""
    paper = RobotParams()
    ratio = math.sqrt(params.axle_to_com / params.gravity) / math.sqrt(
        paper.axle_to_com / paper.gravity
    )
    return min(0.1, max(0.01, round(0.1 * ratio, 2)))


@dataclass
class ImportedRobot:
    """The result of [`import_robot`][twip.robot_import.import_robot].

    Attributes:
        params: The derived robot parameters (a complete ``[robot]`` table).
        conventions: The boundary conventions (wheel order, axis signs, CoM offset...).
        sources: For each ``RobotParams`` field, where its value came from.
        dropped: What the parameters cannot hold, with its size, in words.
        locked: Names of the locked joints.
    """

    params: RobotParams
    conventions: RobotConventions
    sources: dict[str, str]
    dropped: list[str]
    locked: list[str]

    def report(self) -> str:
        """Return every value with its source, then what was dropped, as text."""
        c = self.conventions
        lines = [
            f"robot model {c.model}: body {c.body!r}, wheels [right, left] = {list(c.wheel_joints)}"
        ]
        lines.append(
            f"  wheel_order (raw index of right, left) = {list(c.wheel_order)}; "
            f"axis_sign [right, left] = {list(c.axis_sign)}"
        )
        lines.append(
            "  locked joints: "
            + (", ".join(f"{n} = {c.posture.get(n, 0.0):g}" for n in self.locked) or "none")
        )
        width = max(len(k) for k in self.sources)
        for name, value in self.params.to_dict().items():
            lines.append(f"  {name:<{width}} = {value:<12.6g}  <- {self.sources[name]}")
        for item in self.dropped:
            lines.append(f"  dropped: {item}")
        lines.append(
            f"  suggested MPC sampling_period = {c.suggested_sampling_period:g} s "
            "(the paper's 0.1 s scaled by sqrt(L/g); used by twip run --robot)"
        )
        return "\n".join(lines)

    def to_toml(self, path: str | Path) -> Path:
        """Write ``[robot]`` (complete) and ``[robot_model]`` (the conventions) to ``path``."""
        from twip.config_io import write_toml

        path = Path(path)
        write_toml(
            path,
            {ROBOT_TABLE: self.params.to_dict(), CONVENTIONS_TABLE: self.conventions.to_dict()},
        )
        return path


def read_conventions(path: str | Path) -> RobotConventions | None:
    """Return the ``[robot_model]`` table of an imported robot file, or None."""
    from twip.config_io import read_toml

    table = read_toml(path).get(CONVENTIONS_TABLE)
    return None if table is None else RobotConventions.from_dict(table)


# --- reading and locking ------------------------------------------------------------------------


def load_spec(path: str | Path) -> Any:
    """Return the ``mujoco.MjSpec`` of a URDF or MJCF file.

    A URDF is read with ``fusestatic="false"`` (MuJoCo would otherwise weld the base
    link, which has no joint, to the world) and its visual geometry discarded.

    Raises:
        RobotImportError: If the file is missing or MuJoCo cannot read it.
    """
    mujoco = _mujoco()
    path = Path(path)
    if not path.is_file():
        raise RobotImportError(
            f"robot model {str(path)!r} does not exist: give a URDF or MJCF file"
        )
    text = path.read_text()
    try:
        if _is_urdf(text):
            if "<mujoco" not in text:
                text = re.sub(
                    r"(<robot\b[^>]*>)",
                    r'\1<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>',
                    text,
                    count=1,
                )
            spec = mujoco.MjSpec.from_string(text)
            spec.meshdir = str(path.parent)
        else:
            spec = mujoco.MjSpec.from_file(str(path))
        spec.compile()
    except Exception as exc:  # MuJoCo raises ValueError with its parser's message
        raise RobotImportError(f"MuJoCo cannot read robot model {str(path)!r}: {exc}") from exc
    return spec


def _is_urdf(text: str) -> bool:
    return (
        re.search(r"<robot\b", text) is not None and re.search(r"<mujoco\b[^>]*model", text) is None
    )


def _urdf_limits(path: Path, joints: Sequence[str]) -> dict[str, dict[str, float]]:
    """Return the ``<limit effort velocity>`` of the named URDF joints (empty for MJCF)."""
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError:
        return {}
    if root.tag != "robot":
        return {}
    out: dict[str, dict[str, float]] = {}
    for joint in root.iter("joint"):
        name = joint.get("name")
        limit = joint.find("limit")
        if name is not None and name in joints and limit is not None:
            out[name] = {
                k: float(v) for k, v in limit.attrib.items() if k in ("effort", "velocity")
            }
    return out


def _subtree(model: Any, root: int) -> list[int]:
    """Return the ids of body ``root`` and all its descendants."""
    ids = [root]
    for b in range(root + 1, model.nbody):
        parent = int(model.body_parentid[b])
        if parent in ids:
            ids.append(b)
    return ids


def _ancestors(model: Any, body: int) -> list[int]:
    out = []
    while body != 0:
        out.append(body)
        body = int(model.body_parentid[body])
    return out


@dataclass
class PreparedRobot:
    """A model spec with its joints locked, and the ids the importer and the plant use."""

    spec: Any
    body: str
    wheels: tuple[str, str]  # hinge joint names [right, left]
    raw_order: tuple[str, str]  # the wheel joint names in the model file's order
    locked: list[str]
    posture: dict[str, float]
    notes: list[str]
    free_joint: str | None  # the body's own free joint, if the model had one
    actuators: dict[str, list[tuple[str, float, float]]]  # per wheel joint: (name, gear, limit)


def prepare_robot(
    path: str | Path,
    *,
    wheels: Sequence[str] | None = None,
    body: str | None = None,
    posture: Mapping[str, float] | None = None,
) -> PreparedRobot:
    """Load the model and lock every joint but the two wheels' (and the body's free joint).

    Each locked joint is removed after its child body has been put at the posture (so
    the body is rigid there, exactly); actuators, sensors, keyframes, tendons and
    equality constraints are removed too (they may refer to the removed joints).

    Args:
        path: URDF or MJCF file.
        wheels: The two wheel hinge joints, in any order; found by name ("wheel") if None.
        body: The body (pendulum); the root of the wheels' tree if None.
        posture: Angle [rad] or position [m] of locked joints; the others stay at qpos0.

    Raises:
        RobotImportError: If the wheels or the body cannot be found, or the posture names
            a joint that is not locked.
    """
    mujoco = _mujoco()
    path = Path(path)
    spec = load_spec(path)
    model = spec.compile()
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_HINGE)]
    names = [model.joint(j).name for j in range(model.njnt)]
    if wheels is None:
        found = [names[j] for j in hinges if "wheel" in names[j].lower()]
        if len(found) != 2:
            raise RobotImportError(
                f"{path.name}: found {len(found)} hinge joints named like a wheel "
                f"({', '.join(found) or 'none'}) among the hinges "
                f"{', '.join(names[j] for j in hinges) or '(none)'}: name the two wheel joints "
                "with --wheels RIGHT,LEFT (Python: wheels=(right, left))"
            )
        wheels = found
    wheels = [str(w) for w in wheels]
    if len(wheels) != 2 or wheels[0] == wheels[1]:
        raise RobotImportError(f"wheels = {wheels!r}: expected two different joint names")
    for w in wheels:
        if w not in names:
            raise RobotImportError(
                f"{path.name}: no joint {w!r} (joints: {', '.join(names) or 'none'}): fix --wheels"
            )
        if model.jnt_type[names.index(w)] != int(mujoco.mjtJoint.mjJNT_HINGE):
            raise RobotImportError(
                f"{path.name}: wheel joint {w!r} is not a hinge (a URDF 'continuous' or "
                "'revolute' joint): fix --wheels"
            )
    raw_order = tuple(sorted(wheels, key=names.index))
    wheel_bodies = [int(model.jnt_bodyid[names.index(w)]) for w in raw_order]
    chains = [_ancestors(model, b)[1:] for b in wheel_bodies]  # strict ancestors
    if body is None:
        roots = {chain[-1] if chain else None for chain in chains}
        if None in roots or len(roots) != 1:
            raise RobotImportError(
                f"{path.name}: the wheel joints are not on one body tree: name the body with --body"
            )
        body_id = chains[0][-1]
    else:
        body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if body_id < 0:
            bodies = ", ".join(model.body(b).name for b in range(1, model.nbody))
            raise RobotImportError(f"{path.name}: no body {body!r} (bodies: {bodies}): fix --body")
        if not all(body_id in chain for chain in chains):
            raise RobotImportError(
                f"{path.name}: body {body!r} does not carry both wheels: name their common "
                "ancestor with --body"
            )
    body_name = model.body(body_id).name
    if not body_name:
        raise RobotImportError(f"{path.name}: the body has no name: give it one in the model file")
    if int(model.body_parentid[body_id]) != 0:
        raise RobotImportError(
            f"{path.name}: body {body_name!r} is not a child of the world: make it the root "
            "of the robot in the model file"
        )
    tree = _subtree(model, body_id)
    for other in range(1, model.nbody):
        if other not in tree and model.body_jntnum[other] > 0:
            raise RobotImportError(
                f"{path.name}: body {model.body(other).name!r} moves but is not part of the robot "
                f"{body_name!r}: remove it from the model file"
            )
    free_joint = None
    locked: list[str] = []
    for j in range(model.njnt):
        name = names[j]
        owner = int(model.jnt_bodyid[j])
        if name in wheels or owner not in tree:
            continue
        if owner == body_id and model.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_FREE):
            free_joint = name or None
            continue
        if owner == body_id:
            raise RobotImportError(
                f"{path.name}: the body {body_name!r} has a joint {name!r} that is not free: "
                "remove it (the plant adds a free joint) or name the body with --body"
            )
        if not name:
            raise RobotImportError(
                f"{path.name}: an unnamed joint of body {model.body(owner).name!r} would be "
                "locked: name it in the model file"
            )
        locked.append(name)
    posture = {str(k): float(v) for k, v in dict(posture or {}).items()}
    for name in posture:
        if name not in locked:
            raise RobotImportError(
                f"posture names {name!r}, which is not a locked joint "
                f"(locked: {', '.join(locked) or 'none'}): fix --posture"
            )
    # the posture's body poses, then the joints removed
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    for name, value in posture.items():
        j = names.index(name)
        kind = int(model.jnt_type[j])
        if kind not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise RobotImportError(
                f"posture of {name!r}: only hinge and slide joints take a posture value"
            )
        data.qpos[model.jnt_qposadr[j]] = model.qpos0[model.jnt_qposadr[j]] + value
    mujoco.mj_kinematics(model, data)
    moved = {int(model.jnt_bodyid[names.index(n)]) for n in locked}
    for b in sorted(moved):
        parent = int(model.body_parentid[b])
        rp = data.xmat[parent].reshape(3, 3)
        pos = rp.T @ (data.xpos[b] - data.xpos[parent])
        quat = np.zeros(4)
        conj = np.zeros(4)
        mujoco.mju_negQuat(conj, data.xquat[parent])
        mujoco.mju_mulQuat(quat, conj, data.xquat[b])
        sbody = spec.body(model.body(b).name)
        if sbody is None or sbody.frame is not None:
            raise RobotImportError(
                f"{path.name}: body {model.body(b).name!r} (of a locked joint) is unnamed or in a "
                "<frame>: name it / move it out of the frame in the model file"
            )
        sbody.pos = pos
        sbody.quat = quat
        sbody.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    notes: list[str] = []
    actuators: dict[str, list[tuple[str, float, float]]] = {w: [] for w in wheels}
    for index in range(model.nu):
        if model.actuator_trntype[index] != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        target = names[int(model.actuator_trnid[index, 0])]
        if target in actuators:
            gear = float(model.actuator_gear[index, 0])
            limit = math.inf
            if model.actuator_ctrllimited[index]:
                limit = abs(gear) * float(np.max(np.abs(model.actuator_ctrlrange[index])))
            if model.actuator_forcelimited[index]:
                limit = min(limit, float(np.max(np.abs(model.actuator_forcerange[index]))))
            actuators[target].append((model.actuator(index).name, gear, limit))
    for label, items in (
        ("actuator", list(spec.actuators)),
        ("sensor", list(spec.sensors)),
        ("keyframe", list(spec.keys)),
        ("tendon", list(spec.tendons)),
        ("equality constraint", list(spec.equalities)),
    ):
        for item in items:
            spec.delete(item)
        if items:
            notes.append(f"removed {len(items)} {label}(s) of the model file")
    for name in locked:
        spec.delete(spec.joint(name))
    try:
        spec.compile()
    except Exception as exc:
        raise RobotImportError(
            f"{path.name}: MuJoCo cannot compile the locked model: {exc}"
        ) from exc
    return PreparedRobot(
        spec=spec,
        body=body_name,
        wheels=(wheels[0], wheels[1]),
        raw_order=(raw_order[0], raw_order[1]),
        locked=locked,
        posture=posture,
        notes=notes,
        free_joint=free_joint,
        actuators=actuators,
    )


# --- deriving the parameters --------------------------------------------------------------------


def _composite(
    model: Any, data: Any, bodies: Sequence[int]
) -> tuple[float, FloatArray, FloatArray]:
    """Return mass, CoM (3,) and inertia (3, 3) about that CoM, in world axes."""
    mass = float(sum(model.body_mass[b] for b in bodies))
    if mass <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        rot = data.ximat[b].reshape(3, 3)
        r = data.xipos[b] - com
        inertia += rot @ np.diag(model.body_inertia[b]) @ rot.T
        inertia += model.body_mass[b] * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


def _wheel_radius(
    model: Any, data: Any, bodies: Sequence[int], centre: FloatArray, axis: FloatArray
) -> tuple[float, str]:
    """Return the largest distance of the wheel's collision geometry from its axle line."""
    mujoco = _mujoco()
    best, where = 0.0, ""
    G = mujoco.mjtGeom
    for g in range(model.ngeom):
        if int(model.geom_bodyid[g]) not in bodies:
            continue
        if not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        pos = data.geom_xpos[g]
        rot = data.geom_xmat[g].reshape(3, 3)
        size = model.geom_size[g]
        kind = int(model.geom_type[g])

        def radial(point: FloatArray) -> float:
            d = point - centre
            return float(np.linalg.norm(d - (d @ axis) * axis))

        if kind == int(G.mjGEOM_SPHERE):
            r = radial(pos) + size[0]
        elif kind in (int(G.mjGEOM_CYLINDER), int(G.mjGEOM_CAPSULE)):
            if abs(rot[:, 2] @ axis) < math.cos(AXIS_TOLERANCE):
                raise RobotImportError(
                    f"wheel geom {model.geom(g).name or g!r}: a cylinder whose axis is not the "
                    "axle: fix the model or give --wheel-radius"
                )
            r = radial(pos) + size[0]
        elif kind == int(G.mjGEOM_ELLIPSOID) or kind == int(G.mjGEOM_BOX):
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            r = max(radial(pos + rot @ (c * size)) for c in corners)
        elif kind == int(G.mjGEOM_MESH):
            mesh = int(model.geom_dataid[g])
            start, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
            verts = model.mesh_vert[start : start + count]
            r = max(radial(pos + rot @ v) for v in verts)
        else:
            continue
        if r > best:
            best, where = (
                r,
                f"collision {mujoco.mjtGeom(kind).name[7:].lower()} "
                f"{model.geom(g).name or '#' + str(g)}",
            )
    return best, where


def import_robot(
    path: str | Path,
    *,
    wheels: Sequence[str] | None = None,
    body: str | None = None,
    posture: Mapping[str, float] | None = None,
    wheel_radius: float | None = None,
    max_torque: float | None = None,
    max_motor_speed: float | None = None,
    friction_coefficient: float | None = None,
) -> ImportedRobot:
    """Derive [`RobotParams`][twip.params.RobotParams] and the conventions from a model file.

    Args:
        path: URDF or MJCF file.
        wheels: The two wheel hinge joints (any order; right and left are found from
            their side of the body frame); found by name if None (``--wheels``).
        body: The body (pendulum); the root of the wheels' tree if None (``--body``).
        posture: Angle [rad] / position [m] of locked joints, else qpos0 (``--posture``).
        wheel_radius: Wheel radius R in [m]; from the wheels' collision geometry if None
            (``--wheel-radius``).
        max_torque: Motor torque limit in [N·m]; from the wheel joints' actuators
            (``|gear|·ctrlrange``, ``forcerange``), their ``actuatorfrcrange`` or the URDF
            ``<limit effort>`` if None (``--max-torque``).
        max_motor_speed: Motor speed limit in [rad/s]; from the URDF ``<limit velocity>``
            if None (MJCF has no speed limit: ``--max-motor-speed``).
        friction_coefficient: Wheel–ground friction μ; the wheels' collision geom
            friction if None (``--friction``).

    Raises:
        RobotImportError: If a value cannot be derived (the message names the option).
    """
    mujoco = _mujoco()
    path = Path(path)
    prepared = prepare_robot(path, wheels=wheels, body=body, posture=posture)
    model = prepared.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    sources: dict[str, str] = {}
    dropped: list[str] = []
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, prepared.body)
    base_rot = data.xmat[body_id].reshape(3, 3)
    base_pos = data.xpos[body_id].copy()

    def to_body(v: FloatArray) -> FloatArray:  # a world direction in body axes
        return base_rot.T @ v

    joint_ids = {
        w: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, w) for w in prepared.raw_order
    }
    wheel_info = {}
    for w, j in joint_ids.items():
        b = int(model.jnt_bodyid[j])
        bodies = _subtree(model, b)
        mass, com, inertia = _composite(model, data, bodies)
        axis = data.xaxis[j].copy()
        anchor = data.xanchor[j].copy()
        centre = anchor + ((com - anchor) @ axis) * axis
        wheel_info[w] = dict(
            bodies=bodies, mass=mass, com=com, inertia=inertia, axis=axis, centre=centre, joint=j
        )
    a_raw, b_raw = prepared.raw_order
    # right is the wheel on the body frame's -y side
    side = to_body(wheel_info[b_raw]["centre"] - wheel_info[a_raw]["centre"])[1]
    right, left = (a_raw, b_raw) if side > 0 else (b_raw, a_raw)
    wheel_order = (prepared.raw_order.index(right), prepared.raw_order.index(left))
    c_r, c_l = wheel_info[right]["centre"], wheel_info[left]["centre"]
    W = float(np.linalg.norm(c_l - c_r))
    if W <= 0.0:
        raise RobotImportError(f"{path.name}: the two wheel centres coincide: fix the model")
    a = (c_l - c_r) / W
    signs = []
    for w in (right, left):
        cosine = float(wheel_info[w]["axis"] @ a)
        if abs(cosine) < math.cos(AXIS_TOLERANCE):
            raise RobotImportError(
                f"{path.name}: wheel joint {w!r} turns about an axis "
                f"{math.degrees(math.acos(min(1.0, abs(cosine)))):.2f} deg off the axle "
                "(camber or steering is not supported): fix the model"
            )
        signs.append(1.0 if cosine > 0 else -1.0)
    mid = 0.5 * (c_l + c_r)
    up0 = base_rot[:, 2]
    u = up0 - (up0 @ a) * a
    if np.linalg.norm(u) < 1e-6:
        raise RobotImportError(
            f"{path.name}: the body frame's z axis lies along the axle: "
            "the body frame must stand upright (z up, y left)"
        )
    u /= np.linalg.norm(u)
    f = np.cross(a, u)
    tilt = math.degrees(math.asin(min(1.0, abs(float(up0 @ a)))))
    if tilt > 1e-6:
        dropped.append(
            f"the body frame's z axis leans {tilt:.3g} deg towards the axle "
            "(upright taken normal to the axle)"
        )
    # the body: every body of the tree but the wheels' subtrees
    wheel_bodies = set(wheel_info[right]["bodies"]) | set(wheel_info[left]["bodies"])
    body_bodies = [b for b in _subtree(model, body_id) if b not in wheel_bodies]
    m_b, com_b, inertia_b = _composite(model, data, body_bodies)
    if m_b <= 0.0:
        raise RobotImportError(
            f"{path.name}: body {prepared.body!r} has no mass: "
            "give it an <inertial> in the model file"
        )
    d = com_b - mid
    lateral = float(d @ a)
    cx, cz = float(d @ f), float(d @ u)
    L = math.hypot(cx, cz)
    delta = math.atan2(cx, cz)
    if abs(lateral) > 1e-12:
        dropped.append(
            f"the body CoM sits {lateral * 1000:.3g} mm {'left' if lateral > 0 else 'right'}"
            " of the axle midpoint (RobotParams puts it on the midplane)"
        )
    x_c = math.cos(delta) * f - math.sin(delta) * u
    z_c = math.sin(delta) * f + math.cos(delta) * u
    frame = np.column_stack([x_c, a, z_c])
    I_c = frame.T @ inertia_b @ frame
    names = "xyz"
    scale = float(np.max(np.diag(I_c)))
    for i in range(3):
        for k in range(i + 1, 3):
            if abs(I_c[i, k]) > SYMMETRY_TOLERANCE * scale:
                dropped.append(
                    f"body product of inertia I_{names[i]}{names[k]} = {I_c[i, k]:.4g} "
                    f"kg·m² in the CoM-line frame ({abs(I_c[i, k]) / scale:.2%} of the "
                    "largest moment)"
                )
    body_list = ", ".join(model.body(b).name or f"#{b}" for b in body_bodies)
    sources["body_mass"] = f"MuJoCo body masses of {body_list}"
    where = f"MuJoCo composite inertia of {body_list} about their CoM, CoM-line frame"
    sources["body_inertia_xx"] = f"{where}, xx (roll)"
    sources["body_inertia_yy"] = f"{where}, yy (pitch, along the axle)"
    sources["body_inertia_zz"] = f"{where}, zz (axle-to-CoM line)"
    sources["axle_to_com"] = f"|axle midpoint -> CoM of {prepared.body!r}| normal to the axle"
    sources["com_pitch_offset"] = (
        f"atan2(forward {cx:.4g} m, up {cz:.4g} m) of the CoM in the upright body frame"
    )
    # wheels
    masses, axial, diametral = [], [], []
    for w in (right, left):
        info = wheel_info[w]
        I = info["inertia"]
        masses.append(info["mass"])
        i_axle = float(a @ I @ a)
        axial.append(i_axle)
        diametral.append(0.5 * (float(np.trace(I)) - i_axle))
        ecc = np.linalg.norm(info["com"] - info["centre"])
        if ecc > 1e-9:
            dropped.append(f"wheel {w!r}: CoM {ecc * 1000:.3g} mm off the axle")
        armature = float(model.dof_armature[model.jnt_dofadr[info["joint"]]])
        if armature > 0:
            dropped.append(f"wheel {w!r}: joint armature {armature:g} kg·m² (rotor inertia)")
    if min(masses) <= 0:
        raise RobotImportError(f"{path.name}: a wheel has no mass: give it an <inertial>")
    for label, pair in (
        ("mass", masses),
        ("axle inertia", axial),
        ("diametral inertia", diametral),
    ):
        if abs(pair[0] - pair[1]) > 1e-9 * max(pair):
            dropped.append(
                f"the wheels' {label} differ: right {pair[0]:.6g}, left {pair[1]:.6g} "
                "(their mean is used)"
            )
    sources["wheel_mass"] = f"MuJoCo subtree masses of {right!r} and {left!r} (mean)"
    sources["wheel_inertia"] = "MuJoCo wheel inertia about the axle (mean of both)"
    sources["wheel_diametral_inertia"] = "MuJoCo wheel inertia about a diameter (mean of both)"
    sources["wheel_distance"] = "distance between the wheel centres (CoM on the hinge axis)"
    # radius
    if wheel_radius is None:
        radii = []
        for w in (right, left):
            info = wheel_info[w]
            r, where = _wheel_radius(model, data, info["bodies"], info["centre"], a)
            if r <= 0.0:
                raise RobotImportError(
                    f"{path.name}: wheel {w!r} has no collision geometry (contype/conaffinity): "
                    "add one to the model or give --wheel-radius R"
                )
            radii.append((r, where))
        if abs(radii[0][0] - radii[1][0]) > 1e-9:
            dropped.append(
                f"the wheel radii differ: right {radii[0][0]:.6g} m, left "
                f"{radii[1][0]:.6g} m (their mean is used)"
            )
        wheel_radius = 0.5 * (radii[0][0] + radii[1][0])
        sources["wheel_radius"] = f"{radii[0][1]} / {radii[1][1]}: extent from the axle"
    else:
        sources["wheel_radius"] = "given (--wheel-radius)"
    # friction, gravity, damping
    geoms = [
        g
        for g in range(model.ngeom)
        if int(model.geom_bodyid[g]) in wheel_bodies
        and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]
    if friction_coefficient is None:
        if not geoms:
            raise RobotImportError(
                f"{path.name}: the wheels have no collision geometry to read "
                "the friction from: give --friction MU"
            )
        friction_coefficient = float(max(model.geom_friction[g, 0] for g in geoms))
        sources["friction_coefficient"] = "sliding friction of the wheels' collision geoms"
    else:
        sources["friction_coefficient"] = "given (--friction)"
    gravity = float(np.linalg.norm(model.opt.gravity))
    if gravity <= 0:
        raise RobotImportError(f"{path.name}: the model has no gravity (option/gravity)")
    sources["gravity"] = "|option gravity| of the model"
    damping = [
        float(model.dof_damping[model.jnt_dofadr[wheel_info[w]["joint"]]]) for w in (right, left)
    ]
    sources["motor_viscous_friction"] = "damping of the wheel joints (mean)"
    # rolling resistance: a model file has no viscous part; MuJoCo's rolling friction (the
    # third friction coefficient of a condim-6 contact, a length) is a Coulomb couple
    # mu_roll * n about the axle, i.e. C_rr = mu_roll / R
    rolling = [float(model.geom_friction[g, 2]) for g in geoms if int(model.geom_condim[g]) >= 6]
    defaults = RobotParams()
    rolling_coefficient = defaults.rolling_resistance_coefficient
    if rolling and max(rolling) > 0.0:
        rolling_coefficient = max(rolling) / float(wheel_radius)
        sources["rolling_resistance_coefficient"] = (
            "rolling friction of the wheels' condim-6 geoms / wheel radius")
    else:
        sources["rolling_resistance_coefficient"] = (
            f"not in the model file: twip's default {rolling_coefficient:g} (edit robot.toml)")
    sources["rolling_resistance_viscous"] = (
        "not in the model file: 0 (edit robot.toml to add a viscous rolling resistance)")
    sources["rolling_resistance_speed"] = (
        f"not in the model file: twip's default {defaults.rolling_resistance_speed:g} m/s")
    # limits
    urdf = _urdf_limits(path, (right, left))
    if max_torque is None:
        limits: list[float] = []
        wheres: list[str] = []
        for w in (right, left):
            j = wheel_info[w]["joint"]
            candidates = [
                (lim, f"actuator {n or '?'} (|gear| x ctrlrange / forcerange)")
                for n, _, lim in prepared.actuators[w]
                if math.isfinite(lim)
            ]
            if model.jnt_actfrclimited[j]:
                source = (
                    "URDF <limit effort>"
                    if w in urdf and "effort" in urdf[w]
                    else "joint actuatorfrcrange"
                )
                candidates.append((float(np.max(np.abs(model.jnt_actfrcrange[j]))), source))
            if not candidates:
                raise RobotImportError(
                    f"{path.name}: wheel joint {w!r} has no torque limit (no limited actuator, "
                    "actuatorfrcrange or URDF <limit effort>): give --max-torque N_M"
                )
            best = min(candidates)
            limits.append(best[0])
            wheres.append(best[1])
        max_torque = min(limits)
        sources["max_torque"] = f"{wheres[0]} (smaller of the two wheels)"
    else:
        sources["max_torque"] = "given (--max-torque)"
    if max_motor_speed is None:
        speeds = [urdf.get(w, {}).get("velocity", 0.0) for w in (right, left)]
        if min(speeds) <= 0.0:
            raise RobotImportError(
                f"{path.name}: no speed limit for the wheel joints (MJCF has none; a URDF "
                "gives <limit velocity>): give --max-motor-speed RAD_S"
            )
        max_motor_speed = min(speeds)
        sources["max_motor_speed"] = "URDF <limit velocity> of the wheel joints"
    else:
        sources["max_motor_speed"] = "given (--max-motor-speed)"
    params = RobotParams(
        body_mass=m_b,
        wheel_mass=float(np.mean(masses)),
        body_inertia_xx=float(I_c[0, 0]),
        body_inertia_yy=float(I_c[1, 1]),
        body_inertia_zz=float(I_c[2, 2]),
        wheel_inertia=float(np.mean(axial)),
        wheel_diametral_inertia=float(np.mean(diametral)),
        wheel_distance=W,
        axle_to_com=L,
        wheel_radius=float(wheel_radius),
        gravity=gravity,
        motor_viscous_friction=float(np.mean(damping)),
        rolling_resistance_viscous=0.0,
        rolling_resistance_coefficient=float(rolling_coefficient),
        rolling_resistance_speed=defaults.rolling_resistance_speed,
        friction_coefficient=float(friction_coefficient),
        max_torque=float(max_torque),
        max_motor_speed=float(max_motor_speed),
        com_pitch_offset=delta,
    )
    upright = np.column_stack([to_body(f), to_body(a), to_body(u)])
    conventions = RobotConventions(
        model=str(path),
        body=prepared.body,
        wheel_joints=(right, left),
        wheel_order=wheel_order,
        axis_sign=(signs[0], signs[1]),
        com_pitch_offset=delta,
        posture=dict(prepared.posture),
        axle_in_body=tuple(float(v) for v in base_rot.T @ (mid - base_pos)),  # type: ignore[arg-type]
        upright_in_body=tuple(tuple(float(v) for v in row) for row in upright),  # type: ignore[arg-type]
        suggested_sampling_period=suggested_sampling_period(params),
    )
    dropped.extend(prepared.notes)
    return ImportedRobot(params, conventions, sources, dropped, list(prepared.locked))


__all__ = [
    "CONVENTIONS_TABLE",
    "ImportedRobot",
    "PreparedRobot",
    "RobotConventions",
    "import_robot",
    "load_spec",
    "prepare_robot",
    "read_conventions",
    "suggested_sampling_period",
]
