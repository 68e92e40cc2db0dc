"""Tests of the whole-body linear MPC baseline :mod:`twip.controllers.wholebody_mpc`."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg

from twip.closed_loop import run_closed_loop
from twip.control import Controller
from twip.controllers.wholebody_mpc import (
    FullOrderLinearization,
    Reduced,
    WholeBodyMPC,
    WholeBodyMPCConfig,
    build_wholebody_mpc,
    compute_body_output,
    discretize_affine,
    matrix_exponential,
)
from twip.decomposition import measured_state
from twip.disturbances import Push
from twip.exceptions import ConfigError, ParameterError, ShapeError, SolverError
from twip.model import TWIPModel
from twip.mpc import MPCConfig
from twip.params import RobotParams
from twip.references import Body, CommandReference, command_reference_horizon
from twip.simulation import TWIPPlant, make_state

PARAMS = RobotParams()
L: float = PARAMS.axle_to_com  # [m]
REST = command_reference_horizon(0.0, 0.0, 6, 0.1, com_height=L)
#: A wheel speed the torque limit cannot bring within the motor-speed limit in Δt [rad/s].
RUNAWAY_WHEEL_SPEED: float = 100.0


def random_points(count: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded random reduced states (6,) and torques (2,) over the operating range."""
    rng = np.random.default_rng(seed)
    scale = np.array([0.6, 5.0, 5.0, 3.0, 30.0, 30.0])
    return [(rng.uniform(-1.0, 1.0, 6) * scale, rng.uniform(-12.0, 12.0, 2))
            for _ in range(count)]


@pytest.fixture(scope="module")
def push_log():
    """Closed loop at 100 Hz: released at φ = 0.1 rad, 120 N for 100 ms at the top at t = 2 s."""
    pushes = [Push((120.0, 0.0, 0.0), (0.0, 0.0, 2.0 * L), 2.0, 0.1)]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a fallback would warn
        return run_closed_loop(TWIPPlant(PARAMS), WholeBodyMPC(PARAMS),
                               CommandReference.for_robot(PARAMS), 5.0, pushes=pushes,
                               initial_state=make_state(0.1))


# --- the linearization -------------------------------------------------------------------------


def test_linearization_matches_model_at_upright():
    """At upright rest the analytic Jacobians equal TWIPModel.linearize (central differences)."""
    A, B, f = FullOrderLinearization(PARAMS).compute(np.zeros(6), np.zeros(2))
    A_ref, B_ref = TWIPModel(PARAMS).linearize()
    np.testing.assert_allclose(A, A_ref, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(B, B_ref, rtol=1e-7, atol=1e-7)
    np.testing.assert_array_equal(f, np.zeros(6))


@pytest.mark.parametrize(("x", "tau"), random_points(8))
def test_linearization_matches_finite_differences(x, tau):
    """At seeded random states and torques the Jacobians match central differences."""
    model = TWIPModel(PARAMS)
    A, B, f = FullOrderLinearization(PARAMS).compute(x, tau)
    A_ref, B_ref = model.linearize(x[:3], x[3:], tau)
    scale = max(1.0, float(np.max(np.abs(A_ref))))
    np.testing.assert_allclose(A, A_ref, atol=1e-7 * scale)
    np.testing.assert_allclose(B, B_ref, atol=1e-7)
    np.testing.assert_allclose(f[3:], model.accelerations(x[:3], x[3:], tau), rtol=1e-12,
                               atol=1e-12)


def test_discretization_is_exact_for_a_double_integrator():
    """The augmented expm gives the exact ZOH of a double integrator with a constant term."""
    dt = 0.1
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    A_d, B_d, c_d = discretize_affine(A, np.array([[0.0], [1.0]]), np.array([0.0, -9.81]), dt)
    np.testing.assert_allclose(A_d, [[1.0, dt], [0.0, 1.0]], atol=1e-14)
    np.testing.assert_allclose(B_d[:, 0], [dt * dt / 2, dt], atol=1e-14)
    np.testing.assert_allclose(c_d, [-9.81 * dt * dt / 2, -9.81 * dt], atol=1e-13)


@pytest.mark.parametrize(("x", "tau"), random_points(4, seed=1))
def test_body_output_is_exact_at_the_linearization_point(x, tau):
    """The linearized kinematics (4) give the measured body state (3) at x0, with a yaw offset."""
    del tau
    C, d = compute_body_output(PARAMS, x, yaw=0.7)
    body = measured_state(PARAMS, x[:3], x[3:], 0.7).body
    np.testing.assert_allclose(C @ x + d, body, atol=1e-12)


def test_prediction_at_rest_stays_put():
    """Upright at rest with the rest reference, the plan is zero torque and the prediction rest."""
    ctrl = WholeBodyMPC(PARAMS)
    tau = ctrl.step(np.zeros(3), np.zeros(3), REST)
    np.testing.assert_allclose(tau, 0.0, atol=1e-9)
    np.testing.assert_allclose(ctrl.last.states, 0.0, atol=1e-9)
    np.testing.assert_allclose(ctrl.last.body_states[:, Body.Z], L, atol=1e-12)


# --- closed loop -------------------------------------------------------------------------------


def test_balances_from_a_tilt(push_log):
    """Released at φ = 0.1 rad on the built-in plant, the pitch is below 1 mrad before the push."""
    t, phi = push_log["t"], push_log["phi"]
    window = (t >= 1.5) & (t < 2.0)
    assert np.max(np.abs(phi[window])) < 1e-3
    assert np.max(np.abs(push_log["v"][window])) < 1e-2


def test_recovers_a_120_newton_push_at_the_top(push_log):
    """A 120 N, 100 ms push at the top of the body is recovered within 3 s, with no fallback."""
    assert not push_log.fell
    t, phi, v = push_log["t"], push_log["phi"], push_log["v"]
    assert np.max(np.abs(phi[t > 2.0])) > 0.1  # the push did tilt the body
    late = t >= 4.5
    assert np.max(np.abs(phi[late])) < 5e-3
    assert np.max(np.abs(v[late])) < 5e-2
    assert np.all(push_log["qp_success"] == 1.0)
    assert not np.any(push_log["fallback"])


def test_torque_limits_hold_in_closed_loop(push_log):
    """The commanded torques never exceed ±τ_max, and the push saturates them."""
    tau = np.abs(np.concatenate([push_log["tau_r"], push_log["tau_l"]]))
    assert np.max(tau) <= PARAMS.max_torque + 1e-9
    assert np.max(tau) > PARAMS.max_torque - 1e-6


def test_plan_respects_torque_and_motor_speed_limits():
    """At a hard state the planned torques and the predicted motor speeds stay within limits."""
    ctrl = WholeBodyMPC(PARAMS)
    ctrl.step([0.3, 0.0, 0.0], [1.5, 28.0, 30.0], REST)
    assert ctrl.last.success
    assert np.max(np.abs(ctrl.last.inputs)) <= PARAMS.max_torque + 1e-7
    states = ctrl.last.states[1:]
    speeds = states[:, [Reduced.DTHETA_R, Reduced.DTHETA_L]] - states[:, [Reduced.DPHI]]
    assert np.max(np.abs(speeds)) <= PARAMS.max_motor_speed + 1e-6


def test_info_timings_are_positive(push_log):
    """Every tick reports positive build and solve times in µs, and the info record agrees."""
    assert np.all(push_log["build_time_us"] > 0.0)
    assert np.all(push_log["solve_time_us"] > 0.0)
    ctrl = WholeBodyMPC(PARAMS)
    ctrl.step([0.05, 0.0, 0.0], np.zeros(3), REST)
    info = ctrl.info
    assert info.build_time_us > 0.0 and info.solve_time_us > 0.0
    assert (info.status, info.success, info.fallback) == ("solved", True, False)


# --- interface ---------------------------------------------------------------------------------


def test_interface_matches_dmd_mpc():
    """The controller meets the Controller protocol and carries DMDMPC's descriptive attributes."""
    ctrl = WholeBodyMPC(PARAMS)
    assert isinstance(ctrl, Controller)
    assert (ctrl.name, ctrl.formulation, ctrl.solver_name) == ("wholebody-mpc", "condensed", "daqp")
    assert ctrl.control_period == pytest.approx(0.01)


def test_default_cost_matches_dmd_mpc():
    """The default horizon, periods, weights and pitch gains are the DMD-MPC's."""
    ours, theirs = WholeBodyMPCConfig().to_dict(), MPCConfig().to_dict()
    for key in ("horizon", "sampling_period", "control_period", "state_weights", "torque_weight",
                "pitch_gain_p", "pitch_gain_d", "pitch_reference", "fallback",
                "motor_speed_limit", "solver"):
        assert ours[key] == theirs[key], key


def test_config_round_trips_and_builds_from_settings():
    """to_dict/from_dict round-trip, and the registry factory takes a settings dict."""
    config = WholeBodyMPCConfig(horizon=8, pitch_reference_limit=0.3, solver="quadprog")
    assert WholeBodyMPCConfig.from_dict(config.to_dict()) == config
    ctrl = build_wholebody_mpc(PARAMS, {"horizon": 8, "torque_weight": 0.2})
    assert ctrl.config.horizon == 8 and ctrl.H.shape == (14, 14)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"horizon": 1}, "horizon = 1 is invalid"),
        ({"solver": "osqp"}, "a dense QP solver"),
        ({"state_weights": (1.0, 2.0)}, "8 finite numbers"),
        ({"torque_weight": 0.0}, "torque_weight = 0.0 is invalid"),
        ({"fallback": "far"}, "one of lqr, shifted-plan"),
        ({"sampling_period": 0.001}, "at least the control period"),
    ],
)
def test_config_rejects_bad_values(changes, match):
    """Invalid settings raise ParameterError naming the field and what it accepts."""
    with pytest.raises(ParameterError, match=match):
        WholeBodyMPCConfig(**changes)


def test_config_rejects_unknown_keys():
    """An unknown settings key raises ConfigError listing the valid keys."""
    with pytest.raises(ConfigError, match="unknown key"):
        WholeBodyMPCConfig.from_dict({"friction_cone": True})


@pytest.mark.parametrize(
    ("q", "dq", "x_ref", "yaw", "match"),
    [
        (np.zeros(2), np.zeros(3), REST, None, r"q = \[phi, theta_r, theta_l\] of shape \(2,\)"),
        (np.zeros(3), [0.0, np.nan, 0.0], REST, None, "holds NaN or inf"),
        (np.zeros(3), np.zeros(3), REST[:4], None, r"does not match \(N, 8\) = \(6, 8\)"),
        (np.zeros(3), np.zeros(3), REST, np.inf, "yaw holds NaN or inf"),
    ],
)
def test_step_rejects_bad_input(q, dq, x_ref, yaw, match):
    """Wrong shapes, and in strict mode non-finite values, raise ShapeError."""
    with pytest.raises(ShapeError, match=match):
        WholeBodyMPC(PARAMS, WholeBodyMPCConfig(strict=True)).step(q, dq, x_ref, yaw)


def test_infeasible_qp_falls_back_to_the_previous_plan():
    """With the shifted-plan fallback a failed QP applies the previous plan's torque, flagged."""
    ctrl = WholeBodyMPC(PARAMS, WholeBodyMPCConfig(fallback="shifted-plan"))
    ctrl.step([0.05, 0.0, 0.0], np.zeros(3), REST)
    plan = ctrl.last.inputs.copy()
    with pytest.warns(RuntimeWarning, match="QP failed"):
        tau = ctrl.step(np.zeros(3), [0.0, RUNAWAY_WHEEL_SPEED, RUNAWAY_WHEEL_SPEED], REST)
    np.testing.assert_array_equal(tau, plan[0])
    assert ctrl.info.fallback and not ctrl.info.success
    assert ctrl.info.status == "infeasible" and ctrl.failure_count == 1
    ctrl.reset()
    assert ctrl.failure_count == 0 and ctrl.last.status == "not run"


def test_strict_mode_raises_on_an_infeasible_qp():
    """In strict mode a failed QP raises SolverError instead of falling back."""
    ctrl = WholeBodyMPC(PARAMS, WholeBodyMPCConfig(strict=True))
    with pytest.raises(SolverError, match="whole-body QP failed with status 'infeasible'"):
        ctrl.step(np.zeros(3), [0.0, RUNAWAY_WHEEL_SPEED, RUNAWAY_WHEEL_SPEED], REST)


def test_matrix_exponential_matches_scipy():
    """The Taylor scaling-and-squaring exponential equals scipy's expm on augmented blocks."""
    lin = FullOrderLinearization(PARAMS)
    for x, tau in random_points(6, seed=2):
        A, B, f = lin.compute(x, tau)
        block = np.zeros((9, 9))
        block[:6, :6], block[:6, 6:8], block[:6, 8] = A, B, f - A @ x - B @ tau
        expected = scipy.linalg.expm(0.1 * block)
        np.testing.assert_allclose(matrix_exponential(0.1 * block), expected,
                                   atol=1e-12 * np.max(np.abs(expected)))


def test_compiled_update_equals_plain_numpy():
    """The numba-compiled per-tick update gives the same QP as the same source in numpy."""
    compiled, plain = WholeBodyMPC(PARAMS), WholeBodyMPC(PARAMS, compiled=False)
    reference = command_reference_horizon(0.4, 0.2, 6, 0.1, com_height=L)
    for x, _ in random_points(3, seed=3):
        compiled.step(x[:3], x[3:], reference, 0.2)
        plain.step(x[:3], x[3:], reference, 0.2)
        for name in ("H", "g", "C", "lower", "upper", "X_free", "Gamma"):
            np.testing.assert_allclose(getattr(compiled, name), getattr(plain, name),
                                       rtol=1e-12, atol=1e-9, err_msg=name)
