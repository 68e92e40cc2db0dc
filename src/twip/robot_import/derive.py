r"""The import's named steps: from a prepared model to [`RobotParams`][twip.params.RobotParams].

[`import_robot`][twip.robot_import.import_robot] runs
check options → prepare (read file, lock posture, find wheels, align axle) → axle
frame → body masses and inertias → wheels (masses, inertias, radius, contact track) →
surface (friction, gravity, damping, rolling resistance) → limits → RobotParams, each a
function below that fills one [`Derivation`][twip.robot_import.derive.Derivation].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import RobotImportError
from twip.params import RobotParams
from twip.robot_import.conventions import (
    ImportedRobot,
    RobotConventions,
    suggested_sampling_period,
)
from twip.robot_import.geometry import (
    AXIS_TOLERANCE,
    WheelBody,
    collision_geoms,
    composite,
    read_wheel,
    wheel_contact,
)
from twip.robot_import.loading import _mujoco, subtree, urdf_limits
from twip.robot_import.prepare import PreparedRobot, prepare_robot

FloatArray = NDArray[np.float64]

#: Relative size below which an off-diagonal inertia product counts as zero.
SYMMETRY_TOLERANCE: float = 1e-9


@dataclass
class Derivation:
    """The values derived so far, with where each came from and what was dropped."""

    values: dict[str, float] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    dropped: list[str] = field(default_factory=list)

    def set(self, name: str, value: float | np.floating[Any], source: str) -> None:
        """Record ``RobotParams`` field ``name`` = ``value`` read from ``source``."""
        self.values[name] = float(value)
        self.sources[name] = source


@dataclass
class AxleFrame:
    """The wheels and the upright body frame at the locked posture (world coordinates).

    Attributes:
        right, left: Names of the right and left wheel joints.
        wheels: The wheels by joint name.
        wheel_order: Index in the file's order of ``[right, left]``.
        signs: Per wheel ``[right, left]``: +1 if its hinge axis points left.
        a, f, u: The axle (right to left), forward and up unit vectors (3,).
        mid: Axle midpoint (3,) in [m].
        centre_distance: Distance between the wheel centres in [m].
        base_rot, base_pos: The body frame's rotation (3, 3) and origin (3,).
    """

    right: str
    left: str
    wheels: dict[str, WheelBody]
    wheel_order: tuple[int, int]
    signs: tuple[float, float]
    a: FloatArray
    f: FloatArray
    u: FloatArray
    mid: FloatArray
    centre_distance: float
    base_rot: FloatArray
    base_pos: FloatArray


def check_import_options(**options: float | None) -> None:
    """Refuse a given wheel radius, torque, speed or friction that is not finite and > 0.

    Raises:
        RobotImportError: Naming the option, the value and what is expected.
    """
    units = {"wheel_radius": ("--wheel-radius", "m"), "max_torque": ("--max-torque", "N·m"),
             "max_motor_speed": ("--max-motor-speed", "rad/s"),
             "friction_coefficient": ("--friction", "(no unit)")}
    for name, value in options.items():
        if value is None:
            continue
        flag, unit = units[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > 0.0):
            raise RobotImportError(f"{name} ({flag}) = {value!r}: expected a finite number "
                                   f"> 0 {unit}")


def read_axle_frame(model: Any, data: Any, prepared: PreparedRobot, path: Path,
                    out: Derivation) -> AxleFrame:
    """Find right and left, the axle, the axis signs and the upright body frame."""
    body_id = model.body(prepared.body).id
    base_rot = data.xmat[body_id].reshape(3, 3).copy()
    wheels = {w: read_wheel(model, data, model.joint(w).id) for w in prepared.raw_order}
    a_raw, b_raw = prepared.raw_order
    # right is the wheel on the body frame's -y side
    side = float((wheels[b_raw].centre - wheels[a_raw].centre) @ base_rot[:, 1])
    right, left = (a_raw, b_raw) if side > 0 else (b_raw, a_raw)
    wheel_order = (prepared.raw_order.index(right), prepared.raw_order.index(left))
    c_r, c_l = wheels[right].centre, wheels[left].centre
    distance = float(np.linalg.norm(c_l - c_r))
    if distance <= 0.0:
        raise RobotImportError(f"{path.name}: the two wheel centres coincide: fix the model")
    a = (c_l - c_r) / distance
    signs = []
    for w in (right, left):
        cosine = float(wheels[w].axis @ a)
        if abs(cosine) < math.cos(AXIS_TOLERANCE):
            raise RobotImportError(
                f"{path.name}: wheel joint {w!r} turns about an axis "
                f"{math.degrees(math.acos(min(1.0, abs(cosine)))):.2f} deg off the axle "
                "(camber or steering is not supported): fix the model"
            )
        signs.append(1.0 if cosine > 0 else -1.0)
    up0 = base_rot[:, 2]
    u = up0 - (up0 @ a) * a
    if np.linalg.norm(u) < 1e-6:
        raise RobotImportError(
            f"{path.name}: the body frame's z axis lies along the axle: "
            "the body frame must stand upright (z up, y left)"
        )
    u /= np.linalg.norm(u)
    tilt = math.degrees(math.asin(min(1.0, abs(float(up0 @ a)))))
    if tilt > 1e-6:
        out.dropped.append(
            f"the body frame's z axis leans {tilt:.3g} deg towards the axle "
            "(upright taken normal to the axle)"
        )
    return AxleFrame(right, left, wheels, wheel_order, (signs[0], signs[1]), a, np.cross(a, u),
                     u, 0.5 * (c_l + c_r), distance, base_rot, data.xpos[body_id].copy())


def derive_body(model: Any, data: Any, prepared: PreparedRobot, frame: AxleFrame, path: Path,
                out: Derivation) -> None:
    """Body mass, CoM line (L, δ) and inertia in the CoM-line frame."""
    wheel_bodies = {b for w in frame.wheels.values() for b in w.bodies}
    body_bodies = [b for b in subtree(model, model.body(prepared.body).id)
                   if b not in wheel_bodies]
    m_b, com_b, inertia_b = composite(model, data, body_bodies)
    if m_b <= 0.0:
        raise RobotImportError(
            f"{path.name}: body {prepared.body!r} has no mass: "
            "give it an <inertial> in the model file"
        )
    d = com_b - frame.mid
    lateral = float(d @ frame.a)
    cx, cz = float(d @ frame.f), float(d @ frame.u)
    delta = math.atan2(cx, cz)
    if abs(lateral) > 1e-12:
        out.dropped.append(
            f"the body CoM sits {lateral * 1000:.3g} mm {'left' if lateral > 0 else 'right'}"
            " of the axle midpoint (RobotParams puts it on the midplane)"
        )
    x_c = math.cos(delta) * frame.f - math.sin(delta) * frame.u
    z_c = math.sin(delta) * frame.f + math.cos(delta) * frame.u
    com_frame = np.column_stack([x_c, frame.a, z_c])
    I_c = com_frame.T @ inertia_b @ com_frame
    scale = float(np.max(np.diag(I_c)))
    for i, k in ((0, 1), (0, 2), (1, 2)):
        if abs(I_c[i, k]) > SYMMETRY_TOLERANCE * scale:
            out.dropped.append(
                f"body product of inertia I_{'xyz'[i]}{'xyz'[k]} = {I_c[i, k]:.4g} "
                f"kg·m² in the CoM-line frame ({abs(I_c[i, k]) / scale:.2%} of the "
                "largest moment)"
            )
    body_list = ", ".join(model.body(b).name or f"#{b}" for b in body_bodies)
    where = f"MuJoCo composite inertia of {body_list} about their CoM, CoM-line frame"
    out.set("body_mass", m_b, f"MuJoCo body masses of {body_list}")
    out.set("body_inertia_xx", I_c[0, 0], f"{where}, xx (roll)")
    out.set("body_inertia_yy", I_c[1, 1], f"{where}, yy (pitch, along the axle)")
    out.set("body_inertia_zz", I_c[2, 2], f"{where}, zz (axle-to-CoM line)")
    out.set("axle_to_com", math.hypot(cx, cz),
            f"|axle midpoint -> CoM of {prepared.body!r}| normal to the axle")
    out.set("com_pitch_offset", delta,
            f"atan2(forward {cx:.4g} m, up {cz:.4g} m) of the CoM in the upright body frame")


def _report_unequal(out: Derivation, label: str, pair: Sequence[float], unit: str = "") -> None:
    if abs(pair[0] - pair[1]) > 1e-9 * max(abs(pair[0]), abs(pair[1])):
        out.dropped.append(f"the wheels' {label} differ: right {pair[0]:.6g}{unit}, left "
                           f"{pair[1]:.6g}{unit} (their mean is used)")


def derive_wheels(model: Any, data: Any, frame: AxleFrame, path: Path,
                  wheel_radius: float | None, out: Derivation) -> None:
    """Wheel masses and inertias, the radius and the contact track from the collision geometry."""
    masses, axial, diametral = [], [], []
    for w in (frame.right, frame.left):
        wheel = frame.wheels[w]
        masses.append(wheel.mass)
        i_axle = float(frame.a @ wheel.inertia @ frame.a)
        axial.append(i_axle)
        diametral.append(0.5 * (float(np.trace(wheel.inertia)) - i_axle))
        ecc = np.linalg.norm(wheel.com - wheel.centre)
        if ecc > 1e-9:
            out.dropped.append(f"wheel {w!r}: CoM {ecc * 1000:.3g} mm off the axle")
        armature = float(model.dof_armature[model.jnt_dofadr[wheel.joint]])
        if armature > 0:
            out.dropped.append(f"wheel {w!r}: joint armature {armature:g} kg·m² (rotor inertia)")
    if min(masses) <= 0:
        raise RobotImportError(f"{path.name}: a wheel has no mass: give it an <inertial>")
    for label, pair in (("mass", masses), ("axle inertia", axial),
                        ("diametral inertia", diametral)):
        _report_unequal(out, label, pair)
    right, left = frame.right, frame.left
    out.set("wheel_mass", np.mean(masses),
            f"MuJoCo subtree masses of {right!r} and {left!r} (mean)")
    out.set("wheel_inertia", np.mean(axial), "MuJoCo wheel inertia about the axle (mean of both)")
    out.set("wheel_diametral_inertia", np.mean(diametral),
            "MuJoCo wheel inertia about a diameter (mean of both)")
    contacts = [wheel_contact(model, data, frame.wheels[w], frame.a, frame.mid)
                for w in (right, left)]
    if contacts[0] is not None and contacts[1] is not None:
        track = contacts[1].axial - contacts[0].axial
        out.set("wheel_distance", track,
                f"track between the contact patches of {contacts[0].where} / "
                f"{contacts[1].where} (wheel CoMs {frame.centre_distance:.6g} m apart)")
    else:
        out.set("wheel_distance", frame.centre_distance,
                "distance between the wheel centres (no collision geometry for the track)")
    if wheel_radius is not None:
        out.set("wheel_radius", wheel_radius, "given (--wheel-radius)")
        return
    for w, contact in zip((right, left), contacts, strict=True):
        if contact is None or contact.radius <= 0.0:
            raise RobotImportError(
                f"{path.name}: wheel {w!r} has no collision geometry (contype/conaffinity): "
                "add one to the model or give --wheel-radius R"
            )
    radii = [c.radius for c in contacts if c is not None]
    _report_unequal(out, "radii", radii, " m")
    out.set("wheel_radius", 0.5 * (radii[0] + radii[1]),
            f"{contacts[0].where} / {contacts[1].where}: extent from the axle")  # type: ignore[union-attr]


def derive_surface(model: Any, frame: AxleFrame, path: Path, friction: float | None,
                   out: Derivation) -> None:
    """Friction, gravity, motor damping and rolling resistance (none unless the file has it)."""
    geoms = collision_geoms(model, [b for w in frame.wheels.values() for b in w.bodies])
    if friction is None:
        if not geoms:
            raise RobotImportError(
                f"{path.name}: the wheels have no collision geometry to read "
                "the friction from: give --friction MU"
            )
        out.set("friction_coefficient", max(model.geom_friction[g, 0] for g in geoms),
                "sliding friction of the wheels' collision geoms")
    else:
        out.set("friction_coefficient", friction, "given (--friction)")
    gravity = float(np.linalg.norm(model.opt.gravity))
    if gravity <= 0:
        raise RobotImportError(f"{path.name}: the model has no gravity (option/gravity)")
    out.set("gravity", gravity, "|option gravity| of the model")
    damping = [float(model.dof_damping[model.jnt_dofadr[frame.wheels[w].joint]])
               for w in (frame.right, frame.left)]
    out.set("motor_viscous_friction", np.mean(damping), "damping of the wheel joints (mean)")
    # a model file has no viscous rolling resistance; MuJoCo's rolling friction (the third
    # friction coefficient of a condim-6 contact, a length) is a Coulomb couple mu_roll * n
    # about the axle, i.e. C_rr = mu_roll / R. Without it: none (the user may add it).
    rolling = [float(model.geom_friction[g, 2]) for g in geoms if int(model.geom_condim[g]) >= 6]
    if rolling and max(rolling) > 0.0:
        out.set("rolling_resistance_coefficient", max(rolling) / out.values["wheel_radius"],
                "rolling friction of the wheels' condim-6 geoms / wheel radius")
    else:
        out.set("rolling_resistance_coefficient", 0.0,
                "not in the model file: 0, none (edit robot.toml to add one)")
    out.set("rolling_resistance_viscous", 0.0,
            "not in the model file: 0 (edit robot.toml to add a viscous rolling resistance)")
    speed = RobotParams().rolling_resistance_speed
    out.set("rolling_resistance_speed", speed,
            f"not in the model file: twip's default {speed:g} m/s (used only with a "
            "rolling resistance)")


def derive_limits(model: Any, prepared: PreparedRobot, frame: AxleFrame, path: Path,
                  max_torque: float | None, max_motor_speed: float | None,
                  out: Derivation) -> None:
    """Torque limit from the actuators or joint limits, speed limit from the URDF."""
    urdf = urdf_limits(path, (frame.right, frame.left))
    if max_torque is not None:
        out.set("max_torque", max_torque, "given (--max-torque)")
    else:
        limits: list[tuple[float, str]] = []
        for w in (frame.right, frame.left):
            j = frame.wheels[w].joint
            candidates = [
                (lim, f"actuator {n or '?'} (|gear| x ctrlrange / forcerange)")
                for n, _, lim in prepared.actuators[w] if math.isfinite(lim)
            ]
            if model.jnt_actfrclimited[j]:
                source = ("URDF <limit effort>" if "effort" in urdf.get(w, {})
                          else "joint actuatorfrcrange")
                candidates.append((float(np.max(np.abs(model.jnt_actfrcrange[j]))), source))
            if not candidates:
                raise RobotImportError(
                    f"{path.name}: wheel joint {w!r} has no torque limit (no limited actuator, "
                    "actuatorfrcrange or URDF <limit effort>): give --max-torque N_M"
                )
            limits.append(min(candidates))
        out.set("max_torque", min(limits)[0], f"{limits[0][1]} (smaller of the two wheels)")
    if max_motor_speed is not None:
        out.set("max_motor_speed", max_motor_speed, "given (--max-motor-speed)")
        return
    speeds = [urdf.get(w, {}).get("velocity", 0.0) for w in (frame.right, frame.left)]
    if min(speeds) <= 0.0:
        raise RobotImportError(
            f"{path.name}: no speed limit for the wheel joints (MJCF has none; a URDF "
            "gives <limit velocity>): give --max-motor-speed RAD_S"
        )
    out.set("max_motor_speed", min(speeds), "URDF <limit velocity> of the wheel joints")


def build_result(path: Path, prepared: PreparedRobot, frame: AxleFrame, out: Derivation
                 ) -> ImportedRobot:
    """Assemble the RobotParams, the conventions and the report of the import."""
    params = RobotParams(**out.values)
    upright = np.column_stack([frame.base_rot.T @ v for v in (frame.f, frame.a, frame.u)])
    axle = frame.base_rot.T @ (frame.mid - frame.base_pos)
    conventions = RobotConventions(
        model=str(path),
        body=prepared.body,
        wheel_joints=(frame.right, frame.left),
        wheel_order=frame.wheel_order,
        axis_sign=frame.signs,
        com_pitch_offset=params.com_pitch_offset,
        posture=dict(prepared.posture),
        axle_in_body=(float(axle[0]), float(axle[1]), float(axle[2])),
        upright_in_body=tuple(tuple(float(v) for v in row) for row in upright),
        suggested_sampling_period=suggested_sampling_period(params),
    )
    sources = {name: out.sources[name] for name in params.to_dict()}
    return ImportedRobot(params, conventions, sources, out.dropped + prepared.notes,
                         list(prepared.locked), prepared.axle, frame.centre_distance)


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

    Returns:
        The parameters (``wheel_distance`` is the track between the wheels' contact
        patches), the conventions, the source of every value, what was dropped, the
        locked joints and the axle's skew.

    Raises:
        RobotImportError: If an option or a value of the file is bad, or a value cannot
            be derived (the message names the field or the option that supplies it).
    """
    check_import_options(wheel_radius=wheel_radius, max_torque=max_torque,
                         max_motor_speed=max_motor_speed,
                         friction_coefficient=friction_coefficient)
    mujoco = _mujoco()
    path = Path(path)
    prepared = prepare_robot(path, wheels=wheels, body=body, posture=posture)
    model = prepared.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = Derivation()
    frame = read_axle_frame(model, data, prepared, path, out)
    derive_body(model, data, prepared, frame, path, out)
    derive_wheels(model, data, frame, path, wheel_radius, out)
    derive_surface(model, frame, path, friction_coefficient, out)
    derive_limits(model, prepared, frame, path, max_torque, max_motor_speed, out)
    return build_result(path, prepared, frame, out)
