"""Tests of the scenario definitions, their TOML files and running them."""

import dataclasses

import numpy as np
import pytest

from twip import ConfigError, ParameterError, RobotParams, ScenarioError
from twip.config_io import write_toml
from twip.metrics import build_summary
from twip.paths import PurePursuitReference
from twip.references import Body, CommandReference
from twip.scenarios import (
    SCENARIOS,
    PushSpec,
    ReferenceSpec,
    Scenario,
    build_run_config,
    get_scenario,
    register_scenario,
    run_scenario,
)

NAMES = ("station-keeping", "velocity-tracking", "path-following", "path-following-feedback")


def test_the_papers_scenarios_are_registered():
    """The four scenarios of Section IV are registered and described."""
    assert set(NAMES) <= set(SCENARIOS)
    for scenario in SCENARIOS.values():
        assert len(scenario.description) > 40
        assert scenario.controller == "dmd-mpc"


@pytest.mark.parametrize("name", NAMES)
def test_every_scenario_runs_with_lqr(name):
    """Each scenario runs 2 s end to end with the LQR, stays up, and summarizes."""
    scenario = get_scenario(name).with_overrides(controller="lqr", duration=2.0)
    run = run_scenario(scenario)
    assert len(run.log) == 200
    assert not run.log.fell
    assert np.all(np.isfinite(run.log["tau_r"]))
    summary = build_summary(run.log, run.pushes, build_run_config(run), scenario.seed,
                            scenario=name)
    metrics = summary["metrics"]
    assert metrics["max_abs_pitch"] < 1.0
    assert metrics["qp_failures"] == 0
    assert summary["controller"] == "lqr"
    if scenario.reference.uses_path:
        assert metrics["rms_path_error"] is not None


@pytest.mark.parametrize("name", NAMES)
def test_toml_round_trip(name, tmp_path):
    """A scenario saved to TOML loads back equal."""
    scenario = get_scenario(name).with_overrides(controller="lqr", solver=None, seed=3)
    # another name: a file named like a built-in scenario inherits its missing settings
    scenario = scenario.replace(name=f"{name}-copy", robot={"body_mass": 16.0},
                                controller_settings={"lqr": {"pitch_weight": 50.0}})
    scenario.to_toml(tmp_path / "scenario.toml")
    again = Scenario.from_toml(tmp_path / "scenario.toml")
    assert again == scenario
    assert again.robot == {"body_mass": 16.0}


def test_station_keeping_pushes():
    """Six 120 N, 100 ms pushes at the top, ±0.03 m sideways, then 25 N from 14 to 18 s."""
    scenario = get_scenario("station-keeping")
    params = scenario.build_params()
    pushes = scenario.build_pushes(params)
    short, constant = pushes[:6], pushes[6]
    assert [p.start for p in short] == [2.0, 4.0, 6.0, 8.0, 10.0, 12.0]
    for p in short:
        assert abs(p.force[0]) == 120.0 and p.duration == pytest.approx(0.1)
        assert abs(p.point[1]) <= 0.03
        assert p.point[2] == pytest.approx(2 * params.axle_to_com)
    assert constant.force == (25.0, 0.0, 0.0)
    assert (constant.start, constant.end) == (14.0, 18.0)
    assert scenario.initial_pitch == 0.1
    assert scenario.duration == 20.0


def test_random_pushes_follow_the_seed():
    """The same seed draws the same pushes; another seed draws others."""
    scenario = get_scenario("station-keeping")
    assert scenario.build_pushes() == scenario.build_pushes()
    other = scenario.replace(seed=1).build_pushes()
    assert other != scenario.build_pushes()
    signs = {
        np.sign(p.force[0]) for s in range(10) for p in scenario.replace(seed=s).build_pushes()
    }
    assert signs == {-1.0, 1.0}


def test_velocity_tracking_reference():
    """Steps of 0.45 m/s to 1.35 m/s, ramp down by 9 s, then −0.5 m/s with a yaw-rate triangle."""
    reference = get_scenario("velocity-tracking").build_reference()
    assert isinstance(reference, CommandReference)
    t = np.array([0.5, 2.0, 4.0, 6.0, 8.5, 10.0, 12.0, 15.0, 19.5])
    rows = reference.body_reference(t, np.zeros(9))
    np.testing.assert_allclose(rows[:, Body.DS], [0, 0.45, 0.9, 1.35, 0.675, 0, -0.5, -0.5, -0.5])
    np.testing.assert_allclose(rows[:, Body.DPSI], [0, 0, 0, 0, 0, 0, 0.125, 0.5, 0])


def test_path_scenarios_use_the_path():
    """The path scenarios build the open-loop and the pure-pursuit references."""
    assert isinstance(get_scenario("path-following").build_reference(), CommandReference)
    feedback = get_scenario("path-following-feedback").build_reference()  # relative positions
    assert isinstance(getattr(feedback, "generator", feedback), PurePursuitReference)
    assert get_scenario("path-following").build_path().radius == 1.43


def test_unknown_scenario_lists_choices():
    """An unknown scenario raises ScenarioError naming the valid ones."""
    with pytest.raises(ScenarioError, match="valid choices are: station-keeping"):
        get_scenario("dance")


def test_register_refuses_duplicates():
    """Registering a taken name raises ScenarioError."""
    with pytest.raises(ScenarioError, match="already registered"):
        register_scenario(get_scenario("station-keeping"))


def test_overrides():
    """Overrides change the controller, seed and duration and put the solver in the settings."""
    scenario = get_scenario("station-keeping").with_overrides(
        controller="dmd-mpc", seed=5, duration=3.0, solver="osqp"
    )
    assert (scenario.controller, scenario.seed, scenario.duration) == ("dmd-mpc", 5, 3.0)
    assert scenario.settings() == {"solver": "osqp"}
    assert scenario.disturbance_observer is True  # the scenario's own choice is kept
    with pytest.raises(ConfigError, match=r"valid choices are: .*dmd-mpc.*lqr"):
        scenario.with_overrides(controller="pid")


def test_robot_overrides_apply():
    """Robot overrides change the plant parameters; unknown ones raise ConfigError."""
    scenario = get_scenario("station-keeping").replace(robot={"motor_viscous_friction": 0.0})
    assert scenario.build_params() == RobotParams(motor_viscous_friction=0.0)
    with pytest.raises(ConfigError, match="unknown key"):
        scenario.replace(robot={"mass": 1.0}).build_params()


def test_run_config_reproduces_the_run(tmp_path):
    """A run's config.toml loads back to the same scenario, settings and robot."""
    scenario = get_scenario("station-keeping").with_overrides(controller="lqr", duration=0.5)
    run = run_scenario(scenario)
    write_toml(tmp_path / "config.toml", build_run_config(run))
    again = Scenario.from_toml(tmp_path / "config.toml")
    assert again.build_params() == run.params
    assert again.settings() == run.controller.config.to_dict()
    assert dataclasses.replace(again, robot={}, controller_settings={}) == dataclasses.replace(
        scenario, robot={}, controller_settings={}
    )
    rerun = run_scenario(again)
    np.testing.assert_array_equal(rerun.log["phi"], run.log["phi"])


@pytest.mark.parametrize(
    ("document", "match"),
    [
        ({"robot": {}}, "no \\[scenario\\] table"),
        ({"scenario": {"name": "x", "description": "", "duration": 1.0, "speed": 2}},
         "unknown key"),
        ({"scenario": {"name": "x", "description": ""}}, "duration"),
        ({"scenario": {"name": "x", "description": "", "duration": 1.0,
                       "reference": {"kind": "teleport"}}}, "reference.kind"),
    ],
)
def test_bad_scenario_files_raise(document, match, tmp_path):
    """Bad scenario files raise ConfigError or ParameterError saying what is wrong."""
    write_toml(tmp_path / "bad.toml", document)
    with pytest.raises((ConfigError, ParameterError), match=match):
        Scenario.from_toml(tmp_path / "bad.toml")


def test_invalid_push_spec_raises():
    """A push train with an unknown direction raises ParameterError."""
    with pytest.raises(ParameterError, match="direction"):
        PushSpec(times=(1.0,), force=10.0, duration=0.1, direction="sideways")


def test_reference_spec_round_trip():
    """A reference spec survives to_dict and from_dict."""
    spec = get_scenario("path-following-feedback").reference
    assert ReferenceSpec.from_dict(spec.to_dict()) == spec
