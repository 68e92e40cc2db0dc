r"""The MuJoCo plant: the robot as a rigid multibody with soft wheel–ground contacts.

:class:`MujocoPlant` implements the :class:`twip.simulation.Plant` protocol on a MuJoCo
model generated from :class:`twip.params.RobotParams` by :func:`build_mjcf`. Unlike the
built-in :class:`twip.simulation.TWIPPlant`, nothing here assumes rolling without
slipping: the wheels touch the ground through frictional contacts, so the plant can
slip, lift a wheel and fall over, and it reports the contact forces and slip speeds
it actually sees.

The package has one module per concern:

* :mod:`twip.plants.mujoco.model`: the MJCF assembly (:func:`build_mjcf`, the contact
  defaults, the names of the elements, the cameras);
* :mod:`twip.plants.mujoco.plant`: :class:`MujocoPlant`, its stepping loop and its
  observation;
* :mod:`twip.plants.mujoco.render`: :class:`VideoRecorder`, :func:`save_video` and the
  offscreen renderer (:class:`RenderError`).

All public names are re-exported here, so ``from twip.plants.mujoco import MujocoPlant``
works as before. Without a display, importing this package selects EGL
(``MUJOCO_GL=egl``) unless ``MUJOCO_GL`` is already set (see
:mod:`twip.plants.mujoco.render`).

This is the only package of twip that imports MuJoCo.
"""

from __future__ import annotations

import os
import sys

if (
    "MUJOCO_GL" not in os.environ
    and sys.platform.startswith("linux")
    and not os.environ.get("DISPLAY")
    and not os.environ.get("WAYLAND_DISPLAY")
):
    # Headless Linux: MuJoCo's default (GLFW) needs a display; EGL renders offscreen.
    # MuJoCo reads this variable when it is first imported.
    os.environ["MUJOCO_GL"] = "egl"

try:
    import mujoco  # noqa: F401 - fail here, naming the extra, before the submodules
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        'twip.plants.mujoco needs MuJoCo, which is not installed: pip install "twip[mujoco]"'
    ) from exc


from twip.plants.mujoco.model import (
    BODY_NAME,
    CAMERA_NAME,
    CONTACT_GEOM_NAMES,  # noqa: F401 - public before the split, outside __all__
    DEFAULT_NOSLIP_ITERATIONS,
    DEFAULT_SOLIMP,
    FLOOR_NAME,  # noqa: F401 - public before the split, outside __all__
    HINGE_NAMES,  # noqa: F401 - public before the split, outside __all__
    INTEGRATORS,
    MIN_TIME_CONSTANT,
    SIDE_CAMERA_NAME,
    WHEEL_NAMES,  # noqa: F401 - public before the split, outside __all__
    WHEEL_THICKNESS,  # noqa: F401 - public before the split, outside __all__
    build_mjcf,
    default_solref,
)
from twip.plants.mujoco.plant import MujocoPlant
from twip.plants.mujoco.render import RenderError, VideoRecorder, save_video

# The public classes keep the package as their module (as before the split): their repr,
# pickles and twip.scenarios.plant_name see "twip.plants.mujoco".
for _cls in (MujocoPlant, RenderError, VideoRecorder):
    _cls.__module__ = __name__
del _cls

__all__ = [
    "BODY_NAME",
    "CAMERA_NAME",
    "DEFAULT_NOSLIP_ITERATIONS",
    "DEFAULT_SOLIMP",
    "INTEGRATORS",
    "MIN_TIME_CONSTANT",
    "SIDE_CAMERA_NAME",
    "MujocoPlant",
    "RenderError",
    "VideoRecorder",
    "build_mjcf",
    "default_solref",
    "save_video",
]
