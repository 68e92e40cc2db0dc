"""What the imported plants share: the model's import with the caller's given values."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from twip.params import RobotParams
from twip.robot_import import ImportedRobot, import_robot


def import_plant_model(
    model: Path,
    params: RobotParams | None,
    *,
    wheels: Sequence[str] | None,
    body: str | None,
    posture: Mapping[str, float] | None,
) -> ImportedRobot:
    """Import a plant's model file, taking the values a file cannot state from ``params``.

    Args:
        model: The URDF or MJCF file.
        params: Parameters whose wheel radius [m], torque limit [N·m], motor-speed limit
            [rad/s] and friction coefficient replace the imported ones; None imports
            everything from the file.
        wheels: The two wheel joints, as
            [`import_robot`][twip.robot_import.derive.import_robot].
        body: The body link, as ``import_robot``.
        posture: The locked joints' values in [rad] or [m], as ``import_robot``.

    Returns:
        The importer's [`ImportedRobot`][twip.robot_import.conventions.ImportedRobot].
    """
    given = {}
    if params is not None:
        given = {"wheel_radius": params.wheel_radius, "max_torque": params.max_torque,
                 "max_motor_speed": params.max_motor_speed,
                 "friction_coefficient": params.friction_coefficient}
    return import_robot(model, wheels=wheels, body=body, posture=posture, **given)
