"""Reading a robot model file and checking it before MuJoCo compiles it.

[`load_spec`][twip.robot_import.load_spec] reads a URDF or MJCF file with MuJoCo's own
parser (``mujoco.MjSpec``). Before compiling, it refuses what MuJoCo would refuse in its
own words, or not at all, naming the link (body), the field, the value and what is
expected: a file that is not a model (a TOML given by mistake), non-finite or negative
masses and inertias, and collision geometry of zero or negative size.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twip.exceptions import RobotImportError


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError(
            "importing a robot model needs MuJoCo, which is not installed: "
            'pip install "twip-mpc[mujoco]"'
        ) from exc
    return mujoco


def _read_model_text(path: Path) -> str:
    """Return the text of a model file, refusing what is not a URDF or MJCF file."""
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "does not exist"
        raise RobotImportError(
            f"robot model {str(path)!r} {what}: give a URDF or MJCF file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotImportError(f"robot model {str(path)!r} cannot be read as text: {exc}") from exc
    start = text.lstrip()[:1]
    if start != "<":
        hint = ""
        if path.suffix == ".toml" or re.search(r"^\s*\[[\w.]+\]\s*$", text, re.M):
            hint = (" It looks like a TOML file (a robot table?): import-robot reads the "
                    "robot's model file (.urdf or .xml) and writes the TOML; run a robot "
                    "TOML with twip run --robot FILE.toml")
        raise RobotImportError(
            f"robot model {str(path)!r} is not a URDF or MJCF file (XML starting with '<', "
            f"got {text.lstrip()[:20]!r}).{hint}")
    return text


def load_spec(path: str | Path) -> Any:
    """Return the ``mujoco.MjSpec`` of a URDF or MJCF file.

    A URDF is read with ``fusestatic="false"`` (MuJoCo would otherwise weld the base
    link, which has no joint, to the world) and its visual geometry discarded. The
    masses, inertias and collision sizes are checked before compiling
    ([`check_spec_values`][twip.robot_import.loading.check_spec_values]).

    Raises:
        RobotImportError: If the file is missing, is not a model file, holds a bad value
            (the message names the link, the field and what is expected), or MuJoCo
            cannot read it.
    """
    mujoco = _mujoco()
    path = Path(path)
    text = _read_model_text(path)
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
    except Exception as exc:  # MuJoCo raises ValueError with its parser's message
        raise RobotImportError(f"MuJoCo cannot read robot model {str(path)!r}: {exc}") from exc
    check_spec_values(spec, path)
    compile_spec(spec, path)
    return spec


def compile_spec(spec: Any, path: Path, what: str = "robot model") -> Any:
    """Compile ``spec``; MuJoCo's refusal becomes a RobotImportError naming the element."""
    try:
        return spec.compile()
    except Exception as exc:
        message = str(exc).replace("\n", " ")
        element = re.search(r"Element name '([^']*)'", message)
        name = element.group(1) if element else ""
        if name and "mass and inertia of moving bodies" in message:
            raise RobotImportError(
                f"{path.name}: link {name!r} moves (it has a joint) but its mass or inertia "
                "is 0: expected a mass > 0 kg and moments of inertia > 0 kg·m² in its "
                f"<inertial> (MuJoCo: {message})") from exc
        where = f" (element {name!r})" if name else ""
        raise RobotImportError(
            f"MuJoCo cannot compile {what} {str(path)!r}{where}: {message}"
        ) from exc


#: Names of the size fields of each collision geom type, as a URDF or MJCF writes them.
_SIZE_FIELDS: dict[str, tuple[str, ...]] = {
    "sphere": ("radius",),
    "capsule": ("radius", "half-length"),
    "cylinder": ("radius", "half-length (URDF: length / 2)"),
    "box": ("half-size x", "half-size y", "half-size z"),
    "ellipsoid": ("radius x", "radius y", "radius z"),
}


def check_spec_values(spec: Any, path: Path) -> None:
    """Refuse non-finite or negative masses and inertias and collision sizes <= 0.

    Raises:
        RobotImportError: Naming the link (body), the field, the value got and what is
            expected.
    """
    for body in spec.bodies[1:]:
        name = body.name or "(unnamed)"
        if not body.explicitinertial:
            continue
        mass = float(body.mass)
        if not (math.isfinite(mass) and mass >= 0.0):
            raise RobotImportError(
                f"{path.name}: link {name!r} has mass = {mass:g}: expected a finite mass "
                ">= 0 kg in its <inertial>")
        full = np.asarray(body.fullinertia, dtype=float)
        if np.all(np.isfinite(full)):
            matrix = np.array([[full[0], full[3], full[4]], [full[3], full[1], full[5]],
                               [full[4], full[5], full[2]]])
            labels = "ixx, iyy, izz, ixy, ixz, iyz"
        else:
            matrix = np.diag(np.asarray(body.inertia, dtype=float))
            labels = "diaginertia"
        if not np.all(np.isfinite(matrix)):
            raise RobotImportError(
                f"{path.name}: link {name!r} has a non-finite inertia ({labels} = "
                f"{matrix.tolist()}): expected finite numbers in kg·m²")
        eigen = np.linalg.eigvalsh(matrix)
        if eigen[0] < -1e-12 * max(1.0, float(np.max(np.abs(eigen)))):
            diagonal = ", ".join(f"{v:g}" for v in np.diag(matrix))
            raise RobotImportError(
                f"{path.name}: link {name!r} has an inertia with a negative principal moment "
                f"({eigen[0]:.4g} kg·m²; diagonal ixx, iyy, izz = {diagonal}): expected a "
                "positive semi-definite inertia (moments >= 0 kg·m²)")
    for geom in spec.geoms:
        _check_geom_size(mujoco_type_name(geom.type), geom, path)


def mujoco_type_name(kind: Any) -> str:
    """Return a geom type's short name (``"cylinder"``) from a ``mjtGeom`` value."""
    return str(_mujoco().mjtGeom(int(kind)).name)[len("mjGEOM_"):].lower()


def _check_geom_size(kind: str, geom: Any, path: Path) -> None:
    fields = _SIZE_FIELDS.get(kind)
    if fields is None:
        return
    size = np.asarray(geom.size, dtype=float)
    fromto = np.asarray(geom.fromto, dtype=float)
    if kind in ("capsule", "cylinder") and np.all(np.isfinite(fromto)):
        fields = fields[:1]  # the length comes from fromto
    owner = geom.parent.name if geom.parent is not None else ""
    for index, label in enumerate(fields):
        value = float(size[index])
        if not (math.isfinite(value) and value > 0.0):
            label_geom = f" {geom.name!r}" if geom.name else ""
            raise RobotImportError(
                f"{path.name}: link {owner or '(unnamed)'!r}: collision {kind}{label_geom} "
                f"{label} = {value:g} m: expected a finite size > 0 m")


def _is_urdf(text: str) -> bool:
    return (
        re.search(r"<robot\b", text) is not None and re.search(r"<mujoco\b[^>]*model", text) is None
    )


def urdf_limits(path: Path, joints: Sequence[str]) -> dict[str, dict[str, float]]:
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


def subtree(model: Any, root: int) -> list[int]:
    """Return the ids of body ``root`` and all its descendants."""
    ids = [root]
    for b in range(root + 1, model.nbody):
        parent = int(model.body_parentid[b])
        if parent in ids:
            ids.append(b)
    return ids


def ancestors(model: Any, body: int) -> list[int]:
    """Return ``body`` and its ancestors up to (not including) the world, innermost first."""
    out = []
    while body != 0:
        out.append(body)
        body = int(model.body_parentid[body])
    return out


def set_relative_pose(spec: Any, model: Any, data: Any, body: int, position: Any,
                      quaternion: Any, path: Path, role: str) -> None:
    """Set body ``body``'s pose in its parent's frame from a world pose (kinematics in data).

    Raises:
        RobotImportError: If the body is unnamed or inside a ``<frame>`` (``role`` says
            why it is moved).
    """
    mujoco = _mujoco()
    parent = int(model.body_parentid[body])
    rp = data.xmat[parent].reshape(3, 3)
    pos = rp.T @ (np.asarray(position) - data.xpos[parent])
    quat = np.zeros(4)
    conj = np.zeros(4)
    mujoco.mju_negQuat(conj, data.xquat[parent])
    mujoco.mju_mulQuat(quat, conj, np.asarray(quaternion, dtype=float))
    sbody = spec.body(model.body(body).name) if model.body(body).name else None
    if sbody is None or sbody.frame is not None:
        raise RobotImportError(
            f"{path.name}: body {model.body(body).name!r} ({role}) is unnamed or in a "
            "<frame>: name it / move it out of the frame in the model file"
        )
    sbody.pos = pos
    sbody.quat = quat
    sbody.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
