"""Tests of the tuning from the robot (twip.tuning)."""

import dataclasses
import inspect
import math

import pytest

from twip import ConfigError, ParameterError, RobotParams
from twip.compensation import DisturbanceObserver, wrap_model_error
from twip.config_io import write_toml
from twip.controllers import LQRController, build_controller
from twip.disturbances import Push
from twip.metrics import RECOVERY_HOLD, RECOVERY_PITCH, RECOVERY_SPEED
from twip.mpc import MPCConfig
from twip.robot_import import suggested_sampling_period
from twip.scenarios import Scenario, get_scenario, push_scale, scale_push_forces
from twip.tuning import (
    IMPULSIVE_DURATION,
    MPC_FIELDS,
    Scales,
    Tuning,
    config_tuning,
    default_tuning,
    read_tuning_overrides,
)

#: A robot unlike the paper's in every scale (5.6 kg, L = 0.12 m, R = 0.04 m).
SMALL = RobotParams(body_mass=4.0, wheel_mass=0.8, axle_to_com=0.12, wheel_radius=0.04,
                    wheel_distance=0.2, max_torque=1.5, max_motor_speed=60.0)


def _observer_defaults() -> dict:
    signature = inspect.signature(DisturbanceObserver.__init__)
    return {name: signature.parameters[name].default
            for name in ("time_constant", "max_force", "max_torque", "lift_off_ticks")}


def test_the_papers_robot_gets_todays_values_bit_for_bit():
    """default_tuning(RobotParams()) is MPCConfig's, the observer's and metrics' defaults."""
    tuning = default_tuning(RobotParams())
    config = MPCConfig()
    settings = tuning.mpc_settings()  # the MPC's settings (a time constant 0 there: unset)
    for name in MPC_FIELDS:
        assert settings[name] == getattr(config, name), name
        assert type(settings[name]) is type(getattr(config, name)), name
    assert tuning.observer_settings() == _observer_defaults()
    assert tuning.recovery_thresholds() == {"pitch": RECOVERY_PITCH, "speed": RECOVERY_SPEED,
                                            "hold": RECOVERY_HOLD}
    assert (tuning.push_force_scale, tuning.push_duration_scale,
            tuning.push_lateral_scale) == (1.0, 1.0, 1.0)
    assert tuning == Tuning()


def test_another_robot_gets_the_papers_dimensionless_values():
    """Every value over the robot's own scales is the paper robot's over the paper's."""
    paper, small = default_tuning(RobotParams()), default_tuning(SMALL)
    sp, ss = Scales.of(RobotParams()), Scales.of(SMALL)
    state_scales = {
        "p": (sp.length, sp.length, 1, 1, sp.speed, sp.speed, 1 / sp.time, 1 / sp.time),
        "s": (ss.length, ss.length, 1, 1, ss.speed, ss.speed, 1 / ss.time, 1 / ss.time),
    }
    for qp, qs, xp, xs in zip(paper.state_weights, small.state_weights, state_scales["p"],
                              state_scales["s"], strict=True):
        assert qs * xs**2 == pytest.approx(qp * xp**2, rel=1e-12)
    assert small.state_weights != paper.state_weights
    pairs = [  # (value, its scale) on both robots
        ("torque_weight", lambda s: s.wheel_torque ** -2),
        ("load_split_weight", lambda s: s.force ** -2),
        ("pitch_gain_p", lambda s: 1 / s.length),
        ("pitch_gain_d", lambda s: 1 / s.speed),
        ("observer_time_constant", lambda s: s.time),
        ("observer_max_force", lambda s: s.force),
        ("observer_max_torque", lambda s: s.body_torque),
        ("recovery_speed", lambda s: s.speed),
        ("recovery_hold", lambda s: s.time),
    ]
    for name, scale in pairs:
        assert getattr(small, name) / scale(ss) == pytest.approx(
            getattr(paper, name) / scale(sp), rel=1e-12), name
        assert getattr(small, name) != getattr(paper, name), name
    assert small.recovery_pitch == paper.recovery_pitch
    assert small.push_force_scale == pytest.approx(SMALL.total_mass / RobotParams().total_mass)
    assert small.push_force_scale == push_scale(SMALL)
    assert small.push_duration_scale == pytest.approx(ss.time / sp.time)
    assert small.push_lateral_scale == pytest.approx(0.2 / 0.5)
    assert small.sampling_period == suggested_sampling_period(SMALL)
    # the look-ahead is 0.5 s in the paper robot's time, about 0.5 s x T/T_p here
    assert abs((small.horizon - 1) * small.sampling_period - 0.5 * ss.time / sp.time) <= (
        small.sampling_period / 2)


def test_overrides_replace_derived_values_and_bad_ones_are_refused():
    """A [tuning] override wins; an unknown key lists the valid ones; bad values name the field."""
    tuning = default_tuning(SMALL, {"pitch_gain_p": 0.7, "state_weights": [1.0] * 8})
    assert tuning.pitch_gain_p == 0.7 and tuning.state_weights == (1.0,) * 8
    assert tuning.pitch_gain_d == default_tuning(SMALL).pitch_gain_d
    with pytest.raises(ConfigError, match=r"pitch_gian_p.*valid keys are:.*pitch_gain_p"):
        default_tuning(SMALL, {"pitch_gian_p": 0.7})
    with pytest.raises(ParameterError, match=r"tuning\.observer_time_constant"):
        default_tuning(SMALL, {"observer_time_constant": 0.0})
    with pytest.raises(ParameterError, match=r"tuning\.state_weights"):
        default_tuning(SMALL, {"state_weights": [1.0] * 7})
    with pytest.raises(ParameterError, match=r"tuning\.horizon"):
        default_tuning(SMALL, {"horizon": 1})


def test_a_robot_toml_tuning_table_is_read_and_checked(tmp_path):
    """read_tuning_overrides returns the [tuning] table; unknown keys are refused."""
    path = tmp_path / "robot.toml"
    write_toml(path, {"robot": SMALL.to_dict(), "tuning": {"observer_time_constant": 0.2}})
    assert read_tuning_overrides(path) == {"observer_time_constant": 0.2}
    write_toml(path, {"robot": SMALL.to_dict()})
    assert read_tuning_overrides(path) == {}
    write_toml(path, {"robot": SMALL.to_dict(), "tuning": {"tau": 0.2}})
    with pytest.raises(ConfigError, match=r"tau.*valid keys are"):
        read_tuning_overrides(path)


def test_the_mpc_takes_the_robots_tuning_unless_a_setting_is_given():
    """build_controller('dmd-mpc', robot) uses its tuning; explicit settings win."""
    controller = build_controller("dmd-mpc", SMALL)
    expected = default_tuning(SMALL).mpc_settings()
    for name in MPC_FIELDS:
        assert getattr(controller.config, name) == expected[name], name
    controller = build_controller("dmd-mpc", SMALL, {"torque_weight": 0.1})
    assert controller.config.torque_weight == 0.1
    assert controller.config.pitch_gain_p == expected["pitch_gain_p"]


def test_a_scenarios_tuning_reaches_the_controller_and_survives_its_file(tmp_path):
    """Scenario.tuning overrides the MPC's settings and is written to / read from TOML."""
    scenario = get_scenario("station-keeping").replace(robot=SMALL.to_dict(),
                                                       tuning={"pitch_gain_d": 0.5})
    assert scenario.build_controller().config.pitch_gain_d == 0.5
    assert scenario.build_tuning().pitch_gain_d == 0.5
    path = tmp_path / "scenario.toml"
    scenario.to_toml(path)
    assert Scenario.from_toml(path).tuning == {"pitch_gain_d": 0.5}
    with pytest.raises(ConfigError, match="valid keys are"):
        scenario.replace(tuning={"gain": 1.0})
    assert config_tuning({"robot": SMALL.to_dict(), "scenario": scenario.to_dict()}
                         ) == default_tuning(SMALL, {"pitch_gain_d": 0.5})
    assert config_tuning({}) == Tuning()


def test_the_observer_takes_the_robots_time_constant():
    """wrap_model_error builds the observer with the tuning of its parameters."""
    wrapped = wrap_model_error(LQRController(SMALL), SMALL)
    expected = default_tuning(SMALL)
    assert isinstance(wrapped, DisturbanceObserver)
    assert wrapped.time_constant == expected.observer_time_constant
    assert wrapped.max_force == expected.observer_max_force
    custom = dataclasses.replace(expected, observer_time_constant=0.3)
    assert wrap_model_error(LQRController(SMALL), SMALL, tuning=custom).time_constant == 0.3


def test_impulsive_pushes_scale_their_duration_steady_ones_keep_it():
    """scale_push_forces scales short pushes' durations, forces and sideways offsets."""
    short = Push(start=1.0, duration=0.1, force=(120.0, 0.0, 0.0), point=(0.0, 0.03, 1.0))
    steady = Push(start=5.0, duration=4.0, force=(25.0, 0.0, 0.0), point=(0.0, 0.0, 1.0))
    assert short.duration <= IMPULSIVE_DURATION < steady.duration
    a, b = scale_push_forces((short, steady), 0.5, 0.4, 0.3)
    assert a.duration == pytest.approx(0.03) and a.start == 1.0
    assert a.force[0] == pytest.approx(60.0) and a.point[1] == pytest.approx(0.012)
    assert b.duration == 4.0 and b.force[0] == pytest.approx(12.5)
    assert math.isclose(a.point[2], 1.0)


def test_every_controller_built_directly_takes_the_robots_tuning():
    """DMDMPC(params), WholeBodyMPC(params) and the cvxpy MPC: the robot's tuning by default.

    The paper's robot keeps the paper's values exactly; another robot gets the same values
    as through the registry (build_controller), i.e. its own scales, not the paper's.
    """
    from twip.controllers.wholebody_mpc import WholeBodyMPC, WholeBodyMPCConfig
    from twip.mpc import DMDMPC
    from twip.tuning import WHOLEBODY_FIELDS, mpc_defaults, wholebody_defaults

    assert DMDMPC().config == MPCConfig() == DMDMPC(RobotParams()).config
    assert WholeBodyMPC().config == WholeBodyMPCConfig()
    small = DMDMPC(SMALL).config
    assert small == build_controller("dmd-mpc", SMALL).config
    assert small.to_dict() == MPCConfig.from_dict(mpc_defaults(SMALL)).to_dict()
    assert small.state_weights != MPCConfig().state_weights
    assert small.sampling_period == suggested_sampling_period(SMALL) < 0.1
    body = WholeBodyMPC(SMALL).config
    assert body == build_controller("wholebody-mpc", SMALL).config
    for name in WHOLEBODY_FIELDS:
        assert getattr(body, name) == wholebody_defaults(SMALL)[name] == getattr(small, name)
    # an explicit setting still wins through the registry
    assert build_controller("wholebody-mpc", SMALL, {"horizon": 9}).config.horizon == 9
    pytest.importorskip("cvxpy", reason="needs cvxpy: pip install 'twip-mpc[cvxpy]'")
    from twip.controllers.cvxpy_dmd import CvxpyDMDMPC

    cvx = CvxpyDMDMPC(SMALL).config
    assert cvx.state_weights == small.state_weights and cvx.horizon == small.horizon
    assert build_controller("dmd-mpc-cvxpy", SMALL).config.torque_weight == small.torque_weight
    assert CvxpyDMDMPC().config.state_weights == MPCConfig().state_weights
