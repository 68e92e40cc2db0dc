"""Plants behind the [`twip.simulation.Plant`][twip.simulation.Plant] protocol, by name.

[`PLANTS`][twip.plants.PLANTS] maps a name to a factory ``factory(params, settings) -> Plant``;
[`build_plant`][twip.plants.build_plant] looks a name up and builds it. ``"builtin"`` is
[`twip.simulation.TWIPPlant`][twip.simulation.TWIPPlant]; ``"mujoco"`` is
[`twip.plants.mujoco.MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant], imported only when asked
for, so that twip
works without MuJoCo; ``"pybullet"`` is
[`twip.plants.pybullet.PybulletPlant`][twip.plants.pybullet.plant.PybulletPlant],
likewise imported only when asked for. ``from twip.plants import MujocoPlant`` imports
it on demand.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from twip.exceptions import ConfigError
from twip.params import RobotParams
from twip.simulation import Plant, TWIPPlant

#: A plant factory: robot parameters and a settings dict (keyword arguments) in, a plant out.
PlantFactory = Callable[[RobotParams, dict[str, Any]], Plant]

#: Name of the plant used when none is given: the built-in full-order model.
DEFAULT_PLANT: str = "builtin"


def _build_builtin(params: RobotParams, settings: dict[str, Any]) -> Plant:
    return TWIPPlant(params, **settings)


def _build_mujoco(params: RobotParams, settings: dict[str, Any]) -> Plant:
    from twip.plants.mujoco import MujocoPlant  # raises ImportError naming the extra

    if "model" in settings:  # the user's robot model file (twip run --model)
        from twip.plants.mujoco.imported import ImportedMujocoPlant

        return ImportedMujocoPlant(params, **settings)
    return MujocoPlant(params, **settings)


def _build_pybullet(params: RobotParams, settings: dict[str, Any]) -> Plant:
    from twip.plants.pybullet import PybulletPlant  # raises ImportError naming the extra

    if "model" in settings:  # the user's URDF (twip run --plant pybullet --model)
        from twip.plants.pybullet.imported import ImportedPybulletPlant

        return ImportedPybulletPlant(params, **settings)
    return PybulletPlant(params, **settings)


#: Registered plants by name.
PLANTS: dict[str, PlantFactory] = {
    "builtin": _build_builtin,
    "mujoco": _build_mujoco,
    "pybullet": _build_pybullet,
}


def build_plant(name: str, params: RobotParams, settings: dict[str, Any] | None = None) -> Plant:
    """Return a new plant by name.

    Args:
        name: A key of [`PLANTS`][twip.plants.PLANTS].
        params: Robot parameters of the simulated robot.
        settings: Keyword arguments of the plant's constructor (``method``, ``rtol`` for
            ``"builtin"``; ``timestep``, ``integrator``, ``solref`` for ``"mujoco"``).

    Raises:
        ConfigError: If ``name`` is not registered (the message lists the valid names)
            or the settings are not arguments of that plant.
        ImportError: If the plant needs an optional package that is missing (the
            message names the ``pip install`` to run).
    """
    try:
        factory = PLANTS[name]
    except KeyError:
        raise ConfigError(
            f"unknown plant {name!r}; valid choices are: {', '.join(sorted(PLANTS))}"
        ) from None
    try:
        return factory(params, dict(settings or {}))
    except TypeError as exc:
        raise ConfigError(f"invalid settings for plant {name!r}: {exc}") from exc


def __getattr__(name: str) -> Any:
    """Import the MuJoCo plant's public names on first use."""
    if name in ("MujocoPlant", "VideoRecorder", "save_video", "RenderError"):
        from twip.plants import mujoco

        return getattr(mujoco, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_PLANT",
    "PLANTS",
    "PlantFactory",
    "build_plant",
]
