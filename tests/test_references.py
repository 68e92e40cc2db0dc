"""Tests of twip.references: no reference generator assumes the paper's robot."""

from __future__ import annotations

import numpy as np
import pytest

from twip import ParameterError, RobotParams, TWIPPlant, make_state
from twip.closed_loop import run_closed_loop
from twip.controllers import build_controller
from twip.paths import ArcPath, PurePursuitReference, build_yaw_rate_reference
from twip.references import Body, CommandReference, Profile

#: A robot whose wheels are not the paper's (R = 0.08 m instead of 0.1 m).
SMALL_WHEELS = RobotParams(wheel_radius=0.08)


def test_a_reference_without_the_robot_is_refused() -> None:
    """CommandReference() and the old CommandReference(com_height=L) name what is missing."""
    with pytest.raises(ParameterError, match=r"com_height.*for_robot\(params\)"):
        CommandReference()
    with pytest.raises(ParameterError, match=r"wheel_radius.*R = 0\.1 m"):
        CommandReference(com_height=SMALL_WHEELS.axle_to_com)
    with pytest.raises(ParameterError, match=r"wheel_radius.*> 0"):
        CommandReference(com_height=0.5, wheel_radius=-0.1)
    with pytest.raises(ParameterError, match="params"):
        CommandReference.for_robot(0.5)  # type: ignore[arg-type]


def test_for_robot_takes_the_robots_length_and_radius() -> None:
    """for_robot uses L and R of the params: z_ref = L and s_ref starts at (4c) with R."""
    speed = Profile.constant(0.3)
    reference = CommandReference.for_robot(SMALL_WHEELS, speed, position_reference="relative")
    assert (reference.com_height, reference.wheel_radius) == (SMALL_WHEELS.axle_to_com, 0.08)
    state = make_state(0.1)
    state[4:6] = (2.0, 3.0)  # θ_r, θ_l
    out = reference.body_reference(np.array([0.0, 0.1, 0.2]), state)
    s_b = 0.5 * 0.08 * 5.0 + SMALL_WHEELS.axle_to_com * np.sin(0.1)
    assert out[0, Body.S] == pytest.approx(s_b)
    assert np.allclose(out[:, Body.Z], SMALL_WHEELS.axle_to_com)
    assert np.allclose(np.diff(out[:, Body.S]), 0.03)


def test_path_references_need_the_robot() -> None:
    """The path conversions take the robot too: no default L, no default R."""
    with pytest.raises(ParameterError, match="com_height"):
        PurePursuitReference(ArcPath())
    reference = build_yaw_rate_reference(ArcPath(), SMALL_WHEELS)
    assert reference.wheel_radius == 0.08
    with pytest.raises(ParameterError, match="params"):
        build_yaw_rate_reference(ArcPath(), 0.5)  # type: ignore[arg-type]


def _final_speed(reference: CommandReference) -> float:
    plant = TWIPPlant(SMALL_WHEELS, method="RK45-compiled")
    log = run_closed_loop(plant, build_controller("dmd-mpc", SMALL_WHEELS), reference, 5.0,
                          initial_state=make_state(0.05))
    assert not log.fell
    return float(np.mean(np.abs(log["v"][log["t"] > 4.0])))


def test_station_keeping_on_other_wheels_stays_put() -> None:
    """On R = 0.08 m the robot's own reference stands still; the paper's R made it drift."""
    right = _final_speed(CommandReference.for_robot(SMALL_WHEELS))
    wrong = _final_speed(CommandReference(com_height=SMALL_WHEELS.axle_to_com,
                                          wheel_radius=0.1))  # the old silent default
    assert right < 1e-3 < wrong
