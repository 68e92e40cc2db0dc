"""Bad input is refused before any work starts, with a TwipError naming field, value, range."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twip.cli import main
from twip.config_io import check_no_nan, check_tables
from twip.controllers import build_controller
from twip.disturbances import MAX_PUSH_FORCE, MAX_PUSH_LEVER, Push
from twip.exceptions import ConfigError, ParameterError, ShapeError, TwipError
from twip.mpc.config import MAX_HORIZON, MPCConfig
from twip.params import MIN_GRAVITY, RobotParams
from twip.references import CommandReference
from twip.scenarios import PushSpec, Scenario
from twip.sensors import SENSING_BOUNDS, SensorSettings
from twip.simulation import TWIPPlant
from twip.validation import MAX_STATE_MAGNITUDE, as_time, check_magnitude

PARAMS = RobotParams()


def scenario_file(tmp_path: Path, body: str, name: str = "station-keeping") -> Path:
    """Write a partial scenario file on the built-in scenario ``name``; return its path."""
    path = tmp_path / "scenario.toml"
    path.write_text(f'[scenario]\nname = "{name}"\n{body}')
    return path


# --- scenario files: [scenario.sensing] -------------------------------------------------------
@pytest.mark.parametrize(("key", "value"), [
    ("latency", "1e6"), ("imu_rate", "1e12"), ("gyro_noise_density", "1e6"),
    ("actuation_delay", "5.0"), ("accel_noise_density", "1e3"),
    ("gyro_bias_random_walk", "10.0"),
])
def test_scenario_file_refuses_sensing_beyond_its_bound(tmp_path: Path, key: str,
                                                        value: str) -> None:
    """A sensing value beyond its documented bound is refused when the file is read."""
    path = scenario_file(tmp_path, f"[scenario.sensing]\n{key} = {value}\n")
    bound, unit = SENSING_BOUNDS[key]
    with pytest.raises(ParameterError, match="^" + re.escape(
            f"sensing.{key} = {float(value)!r} is invalid: expected at most {bound:g} {unit}")):
        Scenario.from_toml(path)


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(sorted(SENSING_BOUNDS)), excess=st.floats(1.0, 1e300))
def test_sensor_settings_refuse_any_value_above_the_bound(key: str, excess: float) -> None:
    """Every bounded sensor setting refuses any finite value above its bound, naming it."""
    bound = SENSING_BOUNDS[key][0]
    value = bound * (1.0 + excess)
    with pytest.raises(ParameterError, match=rf"^sensing\.{key} = "):
        SensorSettings(**{key: value})


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(sorted(SENSING_BOUNDS)), fraction=st.floats(0.0, 1.0))
def test_sensor_settings_accept_values_up_to_the_bound(key: str, fraction: float) -> None:
    """Every value from 0 (a rate: just above) up to the bound itself is accepted."""
    bound = SENSING_BOUNDS[key][0]
    value = max(fraction * bound, 1e-9)
    assert getattr(SensorSettings(**{key: value}), key) == value


def test_initial_gyro_bias_beyond_full_scale_is_refused() -> None:
    """A gyroscope bias larger than the gyroscope's full scale is refused, naming both."""
    with pytest.raises(ParameterError, match=r"^sensing\.gyro_initial_bias = 100\.0 .*"
                                             r"at most gyro_range"):
        SensorSettings(gyro_initial_bias=100.0)


# --- scenario files: controller, robot, reference, plant, pushes -------------------------------
def test_scenario_file_refuses_a_horizon_beyond_the_limit_before_running(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A horizon = 1000 exits 2 naming the horizon and the limit; no output folder is made."""
    path = scenario_file(tmp_path, "[scenario.controller_settings.dmd-mpc]\nhorizon = 1000\n")
    out = tmp_path / "run"
    assert main(["run", "--config", str(path), "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"horizon = 1000 is invalid: expected an integer N in [2, {MAX_HORIZON}]" in err
    assert not out.exists()


@pytest.mark.parametrize("horizon", [MAX_HORIZON + 1, 1000, 10**6])
def test_mpc_config_refuses_horizons_beyond_the_limit(horizon: int) -> None:
    """MPCConfig refuses N > MAX_HORIZON (the first tick would take seconds to minutes)."""
    with pytest.raises(ParameterError, match=rf"^horizon = {horizon} is invalid"):
        MPCConfig(horizon=horizon)


def test_wholebody_settings_refuse_horizons_beyond_the_limit() -> None:
    """The whole-body MPC's settings share the limit (one check for both MPCs)."""
    with pytest.raises(ParameterError, match=rf"^horizon = {MAX_HORIZON + 1} is invalid"):
        build_controller("wholebody-mpc", PARAMS, {"horizon": MAX_HORIZON + 1})


@pytest.mark.parametrize("gravity", ["0", "-9.81", "1e-6"])
def test_scenario_file_refuses_gravity_below_the_floor(tmp_path: Path, gravity: str) -> None:
    """[scenario.robot] gravity below MIN_GRAVITY is refused, naming gravity and the floor."""
    path = scenario_file(tmp_path, f"[scenario.robot]\ngravity = {gravity}\n")
    with pytest.raises(ParameterError, match="^" + re.escape(
            f"gravity = {float(gravity)!r} is invalid: expected a gravitational acceleration "
            f">= {MIN_GRAVITY:g} m/s²")):
        Scenario.from_toml(path).build_params()


def test_robot_params_accept_the_gravity_floor() -> None:
    """The floor itself and the Moon's gravity are accepted."""
    assert RobotParams(gravity=MIN_GRAVITY).gravity == MIN_GRAVITY
    assert RobotParams(gravity=1.62).gravity == 1.62


def test_scenario_file_refuses_nan_in_a_profile_naming_where(tmp_path: Path) -> None:
    """forward_velocity values = [nan] names the key and index, not a Profile's repr."""
    path = scenario_file(
        tmp_path, "[scenario.reference.forward_velocity]\ntimes = [0.0, 1.0]\n"
                  "values = [0.0, nan]\n", name="velocity-tracking")
    with pytest.raises(ParameterError, match=re.escape(
            "scenario.reference.forward_velocity.values[1] = nan is invalid: expected a "
            "number (NaN is never a valid setting)")):
        Scenario.from_toml(path)


def test_record_from_a_mapping_refuses_nan_naming_the_table() -> None:
    """A NaN in a mapping given to from_dict is refused with the table's name."""
    with pytest.raises(ParameterError, match=r"^scenario\.pushes\.force = nan is invalid"):
        PushSpec.from_dict({"times": [1.0], "force": math.nan, "duration": 0.1})


@settings(max_examples=30, deadline=None)
@given(depth=st.integers(0, 3), index=st.integers(0, 4))
def test_check_no_nan_finds_a_nan_at_any_depth(depth: int, index: int) -> None:
    """check_no_nan names a NaN nested in tables and arrays by its dotted key and index."""
    values: list[object] = [0.0] * 5
    values[index] = math.nan
    document: object = values
    for level in range(depth):
        document = {f"k{level}": document}
    keys = [f"k{level}" for level in reversed(range(depth))] or ["x"]
    expected = ".".join(keys) + f"[{index}]"
    with pytest.raises(ParameterError, match=re.escape(f"{expected} = nan")):
        check_no_nan(document, "" if depth else "x")


def test_scenario_file_refuses_a_non_number_tolerance(tmp_path: Path) -> None:
    """plant_settings.builtin.rtol = 'x' is refused naming rtol, when the plant is built."""
    path = scenario_file(tmp_path, '[scenario.plant_settings.builtin]\nrtol = "x"\n')
    scenario = Scenario.from_toml(path)
    with pytest.raises(ParameterError, match=r"^rtol = 'x' is invalid: expected one of the "
                                             r"positive tolerances < 1"):
        scenario.build_plant()


@pytest.mark.parametrize("tolerance", [0.0, -1e-6, 1.0, math.inf, math.nan, True, "1e-6"])
def test_builtin_plant_refuses_bad_tolerances(tolerance: object) -> None:
    """Tolerances rtol and atol outside (0, 1), or not numbers, are refused by name."""
    for name in ("rtol", "atol"):
        with pytest.raises(ParameterError, match=rf"^{name} = "):
            TWIPPlant(PARAMS, **{name: tolerance})  # type: ignore[arg-type]


def test_scenario_file_refuses_plant_settings_that_are_not_tables(tmp_path: Path) -> None:
    """plant_settings = { mujoco = 5 } names the key and asks for a table."""
    path = scenario_file(tmp_path, "plant_settings = { mujoco = 5 }\n")
    with pytest.raises(ConfigError, match=re.escape(
            "scenario.plant_settings.mujoco = 5: expected a table of the plant's settings")):
        Scenario.from_toml(path)


@pytest.mark.parametrize("settings", [5, "lqr", [1, 2]])
def test_scenario_refuses_controller_settings_that_are_not_tables(settings: object) -> None:
    """controller_settings of a non-table, or with a non-table value, is a ConfigError."""
    scenario = Scenario.from_dict({"name": "x", "description": "", "duration": 1.0})
    with pytest.raises(ConfigError, match=r"^scenario\.controller_settings"):
        scenario.replace(controller_settings={"lqr": settings})
    with pytest.raises(ConfigError, match=r"^scenario\.controller_settings = "):
        scenario.replace(controller_settings=settings)


def test_check_tables_returns_plain_dicts() -> None:
    """A valid table of tables comes back as dicts of dicts, keys as strings."""
    assert check_tables({"a": {"x": 1}}, "t", "settings") == {"a": {"x": 1}}


def test_scenario_file_refuses_an_absurd_push_force(tmp_path: Path) -> None:
    """A push of 1e308 N is refused when the file is read, naming pushes.force and the bound."""
    path = scenario_file(tmp_path, "[[scenario.pushes]]\ntimes = [1.0]\nforce = 1e308\n"
                                   "duration = 0.1\n")
    with pytest.raises(ParameterError, match="^" + re.escape(
            f"pushes.force = 1e+308 is invalid: expected a force magnitude in "
            f"[0, {MAX_PUSH_FORCE:g}] N")):
        Scenario.from_toml(path)


@settings(max_examples=40, deadline=None)
@given(force=st.floats(MAX_PUSH_FORCE * (1 + 1e-9), 1e308),
       direction=st.sampled_from([(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, 0.0, 0.8)]))
def test_push_refuses_any_force_beyond_the_bound(force: float,
                                                 direction: tuple[float, float, float]) -> None:
    """Push refuses a force whose magnitude exceeds MAX_PUSH_FORCE, in any direction."""
    vector = tuple(force * d for d in direction)
    with pytest.raises(ParameterError, match=r"^Push\.force = .* at most 1e\+06 N"):
        Push(vector, (0.0, 0.0, 1.0), 0.0, 0.1)  # type: ignore[arg-type]


def test_push_accepts_the_bound_and_refuses_a_far_point() -> None:
    """A push of exactly MAX_PUSH_FORCE is accepted; a point beyond MAX_PUSH_LEVER is not."""
    assert Push((MAX_PUSH_FORCE, 0.0, 0.0), (0.0, 0.0, 1.0), 0.0, 0.1).force[0] == MAX_PUSH_FORCE
    with pytest.raises(ParameterError, match=r"^Push\.point = .* at most 100 m"):
        Push((1.0, 0.0, 0.0), (0.0, 0.0, 2 * MAX_PUSH_LEVER), 0.0, 0.1)


# --- API ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("time", [math.nan, math.inf, -math.inf, "0", None, 1j])
def test_plant_reset_refuses_a_non_finite_time(time: object) -> None:
    """TWIPPlant.reset(time=nan/inf/...) is refused naming the time; the plant is unchanged."""
    plant = TWIPPlant(PARAMS)
    plant.reset(np.zeros(9), time=2.0)
    with pytest.raises(ParameterError, match=r"^time = .* expected a finite time in \[s\]"):
        plant.reset(np.zeros(9), time=time)  # type: ignore[arg-type]
    assert plant.time == 2.0


@pytest.mark.parametrize("duration", [math.inf, math.nan, 0.0, -0.01, "0.01"])
def test_plant_step_refuses_a_non_finite_duration(duration: object) -> None:
    """TWIPPlant.step(duration=inf/...) is refused naming the duration."""
    plant = TWIPPlant(PARAMS)
    with pytest.raises(ParameterError, match=r"^duration = .* a step duration > 0 s \(finite\)"):
        plant.step([0.0, 0.0], duration)  # type: ignore[arg-type]
    assert plant.time == 0.0


@pytest.mark.parametrize("name", ["mujoco", "pybullet"])
@pytest.mark.parametrize("duration", [math.inf, math.nan, 0.0, "0.01"])
def test_engine_plants_refuse_what_the_builtin_plant_refuses(name: str, duration: object
                                                             ) -> None:
    """MuJoCo's and PyBullet's step share the built-in plant's check (inf used to pass)."""
    pytest.importorskip(name)
    from twip.plants import build_plant

    plant = build_plant(name, PARAMS, {})
    plant.reset(np.zeros(9))
    with pytest.raises(ParameterError, match=r"^duration = .* a step duration > 0 s \(finite\)"):
        plant.step([0.0, 0.0], duration)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"expected 2 numbers \[tau_r, tau_l\]"):
        plant.step(["a", "b"], 0.01)  # type: ignore[list-item]
    assert plant.time == 0.0


@settings(max_examples=50, deadline=None)
@given(value=st.floats(allow_nan=False, allow_infinity=False))
def test_as_time_accepts_every_finite_time(value: float) -> None:
    """as_time returns every finite float unchanged."""
    assert as_time(value, "time") == value


@pytest.mark.parametrize("size", [0, 3, 8, 10])
def test_lqr_refuses_an_observation_of_the_wrong_shape(size: int) -> None:
    """LQRController.control refuses a state that is not (9,), naming the expected shape."""
    controller = build_controller("lqr", PARAMS, {})
    observation = TWIPPlant(PARAMS).observe()
    bad = dataclasses.replace(observation, state=np.zeros(size))
    with pytest.raises(ShapeError, match=re.escape(
            f"observation.state of shape ({size},) does not match the plant state's shape (9,)")):
        controller.control(bad, CommandReference.for_robot(PARAMS))


@pytest.mark.parametrize("index", [3, 6, 7])
@pytest.mark.parametrize("magnitude", [MAX_STATE_MAGNITUDE * 10, 1e150, 1e300])
def test_wholebody_mpc_refuses_huge_finite_states(index: int, magnitude: float) -> None:
    """WholeBodyMPC.control refuses a huge finite state with a ShapeError (no OverflowError)."""
    controller = build_controller("wholebody-mpc", PARAMS, {})
    observation = TWIPPlant(PARAMS).observe()
    state = np.zeros(9)
    state[index] = magnitude
    with pytest.raises(ShapeError, match=r"holds .* in magnitude; expected finite entries of "
                                         r"at most 1e\+09"):
        controller.control(dataclasses.replace(observation, state=state),
                           CommandReference.for_robot(PARAMS))


def test_wholebody_mpc_refuses_every_huge_random_state() -> None:
    """States with every entry huge (they overflowed the QP's squares) are TwipErrors."""
    controller = build_controller("wholebody-mpc", PARAMS, {})
    observation = TWIPPlant(PARAMS).observe()
    reference = CommandReference.for_robot(PARAMS)
    rng = np.random.default_rng(0)
    for scale in (1e12, 1e150, 1e300):
        state = rng.uniform(-1.0, 1.0, 9) * scale
        with pytest.raises(TwipError):
            controller.control(dataclasses.replace(observation, state=state), reference)


def test_check_magnitude_leaves_nan_and_inf_to_the_caller() -> None:
    """Values holding NaN or inf pass check_magnitude (the MPC's fallback handles them)."""
    check_magnitude(np.array([np.nan, np.inf, -np.inf, 1.0]), "q")
    check_magnitude(np.array([np.nan, -2e9]), "q")
    check_magnitude(np.zeros(0), "q")
    with pytest.raises(ShapeError, match=r"^q holds 2e\+09"):
        check_magnitude(np.array([1.0, -2e9]), "q")


@pytest.mark.parametrize("solver", ["gurobi", "DAQP", "", "qpsolvers:nope"])
def test_mpc_config_refuses_unknown_solvers_listing_the_valid_ones(solver: str) -> None:
    """MPCConfig(solver=unknown) raises ConfigError naming the field, value and choices."""
    pytest.importorskip("qpsolvers")
    with pytest.raises(ConfigError, match=re.escape(f"solver = {solver!r} is invalid: ")) as info:
        MPCConfig(solver=solver)
    assert "daqp" in str(info.value)


@pytest.mark.parametrize("tau", [(0.5, -3.0), (12.0, -12.0), (12.5, 0.0), (-40.0, 40.0),
                                 (0.0, -0.0), (11.999999, -12.000001)])
def test_plant_step_torques_are_clipped_as_numpy_clips_them(tau: tuple[float, float]) -> None:
    """plant_step_inputs returns a fresh copy of the torques, clipped to ±max only if beyond."""
    from twip.validation import plant_step_inputs

    given = np.array(tau)
    torque, seconds = plant_step_inputs(given, 0.01, 12.0)
    np.testing.assert_array_equal(torque, np.clip(given, -12.0, 12.0))
    assert torque is not given and seconds == 0.01
    unclipped, _ = plant_step_inputs(tau, 0.01, None)
    np.testing.assert_array_equal(unclipped, given)
