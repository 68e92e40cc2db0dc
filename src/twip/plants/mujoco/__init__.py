r"""The MuJoCo plant: the robot as a rigid multibody with soft wheel–ground contacts.

[`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant] implements the
[`twip.simulation.Plant`][twip.simulation.Plant] protocol on a MuJoCo
model generated from [`twip.params.RobotParams`][twip.params.RobotParams] by
[`build_mjcf`][twip.plants.mujoco.model.build_mjcf]. Unlike the
built-in [`twip.simulation.TWIPPlant`][twip.simulation.TWIPPlant], nothing here assumes rolling
without
slipping: the wheels touch the ground through frictional contacts, so the plant can
slip, lift a wheel and fall over, and it reports the contact forces and slip speeds
it actually sees.

The package has one module per concern:

* [`twip.plants.mujoco.model`][twip.plants.mujoco.model]: the MJCF assembly
  ([`build_mjcf`][twip.plants.mujoco.model.build_mjcf], the contact
  defaults, the names of the elements, the cameras);
* [`twip.plants.mujoco.plant`][twip.plants.mujoco.plant]:
  [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant], its stepping loop and its
  observation;
* [`twip.plants.mujoco.forces`][twip.plants.mujoco.forces] and
  [`twip.plants.mujoco.observation`][twip.plants.mujoco.observation]: the compiled
  kernels of a step (the wrenches of each substep, MuJoCo's C functions) and of the
  observation;
* [`twip.plants.mujoco.tick`][twip.plants.mujoco.tick]: a whole step in one compiled
  call (the substeps, the end-of-step forward and the observation);
* [`twip.plants.mujoco.render`][twip.plants.mujoco.render]:
  [`VideoRecorder`][twip.plants.mujoco.render.VideoRecorder],
  [`save_video`][twip.plants.mujoco.render.save_video] and the
  offscreen renderer ([`RenderError`][twip.plants.mujoco.render.RenderError]).

All public names are re-exported here, so ``from twip.plants.mujoco import MujocoPlant``
works as before. Without a display, importing this package selects EGL
(``MUJOCO_GL=egl``) unless ``MUJOCO_GL`` is already set (see
[`twip.plants.mujoco.render`][twip.plants.mujoco.render]).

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
    # ModuleNotFoundError (an ImportError): what pytest.importorskip and callers that
    # check for a missing optional package expect
    raise ModuleNotFoundError(
        'twip.plants.mujoco needs MuJoCo, which is not installed: pip install "twip-mpc[mujoco]"'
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
