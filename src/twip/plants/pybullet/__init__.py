"""The PyBullet plant: the robot on a second physics engine the project did not write.

[`PybulletPlant`][twip.plants.pybullet.PybulletPlant] implements the
[`Plant`][twip.simulation.Plant] protocol on a PyBullet multibody built from
[`RobotParams`][twip.params.RobotParams]
([`build_robot`][twip.plants.pybullet.model.build_robot]), in the observation
conventions of the MuJoCo plant. The package has one module per concern:

* `twip.plants.pybullet.model`: the multibody and its physics settings;
* `twip.plants.pybullet.plant`: the plant, its stepping loop and its observation.

This is the only package of twip that imports PyBullet.
"""

from __future__ import annotations

try:
    import pybullet  # noqa: F401 - fail here, naming the extra, before the submodules
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ModuleNotFoundError(
        'twip.plants.pybullet needs PyBullet, which is not installed: '
        'pip install "twip-mpc[pybullet]"'
    ) from exc

from twip.plants.pybullet.model import (
    DEFAULT_SOLVER_ITERATIONS,
    DEFAULT_TIMESTEP,
    WHEEL_LINKS,
    RobotHandles,
    build_robot,
)
from twip.plants.pybullet.plant import PybulletPlant

PybulletPlant.__module__ = __name__

__all__ = [
    "DEFAULT_SOLVER_ITERATIONS",
    "DEFAULT_TIMESTEP",
    "WHEEL_LINKS",
    "PybulletPlant",
    "RobotHandles",
    "build_robot",
]
