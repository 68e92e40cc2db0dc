"""Tests of the cvxpy baseline of the DMD-MPC, :mod:`twip.controllers.cvxpy_dmd`."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("cvxpy", reason='cvxpy is not installed: pip install "twip-mpc[cvxpy]"')

from twip.control import Controller
from twip.controllers.cvxpy_dmd import (
    CvxpyDMDMPC,
    CvxpyMPCConfig,
    build_cvxpy_dmd_mpc,
)
from twip.exceptions import ConfigError, ParameterError, ShapeError, SolverError
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import command_reference_horizon

PARAMS = RobotParams()
REST = command_reference_horizon(0.0, 0.0, 6, 0.1, com_height=PARAMS.axle_to_com)
#: Torque agreement with DMDMPC (DAQP, condensed) in [N·m].
TORQUE_TOLERANCE: float = 1e-4
#: A wheel speed the torque limit cannot bring within the motor-speed limit in Δt [rad/s].
RUNAWAY_WHEEL_SPEED: float = 100.0


def random_ticks(count: int, seed: int = 0):
    """Seeded random (q, dq, x_ref, yaw): tilts, rates, and forward and yaw-rate commands."""
    rng = np.random.default_rng(seed)
    ticks = []
    for _ in range(count):
        q = np.array([rng.uniform(-0.25, 0.25), *rng.uniform(-20.0, 20.0, 2)])
        dq = np.array([rng.uniform(-1.5, 1.5), *rng.uniform(-15.0, 15.0, 2)])
        x_ref = command_reference_horizon(rng.uniform(-1.0, 1.0), rng.uniform(-0.5, 0.5), 6, 0.1,
                                          position=rng.uniform(-1.0, 1.0),
                                          yaw=rng.uniform(-1.0, 1.0),
                                          com_height=PARAMS.axle_to_com)
        ticks.append((q, dq, x_ref, float(rng.uniform(-1.0, 1.0))))
    return ticks


@pytest.fixture(scope="module")
def controllers():
    """A cvxpy controller (Clarabel) and the package's DMD-MPC (DAQP, condensed)."""
    return CvxpyDMDMPC(PARAMS), DMDMPC(PARAMS)


@pytest.mark.parametrize(("q", "dq", "x_ref", "yaw"), random_ticks(10))
def test_agrees_with_dmd_mpc(controllers, q, dq, x_ref, yaw):
    """At seeded random states the torques equal DMDMPC's to 1e-4 N·m (same QP (24))."""
    ours, reference = controllers
    tau = ours.step(q, dq, x_ref, yaw)
    tau_ref = reference.step(q, dq, x_ref, yaw)
    assert ours.last.success and reference.last.success
    np.testing.assert_allclose(tau, tau_ref, atol=TORQUE_TOLERANCE, rtol=0.0)
    np.testing.assert_allclose(ours.last.pitch_reference, reference.last.pitch_reference)


@pytest.mark.parametrize("switches", [
    {"model": "matrices"},
    {"kinematics_form": "position"},
    {"couple_body_wheels": False, "friction_cone": False, "motor_speed_limit": False},
])
def test_both_cvxpy_models_agree_with_dmd_mpc(switches):
    """The equation-by-equation and the matrix models give DMDMPC's torques, per switch."""
    ours = CvxpyDMDMPC(PARAMS, CvxpyMPCConfig(**switches))
    reference = DMDMPC(PARAMS, MPCConfig(**{k: v for k, v in switches.items() if k != "model"}))
    for q, dq, x_ref, yaw in random_ticks(3, seed=7):
        tau = ours.step(q, dq, x_ref, yaw)
        assert ours.last.success
        np.testing.assert_allclose(tau, reference.step(q, dq, x_ref, yaw),
                                   atol=TORQUE_TOLERANCE, rtol=0.0)


def test_osqp_backend_agrees_on_a_tilt():
    """Dispatched to OSQP (tight tolerances, polished) the torques agree too."""
    config = CvxpyMPCConfig(solver="osqp", tolerance=1e-8)
    q, dq = np.array([0.08, 0.0, 0.0]), np.array([0.2, 1.0, 1.0])
    tau = CvxpyDMDMPC(PARAMS, config).step(q, dq, REST)
    np.testing.assert_allclose(tau, DMDMPC(PARAMS).step(q, dq, REST), atol=TORQUE_TOLERANCE)


def test_timings_are_positive_and_add_up(controllers):
    """Build and solve times are positive, and build = preparation + construction + compilation."""
    ctrl, _ = controllers
    ctrl.step([0.05, 0.0, 0.0], np.zeros(3), REST)
    last, info = ctrl.last, ctrl.info
    assert info.build_time_us > 0.0 and info.solve_time_us > 0.0
    assert last.compilation_time_us > 0.0 and last.solve_call_time_us > 0.0
    parts = last.prepare_time_us + last.construction_time_us + last.compilation_time_us
    assert info.build_time_us == pytest.approx(parts)
    assert info.solve_time_us == last.solver_time_us


def test_rebuilds_the_problem_every_step(controllers):
    """Each call builds new cvxpy variables and problem from the sparse QP's matrices."""
    ctrl, _ = controllers
    first, z1 = ctrl.build_problem()
    second, z2 = ctrl.build_problem()
    assert first is not second and z1.id != z2.id
    assert z1.shape == (ctrl.qp.size,)


def test_interface_matches_dmd_mpc(controllers):
    """The controller meets the Controller protocol and names its formulation and solver."""
    ctrl, _ = controllers
    assert isinstance(ctrl, Controller)
    assert (ctrl.name, ctrl.formulation, ctrl.solver_name) == (
        "dmd-mpc-cvxpy", "sparse", "cvxpy-clarabel")


def test_config_round_trips_and_builds_from_settings():
    """to_dict/from_dict round-trip, and the registry factory takes a settings dict."""
    config = CvxpyMPCConfig(solver="osqp", tolerance=1e-7, horizon=5)
    assert CvxpyMPCConfig.from_dict(config.to_dict()) == config
    ctrl = build_cvxpy_dmd_mpc(PARAMS, {"solver": "piqp", "torque_weight": 0.2})
    assert ctrl.solver_name == "cvxpy-piqp" and ctrl.config.torque_weight == 0.2
    with pytest.raises(ConfigError, match="unknown key"):
        build_cvxpy_dmd_mpc(PARAMS, {"backend": "osqp"})


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"solver": "daqp"}, "a solver cvxpy dispatches to"),
        ({"formulation": "condensed"}, "'sparse' or unset"),
        ({"tolerance": 0.0}, "tolerance = 0.0 is invalid"),
        ({"horizon": 1}, "horizon = 1 is invalid"),
    ],
)
def test_config_rejects_bad_values(changes, match):
    """Invalid settings raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=match):
        CvxpyMPCConfig(**changes)


def test_rejects_a_plain_mpc_config():
    """A plain MPCConfig (no cvxpy backend) is rejected with the fix in the message."""
    with pytest.raises(ParameterError, match="a CvxpyMPCConfig"):
        CvxpyDMDMPC(PARAMS, MPCConfig())  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("q", "dq", "x_ref", "match"),
    [
        (np.zeros(4), np.zeros(3), REST, r"q = \[phi, theta_r, theta_l\] of shape \(4,\)"),
        (np.zeros(3), [np.inf, 0.0, 0.0], REST, "holds NaN or inf"),
        (np.zeros(3), np.zeros(3), REST[:, :6], r"does not match \(N, 8\)"),
    ],
)
def test_step_rejects_bad_input(controllers, q, dq, x_ref, match):
    """Wrong shapes, and in strict mode non-finite values, raise ShapeError."""
    ctrl = CvxpyDMDMPC(PARAMS, CvxpyMPCConfig(strict=True))
    with pytest.raises(ShapeError, match=match):
        ctrl.step(q, dq, x_ref)


def test_infeasible_qp_falls_back_and_strict_mode_raises():
    """A failed QP falls back with a warning; in strict mode it raises SolverError."""
    runaway = [0.0, RUNAWAY_WHEEL_SPEED, RUNAWAY_WHEEL_SPEED]
    with pytest.warns(RuntimeWarning, match="QP failed"):
        ctrl = CvxpyDMDMPC(PARAMS, CvxpyMPCConfig(fallback="shifted-plan"))
        tau = ctrl.step(np.zeros(3), runaway, REST)
    assert ctrl.info.fallback and ctrl.failure_count == 1
    np.testing.assert_array_equal(tau, np.zeros(2))
    strict = CvxpyDMDMPC(PARAMS, CvxpyMPCConfig(strict=True))
    with pytest.raises(SolverError, match="QP failed with status 'infeasible'"):
        strict.step(np.zeros(3), runaway, REST)


def test_missing_cvxpy_names_the_install(monkeypatch):
    """Without cvxpy the constructor raises SolverError naming the pip install."""
    monkeypatch.setitem(sys.modules, "cvxpy", None)
    with pytest.raises(SolverError, match=r'pip install "twip-mpc\[cvxpy\]"'):
        CvxpyDMDMPC(PARAMS)
