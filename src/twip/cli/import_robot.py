"""``twip import-robot MODEL``: derive the robot parameters from a URDF or MJCF file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, TextIO

from twip.exceptions import ConfigError


def add_import_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip import-robot`` and return its parser."""
    importer = commands.add_parser(
        "import-robot",
        help="derive the robot parameters from a URDF or MJCF model file",
        description="Read a URDF or MJCF model with MuJoCo, lock every joint but the two "
                    "wheels', derive every robot parameter and write a [robot] table.",
    )
    importer.add_argument("model", metavar="MODEL", type=Path, help="URDF or MJCF file")
    importer.add_argument("--out", metavar="FILE", type=Path, default=Path("robot.toml"),
                          help="TOML file to write (default robot.toml)")
    importer.add_argument("--wheels", metavar="RIGHT,LEFT",
                          help="the two wheel joints (default: the two hinges named *wheel*)")
    importer.add_argument("--body", metavar="NAME", help="the body (default: the wheels' root)")
    importer.add_argument("--posture", metavar="JOINT=VALUE,...",
                          help="lock these joints at these angles [rad] / positions [m] "
                               "(default: the model's zero posture)")
    importer.add_argument("--wheel-radius", metavar="M", type=float,
                          help="wheel radius (default: from the wheels' collision geometry)")
    importer.add_argument("--max-torque", metavar="N_M", type=float,
                          help="motor torque limit (default: the wheel actuators or joint limits)")
    importer.add_argument("--max-motor-speed", metavar="RAD_S", type=float,
                          help="motor speed limit (default: the URDF <limit velocity>)")
    importer.add_argument("--friction", metavar="MU", type=float,
                          help="wheel-ground friction (default: the wheels' geom friction)")
    return importer


def _import_options(args: argparse.Namespace) -> dict[str, Any]:
    posture: dict[str, float] = {}
    if args.posture:
        for item in args.posture.split(","):
            name, _, value = item.partition("=")
            try:
                posture[name.strip()] = float(value)
            except ValueError:
                raise ConfigError(
                    f"--posture {args.posture!r}: expected JOINT=VALUE,... with numbers"
                ) from None
    wheels = None
    if args.wheels:
        wheels = [w.strip() for w in args.wheels.split(",")]
        if len(wheels) != 2:
            raise ConfigError(f"--wheels {args.wheels!r}: expected RIGHT,LEFT (two joint names)")
    return dict(wheels=wheels, body=args.body, posture=posture or None,
                wheel_radius=args.wheel_radius, max_torque=args.max_torque,
                max_motor_speed=args.max_motor_speed, friction_coefficient=args.friction)


def command_import(args: argparse.Namespace, out: TextIO) -> int:
    """Import a robot model file, print every value with its source, write the TOML."""
    from twip.robot_import import check_output_path, import_robot

    check_output_path(args.out)  # a bad --out is refused before the import's work
    try:
        imported = import_robot(args.model, **_import_options(args))
    except ImportError as exc:
        raise ConfigError(str(exc)) from exc
    out.write(imported.report() + "\n")
    imported.to_toml(args.out)
    out.write(f"wrote {args.out} ([robot] and [robot_model]); run it with: twip run "
              f"station-keeping --robot {args.out} --plant mujoco --model {args.model}\n")
    return 0
