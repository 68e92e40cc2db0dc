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


def test_station_keeping_uses_the_absolute_reference_and_the_feedforward() -> None:
    """station-keeping's controller holds its station: absolute reference, friction feedforward."""
    scenario = get_scenario("station-keeping")
    settings = scenario.settings()
    # the position reference moves to ReferenceSpec when "perf" lands; either place counts
    reference = getattr(scenario.reference, "position_reference",
                        settings.get("position_reference"))
    assert reference == "absolute"
    assert scenario.build_controller().config.friction_feedforward is True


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
