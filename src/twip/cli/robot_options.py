"""Your own robot in ``twip run``: ``--robot``, ``--model`` and ``--no-push-scaling``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from twip.exceptions import ConfigError, TwipError
from twip.scenarios import Scenario


def add_robot_arguments(run: argparse.ArgumentParser) -> None:
    """Add ``--robot``, ``--model`` and ``--no-push-scaling`` to ``twip run``."""
    run.add_argument("--robot", metavar="FILE", type=Path,
                     help="robot parameters: a TOML file with a [robot] table, e.g. written "
                          "by twip import-robot")
    run.add_argument("--model", metavar="MODEL", type=Path,
                     help="simulate this URDF or MJCF robot model itself (needs --plant mujoco, "
                          "or --plant pybullet for a URDF)")
    run.add_argument("--no-push-scaling", action="store_true",
                     help="keep the scenario's push forces (by default they are scaled by the "
                          "robot's weight over the paper's robot's)")


def apply_robot_options(args: argparse.Namespace, scenario: Scenario, out: TextIO) -> Scenario:
    """Return the scenario with ``--robot``, ``--model`` and ``--no-push-scaling`` applied.

    ``--robot FILE`` sets every robot parameter. ``--model MODEL`` makes the MuJoCo plant
    (or, for a URDF, the PyBullet plant) simulate the model file itself; without
    ``--robot`` the parameters are imported from it (as ``twip import-robot`` would). The
    controller's and observer's settings follow the robot's scales
    ([`default_tuning`][twip.tuning.default_tuning]); a robot.toml's ``[tuning]`` table
    overrides any of them.

    Raises:
        ConfigError: If ``--model`` is given without the MuJoCo or PyBullet plant, or a file
            is bad.
    """
    from twip.params import RobotParams
    from twip.robot_import import RobotConventions, import_robot, read_conventions
    from twip.tuning import read_tuning_overrides

    robot = getattr(args, "robot", None)
    model = getattr(args, "model", None)
    if getattr(args, "no_push_scaling", False):
        scenario = scenario.replace(scale_pushes=False)
    conventions: RobotConventions | None = None
    if robot is not None:
        params = RobotParams.from_toml(robot)
        conventions = read_conventions(robot)
        scenario = scenario.replace(robot=params.to_dict())
        overrides = read_tuning_overrides(robot)
        if overrides:
            scenario = scenario.replace(tuning={**scenario.tuning, **overrides})
        out.write(f"robot: {robot} ({params.total_mass:.4g} kg)\n")
    if model is not None:
        if scenario.plant not in ("mujoco", "pybullet"):
            raise ConfigError(
                f"--model {str(model)!r} is simulated by MuJoCo or PyBullet, but the plant is "
                f"{scenario.plant!r}: add --plant mujoco (or --plant pybullet for a URDF)"
            )
        settings = dict(scenario.plant_settings.get(scenario.plant, {}))
        settings["model"] = str(model)
        if conventions is None:
            try:
                imported = import_robot(model)
            except ImportError as exc:
                raise ConfigError(str(exc)) from exc
            except TwipError as exc:
                raise ConfigError(
                    f"{exc} (twip run imports the model itself without --robot; run "
                    "twip import-robot with that option and pass --robot robot.toml)"
                ) from exc
            conventions = imported.conventions
            scenario = scenario.replace(robot=imported.params.to_dict())
            out.write(f"robot: parameters imported from {model} "
                      f"({imported.params.total_mass:.4g} kg; twip import-robot lists them)\n")
        settings.update(wheels=list(conventions.wheel_joints), body=conventions.body)
        if scenario.plant == "mujoco":  # PyBullet always uses the file's collision geometry
            settings.setdefault("contact", conventions.contact)
        if conventions.posture:
            settings["posture"] = dict(conventions.posture)
        plant_settings = {k: dict(v) for k, v in scenario.plant_settings.items()}
        plant_settings[scenario.plant] = settings
        scenario = scenario.replace(plant_settings=plant_settings)
    if conventions is not None and scenario.controller == "dmd-mpc":
        from twip.tuning import default_tuning

        tuning = default_tuning(scenario.build_params(), scenario.tuning)
        out.write(f"controller: sampling_period = {tuning.sampling_period:g} s, horizon = "
                  f"{tuning.horizon} (from the robot's scales: the paper's 0.1 s and N = 6 "
                  "scaled by sqrt(L/g); twip.tuning)\n")
    return scenario
