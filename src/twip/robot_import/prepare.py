"""Preparing a model for the import and the plant: the wheels found, the rest locked.

[`prepare_robot`][twip.robot_import.prepare_robot] runs the named steps
read file → find wheels → find body → locked joints → lock posture → wheel actuators →
strip the model → align the axle, each a function below.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twip.exceptions import RobotImportError
from twip.robot_import.axle import align_axle
from twip.robot_import.conventions import AxleAlignment
from twip.robot_import.loading import (
    _mujoco,
    ancestors,
    compile_spec,
    load_spec,
    set_relative_pose,
    subtree,
)


@dataclass
class PreparedRobot:
    """A model spec with its joints locked, and the ids the importer and the plant use.

    Attributes:
        spec: The ``mujoco.MjSpec``, locked and aligned.
        body: Name of the body (pendulum).
        wheels: The wheel hinge joint names as given (or found).
        raw_order: The wheel joint names in the model file's order.
        locked: Names of the locked joints.
        posture: Angle [rad] or position [m] of the locked joints given by the user.
        notes: What was removed from the model, in words.
        free_joint: The body's own free joint, if the model had one.
        actuators: Per wheel joint: (actuator name, gear, torque limit in [N·m]).
        axle: The skew of the wheel axes as measured, and whether it was corrected.
    """

    spec: Any
    body: str
    wheels: tuple[str, str]
    raw_order: tuple[str, str]
    locked: list[str]
    posture: dict[str, float]
    notes: list[str]
    free_joint: str | None
    actuators: dict[str, list[tuple[str, float, float]]]
    axle: AxleAlignment = field(default_factory=AxleAlignment)


def check_posture(posture: Mapping[str, float] | None) -> dict[str, float]:
    """Return the posture as ``{joint: float}``, refusing non-finite values before any work.

    Raises:
        RobotImportError: Naming the joint and the value (``--posture``).
    """
    out: dict[str, float] = {}
    for name, value in dict(posture or {}).items():
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        if isinstance(value, bool) or not math.isfinite(number):
            raise RobotImportError(
                f"posture {name}={value!r}: expected a finite angle in [rad] (hinge) or "
                "position in [m] (slide): fix --posture")
        out[str(name)] = number
    return out


def find_wheels(model: Any, path: Path, wheels: Sequence[str] | None
                ) -> tuple[list[str], tuple[str, str]]:
    """Return the two wheel joints (as given or found by name) and their file order."""
    mujoco = _mujoco()
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == hinge]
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
    chosen = [str(w) for w in wheels]
    if len(chosen) != 2 or chosen[0] == chosen[1]:
        raise RobotImportError(f"wheels = {chosen!r}: expected two different joint names")
    for w in chosen:
        if w not in names:
            raise RobotImportError(
                f"{path.name}: no joint {w!r} (joints: {', '.join(names) or 'none'}): fix --wheels"
            )
        if model.jnt_type[names.index(w)] != hinge:
            raise RobotImportError(
                f"{path.name}: wheel joint {w!r} is not a hinge (a URDF 'continuous' or "
                "'revolute' joint): fix --wheels"
            )
    raw = sorted(chosen, key=names.index)
    return chosen, (raw[0], raw[1])


def find_body(model: Any, path: Path, raw_order: tuple[str, str], body: str | None) -> int:
    """Return the id of the body (pendulum): given, or the root of the wheels' tree."""
    mujoco = _mujoco()
    wheel_bodies = [int(model.jnt_bodyid[model.joint(w).id]) for w in raw_order]
    chains = [ancestors(model, b)[1:] for b in wheel_bodies]  # strict ancestors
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
    name = model.body(body_id).name
    if not name:
        raise RobotImportError(f"{path.name}: the body has no name: give it one in the model file")
    if int(model.body_parentid[body_id]) != 0:
        raise RobotImportError(
            f"{path.name}: body {name!r} is not a child of the world: make it the root "
            "of the robot in the model file"
        )
    return int(body_id)


def find_locked_joints(model: Any, path: Path, body_id: int, wheels: Sequence[str]
                       ) -> tuple[str | None, list[str]]:
    """Return the body's free joint (or None) and the joints to lock (all others)."""
    mujoco = _mujoco()
    body_name = model.body(body_id).name
    tree = subtree(model, body_id)
    for other in range(1, model.nbody):
        if other not in tree and model.body_jntnum[other] > 0:
            raise RobotImportError(
                f"{path.name}: body {model.body(other).name!r} moves but is not part of the robot "
                f"{body_name!r}: remove it from the model file"
            )
    free_joint = None
    locked: list[str] = []
    for j in range(model.njnt):
        name = model.joint(j).name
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
    return free_joint, locked


def lock_posture(spec: Any, model: Any, path: Path, locked: Sequence[str],
                 posture: Mapping[str, float]) -> None:
    """Put every locked joint's child body at the posture (qpos0 + the given value)."""
    mujoco = _mujoco()
    for name in posture:
        if name not in locked:
            raise RobotImportError(
                f"posture names {name!r}, which is not a locked joint "
                f"(locked: {', '.join(locked) or 'none'}): fix --posture"
            )
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    for name, value in posture.items():
        j = model.joint(name).id
        if int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                          int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise RobotImportError(
                f"posture of {name!r}: only hinge and slide joints take a posture value"
            )
        data.qpos[model.jnt_qposadr[j]] = model.qpos0[model.jnt_qposadr[j]] + value
    mujoco.mj_kinematics(model, data)
    moved = {int(model.jnt_bodyid[model.joint(n).id]) for n in locked}
    for b in sorted(moved):
        set_relative_pose(spec, model, data, b, data.xpos[b], data.xquat[b], path,
                          "of a locked joint")


def wheel_actuators(model: Any, wheels: Sequence[str]
                    ) -> dict[str, list[tuple[str, float, float]]]:
    """Return per wheel joint its actuators' (name, gear, torque limit in [N·m])."""
    mujoco = _mujoco()
    actuators: dict[str, list[tuple[str, float, float]]] = {w: [] for w in wheels}
    for index in range(model.nu):
        if model.actuator_trntype[index] != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        target = model.joint(int(model.actuator_trnid[index, 0])).name
        if target in actuators:
            gear = float(model.actuator_gear[index, 0])
            limit = math.inf
            if model.actuator_ctrllimited[index]:
                limit = abs(gear) * float(np.max(np.abs(model.actuator_ctrlrange[index])))
            if model.actuator_forcelimited[index]:
                limit = min(limit, float(np.max(np.abs(model.actuator_forcerange[index]))))
            actuators[target].append((model.actuator(index).name, gear, limit))
    return actuators


def strip_model(spec: Any, locked: Sequence[str]) -> list[str]:
    """Remove actuators, sensors, keyframes, tendons, equalities and the locked joints."""
    notes: list[str] = []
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
    return notes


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
    equality constraints are removed too (they may refer to the removed joints). Wheel
    axes that are not quite coaxial are aligned (see
    [`align_axle`][twip.robot_import.axle.align_axle]).

    Args:
        path: URDF or MJCF file.
        wheels: The two wheel hinge joints, in any order; found by name ("wheel") if None.
        body: The body (pendulum); the root of the wheels' tree if None.
        posture: Angle [rad] or position [m] of locked joints; the others stay at qpos0.

    Raises:
        RobotImportError: If the wheels or the body cannot be found, the posture names
            a joint that is not locked or a non-finite value, or the wheel axes are
            further from coaxial than the tolerances.
    """
    path = Path(path)
    checked = check_posture(posture)
    spec = load_spec(path)
    model = compile_spec(spec, path)
    chosen, raw_order = find_wheels(model, path, wheels)
    body_id = find_body(model, path, raw_order, body)
    free_joint, locked = find_locked_joints(model, path, body_id, chosen)
    lock_posture(spec, model, path, locked, checked)
    actuators = wheel_actuators(model, chosen)
    notes = strip_model(spec, locked)
    compile_spec(spec, path, "the locked model of")
    alignment = align_axle(spec, path, raw_order, model.body(body_id).name)
    return PreparedRobot(
        spec=spec,
        body=model.body(body_id).name,
        wheels=(chosen[0], chosen[1]),
        raw_order=raw_order,
        locked=locked,
        posture=checked,
        notes=notes,
        free_joint=free_joint,
        actuators=actuators,
        axle=alignment,
    )
