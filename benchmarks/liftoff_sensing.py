"""Lift-off experiment: perfect sensing versus ContactAwareSensing on an example robot.

A push that lifts the robot (an upward and forward force at the CoM height, larger than
the robot's weight, for a few tenths of a second) makes the wheels leave the floor. With
perfect sensing the controller reads the body's speed from wheels spinning in the air;
with :class:`twip.contact_sensing.ContactAwareSensing` it holds the last grounded
estimate. The script prints, for each, whether the robot fell, the lift-offs, the ticks
airborne after the first landing and the time the robot settled.

Usage (from the repository root; takes about a minute per robot on a shared machine)::

    python benchmarks/liftoff_sensing.py [biped|bot] [FX,FZ,DURATION]

FX, FZ are the push components in units of the robot's weight (default 0.2, 1.2) and
DURATION its length in [s] (default 0.4).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from twip.closed_loop import PerfectSensing, run_closed_loop
from twip.contact_sensing import ContactAwareSensing
from twip.controllers import DEFAULT_CONTROLLER
from twip.disturbances import Push
from twip.robot_import import import_robot
from twip.scenarios import get_scenario

ROBOTS = {
    "bot": (Path("examples/robots/balance-bot.xml"), {"max_motor_speed": 80.0}),
    "biped": (Path("examples/robots/wheeled-biped.urdf"), {}),
}


def main(name: str = "biped", push: str = "0.2,1.2,0.4", duration: float = 8.0) -> None:
    """Run the experiment on robot ``name`` and print one line per sensing."""
    model, options = ROBOTS[name]
    fx, fz, length = (float(v) for v in push.split(","))
    robot = import_robot(model, **options)
    p = robot.params
    scenario = get_scenario("station-keeping").replace(
        robot=p.to_dict(),
        plant="mujoco",
        plant_settings={"mujoco": {"model": str(model)}},
        controller_settings={
            DEFAULT_CONTROLLER: {"sampling_period": robot.conventions.suggested_sampling_period}
        },
        initial_pitch=0.0,
    )
    weight = p.total_mass * p.gravity
    lift = Push(
        force=(fx * weight, 0.0, fz * weight),
        point=(0.0, 0.0, p.axle_to_com),
        start=1.0,
        duration=length,
    )
    for label, sensing in (("perfect", PerfectSensing()), ("contact", ContactAwareSensing(p))):
        log = run_closed_loop(
            scenario.build_plant(),
            scenario.build_controller(),
            scenario.build_reference(),
            duration,
            pushes=(lift,),
            initial_state=scenario.initial_state(),
            sensing=sensing,
        )
        t = log["t"]
        airborne = np.any(np.c_[log["contact_r"], log["contact_l"]] < 0.5, axis=1)
        lift_offs = int(np.sum(np.diff(airborne.astype(int)) == 1))
        after = int(np.sum(airborne & (t > lift.start + length + 0.3)))
        moving = (np.abs(log["v"]) > 0.05) | (np.abs(log["dphi"]) > 0.2)
        settled = float(t[moving][-1]) if moving.any() else 0.0
        print(
            f"{name} {label:8s} fell={log.fell} (t={log.fall_time}) lift-offs={lift_offs} "
            f"airborne ticks={int(airborne.sum())} (after landing: {after}) "
            f"settled at {settled:.2f} s, max measured |v| {np.nanmax(np.abs(log['meas_v'])):.2f}"
            f" m/s (true {np.nanmax(np.abs(log['v'])):.2f})"
        )


if __name__ == "__main__":
    main(*sys.argv[1:3])
