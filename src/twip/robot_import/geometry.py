"""Mass properties and wheel geometry read from a compiled MuJoCo model.

All positions and directions are in world coordinates at the locked posture (the
model's kinematics in ``data``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import RobotImportError
from twip.robot_import.loading import mujoco_type_name, subtree

FloatArray = NDArray[np.float64]

#: Largest angle in [rad] between a wheel hinge axis and the axle (camber is refused).
AXIS_TOLERANCE: float = math.radians(1.0)
#: Points of a wheel's collision geometry within this fraction of the wheel radius of
#: its outermost point make its contact patch (the tread of a mesh tyre).
TREAD_FRACTION: float = 0.01


def composite(
    model: Any, data: Any, bodies: Sequence[int]
) -> tuple[float, FloatArray, FloatArray]:
    """Return mass in [kg], CoM (3,) in [m] and inertia (3, 3) in [kg·m²] about that CoM."""
    mass = float(sum(model.body_mass[b] for b in bodies))
    if mass <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = np.asarray(sum(model.body_mass[b] * data.xipos[b] for b in bodies), dtype=float) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        rot = data.ximat[b].reshape(3, 3)
        r = data.xipos[b] - com
        inertia += rot @ np.diag(model.body_inertia[b]) @ rot.T
        inertia += model.body_mass[b] * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


@dataclass
class WheelBody:
    """One wheel as the model has it: its bodies, mass properties, hinge and centre.

    Attributes:
        joint: Id of the wheel's hinge joint.
        bodies: Ids of the wheel's bodies (the hinge's child body and its subtree).
        mass: Mass in [kg].
        com: CoM (3,) in [m].
        inertia: Inertia (3, 3) about the CoM in [kg·m²].
        axis: Hinge axis (3,), a unit vector.
        centre: The wheel's centre (3,) in [m]: its CoM projected on the hinge axis line.
    """

    joint: int
    bodies: list[int]
    mass: float
    com: FloatArray
    inertia: FloatArray
    axis: FloatArray
    centre: FloatArray


def read_wheel(model: Any, data: Any, joint: int) -> WheelBody:
    """Return the wheel of hinge ``joint``."""
    bodies = subtree(model, int(model.jnt_bodyid[joint]))
    mass, com, inertia = composite(model, data, bodies)
    axis = data.xaxis[joint].copy()
    anchor = data.xanchor[joint].copy()
    centre = anchor + ((com - anchor) @ axis) * axis
    return WheelBody(joint, bodies, mass, com, inertia, axis, centre)


@dataclass(frozen=True)
class WheelContact:
    """Where a wheel's collision geometry touches a flat floor.

    Attributes:
        radius: Largest distance in [m] of the collision geometry from the axle line.
        axial: Position along the axle in [m] (from the axle midpoint, + left) of the
            contact patch's centre: the middle of the tread (the outermost points).
        where: The geoms that make the contact, in words.
    """

    radius: float
    axial: float
    where: str


def _geom_extent(model: Any, data: Any, g: int, centre: FloatArray, axis: FloatArray,
                 mid: FloatArray) -> tuple[float, float] | None:
    """Return (outer radius, axial position of the outer tread) of geom ``g``, or None."""
    pos = data.geom_xpos[g]
    rot = data.geom_xmat[g].reshape(3, 3)
    size = model.geom_size[g]
    kind = mujoco_type_name(model.geom_type[g])

    def radial(points: FloatArray) -> FloatArray:
        d = np.atleast_2d(points) - centre
        return np.linalg.norm(d - np.outer(d @ axis, axis), axis=1)

    def tread(points: FloatArray) -> tuple[float, float]:
        r = radial(points)
        outer = float(np.max(r))
        rim = (np.atleast_2d(points)[r >= outer * (1.0 - TREAD_FRACTION)] - mid) @ axis
        return outer, 0.5 * float(np.min(rim) + np.max(rim))

    if kind == "sphere":
        return float(radial(pos)[0]) + float(size[0]), float((pos - mid) @ axis)
    if kind in ("cylinder", "capsule"):
        if abs(rot[:, 2] @ axis) < math.cos(AXIS_TOLERANCE):
            raise RobotImportError(
                f"wheel geom {model.geom(g).name or g!r}: a {kind} whose axis is not the "
                "axle: fix the model or give --wheel-radius"
            )
        return float(radial(pos)[0]) + float(size[0]), float((pos - mid) @ axis)
    if kind in ("ellipsoid", "box"):
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return tread(pos + (corners * size) @ rot.T)
    if kind == "mesh":
        mesh = int(model.geom_dataid[g])
        start, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        return tread(pos + model.mesh_vert[start: start + count] @ rot.T)
    return None


def collision_geoms(model: Any, bodies: Sequence[int]) -> list[int]:
    """Return the ids of the geoms of ``bodies`` that collide (contype or conaffinity)."""
    chosen = set(bodies)
    return [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in chosen
            and (model.geom_contype[g] or model.geom_conaffinity[g])]


def wheel_contact(model: Any, data: Any, wheel: WheelBody, axis: FloatArray,
                  mid: FloatArray) -> WheelContact | None:
    """Return where ``wheel``'s collision geometry touches the floor, or None if it has none.

    The radius is the largest distance of the geometry from the axle line (through the
    wheel's centre along ``axis``); the contact patch is made of the geoms whose outer
    radius is within [`TREAD_FRACTION`][twip.robot_import.geometry.TREAD_FRACTION] of it,
    and its axial position is the middle of their treads, measured from ``mid``.
    """
    extents = []
    for g in collision_geoms(model, wheel.bodies):
        extent = _geom_extent(model, data, g, wheel.centre, axis, mid)
        if extent is not None:
            extents.append((extent[0], extent[1], g))
    if not extents:
        return None
    radius = max(e[0] for e in extents)
    patch = [e for e in extents if e[0] >= radius * (1.0 - TREAD_FRACTION)]
    names = ", ".join(
        f"collision {mujoco_type_name(model.geom_type[g])} {model.geom(g).name or '#' + str(g)}"
        for _, _, g in patch)
    return WheelContact(radius, float(np.mean([e[1] for e in patch])), names)
