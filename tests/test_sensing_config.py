"""Tests of the [scenario.sensing] table: recorded in config.toml, read back, validated."""

import pytest

from twip.controllers import build_controller
from twip.exceptions import ConfigError, ParameterError
from twip.robustness import scenario_sensing
from twip.scenarios import SCENARIOS, Scenario
from twip.sensors import SensorSettings


def test_sensing_table_round_trips_through_toml(tmp_path):
    """A scenario's sensing settings are written in full and read back equal."""
    scenario = SCENARIOS["station-keeping"].replace(
        sensing={"estimator": "kalman", "latency": 0.02, "encoder_counts": 1024})
    path = tmp_path / "config.toml"
    scenario.to_toml(path)
    assert "[scenario.sensing]" in path.read_text()
    back = Scenario.from_toml(path)
    assert back.build_sensor_settings() == SensorSettings(estimator="kalman", latency=0.02,
                                                          encoder_counts=1024)
    assert SCENARIOS["station-keeping"].to_dict().get("sensing") is None


def test_bad_sensing_table_raises():
    """Unknown keys and invalid values are refused when the scenario is built."""
    with pytest.raises(ConfigError, match="imu_speed"):
        SCENARIOS["station-keeping"].replace(sensing={"imu_speed": 1.0})
    with pytest.raises(ParameterError, match=r"sensing\.latency"):
        SCENARIOS["station-keeping"].replace(sensing={"latency": -1.0})


def test_scenario_sensing_builds_the_loop_options():
    """The table gives the estimator, the delay and the compensating wrapper."""
    scenario = SCENARIOS["station-keeping"].replace(
        sensing={"estimator": "complementary", "actuation_delay": 0.01,
                 "compensate_latency": True})
    params = scenario.build_params()
    sensing, delay, controller = scenario_sensing(scenario, params,
                                                  build_controller("lqr", params))
    assert sensing.method == "complementary" and delay == 0.01
    assert type(controller).__name__ == "LatencyCompensator"
    assert scenario_sensing(SCENARIOS["station-keeping"], params, controller)[0] is None


def test_run_scenario_uses_the_sensing_table():
    """A scenario with sensors runs on the estimate: measured and true pitch differ, slightly."""
    import numpy as np

    from twip.scenarios import run_scenario

    scenario = SCENARIOS["station-keeping"].replace(
        duration=1.0, controller="lqr",
        sensing={"estimator": "complementary", "actuation_delay": 0.01,
                 "compensate_latency": True})
    log = run_scenario(scenario).log
    error = np.abs(log["meas_phi"] - log["phi"])
    assert not log.fell
    assert 0.0 < np.max(error) < 0.05


def test_model_error_options_wrap_the_controller_and_round_trip(tmp_path):
    """The model-error options are recorded in config.toml and wrap the controller.

    observer_inertia_correction and sensing.estimate_wheel_radius give the wheel-radius
    correction outside the corrected observer.
    """
    from twip.compensation import DisturbanceObserver, WheelRadiusCorrection
    from twip.scenarios import run_scenario

    scenario = SCENARIOS["station-keeping"].replace(
        duration=0.5, observer_inertia_correction=True,
        sensing={"estimator": "complementary", "estimate_wheel_radius": True,
                 "actuation_delay": 0.01, "latency": 0.01, "compensate_latency": True})
    path = tmp_path / "config.toml"
    scenario.to_toml(path)
    back = Scenario.from_toml(path)
    assert back.observer_inertia_correction
    assert back.build_sensor_settings().estimate_wheel_radius
    run = run_scenario(back)
    assert isinstance(run.controller, WheelRadiusCorrection)
    assert run.controller.radius is run.sensing
    inner = run.controller.controller
    assert isinstance(inner, DisturbanceObserver) and inner.inertia_correction
    assert inner.delay == pytest.approx(0.02)  # the known delay: actuation + latency
    with pytest.raises(ParameterError, match="observer_inertia_correction"):
        SCENARIOS["station-keeping"].replace(disturbance_observer=False,
                                             observer_inertia_correction=True)
    with pytest.raises(ParameterError, match="estimate_wheel_radius"):
        SCENARIOS["station-keeping"].replace(sensing={"estimate_wheel_radius": "yes"})
