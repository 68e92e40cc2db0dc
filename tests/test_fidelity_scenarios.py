"""Tests of the scenarios of issue 10: station keeping's settings and the incline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.scenarios import INCLINE_SLOPE, SCENARIOS, get_scenario, run_scenario


def test_incline_scenario_is_registered_on_a_5_degree_slope() -> None:
    """`incline` is in SCENARIOS; both plants get the 5° slope; it starts upright in the world."""
    scenario = get_scenario("incline")
    assert "incline" in SCENARIOS
    assert INCLINE_SLOPE == pytest.approx(math.radians(5.0))
    assert scenario.plant_settings["builtin"]["incline"] == INCLINE_SLOPE
    assert scenario.plant_settings["mujoco"]["incline"] == INCLINE_SLOPE
    assert scenario.initial_pitch == INCLINE_SLOPE
    assert scenario.build_plant().model.incline == INCLINE_SLOPE


def test_station_keeping_is_offset_free() -> None:
    """station-keeping wraps the disturbance observer; positions relative; no feedforward."""
    from twip.compensation import DisturbanceObserver

    scenario = get_scenario("station-keeping")
    assert scenario.disturbance_observer is True
    assert scenario.reference.position_reference == "relative"
    assert scenario.build_controller().config.friction_feedforward is False
    assert scenario.build_controller().config.disturbance_lean is True
    run = run_scenario(scenario.replace(duration=0.05))
    assert isinstance(run.controller, DisturbanceObserver)


def test_station_keeping_holds_its_ground_and_recovers_between_the_pushes() -> None:
    """Issue 10's bar on the built-in plant, motor friction and rolling resistance on.

    Every 120 N push is recovered (|φ| < 0.05 rad, |v| < 0.15 m/s) before the next one,
    and over the last second of the 25 N push the robot moves slower than 0.1 m/s,
    leaning against it; without the observer it rolls with the push.
    """
    from twip.metrics import recovery_times

    base = get_scenario("station-keeping").replace(
        plant_settings={"builtin": {"method": "RK45-compiled"}})
    assert base.build_params().motor_viscous_friction > 0.0
    speeds = {}
    for observer in (True, False):
        run = run_scenario(base.replace(disturbance_observer=observer))
        log = run.log
        assert not log.fell
        constant = max(run.pushes, key=lambda p: p.duration)
        last = (log["t"] >= constant.end - 1.0) & (log["t"] < constant.end)
        speeds[observer] = float(np.max(np.abs(log["v"][last])))
        if observer:
            recovered = [r for p, r in zip(run.pushes, recovery_times(log, run.pushes),
                                           strict=True) if p.duration < 1.0]
            assert len(recovered) == 6 and all(r is not None for r in recovered)
            assert np.mean(log["phi"][last]) < -0.3  # leaning against the push
    assert speeds[True] < 0.1 < speeds[False]


def test_incline_climbs_the_slope_on_the_builtin_plant() -> None:
    """Over the first 5 s of `incline` the robot catches itself and climbs at about 0.5 m/s."""
    scenario = get_scenario("incline").replace(
        duration=5.0, plant_settings={"builtin": {"incline": INCLINE_SLOPE,
                                                  "method": "RK45-compiled"}})
    log = run_scenario(scenario).log
    assert not log.fell
    climbing = (log["t"] >= 3.0) & (log["t"] <= 5.0)
    assert np.mean(log["v"][climbing]) == pytest.approx(0.5, abs=0.05)
    # the ground carries the weight's normal part: m g cos α in total
    params = scenario.build_params()
    total = log["n_r"][climbing] + log["n_l"][climbing]
    assert np.mean(total) == pytest.approx(
        params.total_mass * params.gravity * math.cos(INCLINE_SLOPE), rel=0.02)
