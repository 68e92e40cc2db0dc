"""Tests of the LQR baseline controller and the controller registry."""

import numpy as np
import pytest

from twip import ConfigError, ParameterError, RobotParams, TWIPPlant, make_state
from twip.control import Controller
from twip.controllers import (
    CONTROLLERS,
    DEFAULT_CONTROLLER,
    LQRConfig,
    LQRController,
    build_controller,
)
from twip.controllers.lqr import discretize_zoh
from twip.references import CommandReference, Profile
from twip.simulation import Observation

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())


def _simulate(controller, reference, state, duration):
    plant = TWIPPlant(controller.params)
    observation = plant.reset(state)
    for _ in range(round(duration / controller.control_period)):
        tau = controller.control(observation, reference)
        observation = plant.step(tau, controller.control_period)
    return plant.model, observation


def test_implements_controller_protocol():
    """The LQR is a Controller named lqr at 100 Hz."""
    controller = LQRController()
    assert isinstance(controller, Controller)
    assert controller.name == "lqr"
    assert controller.control_period == pytest.approx(0.01)


def test_closed_loop_is_stable():
    """The discrete closed loop A_d − B_d K has all eigenvalues inside the unit circle."""
    controller = LQRController()
    closed = controller.A_d - controller.B_d @ controller.gain
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0


def test_zoh_matches_double_integrator():
    """ZOH of a double integrator gives the textbook A_d = [[1, T], [0, 1]], B_d = [T²/2, T]."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    A_d, B_d = discretize_zoh(A, B, 0.1)
    np.testing.assert_allclose(A_d, [[1.0, 0.1], [0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(B_d, [[0.005], [0.1]], atol=1e-12)


def test_reduced_state_from_wheel_angles():
    """The reduced state holds s = R/2 (θ_r + θ_l), the plant's yaw, the pitch and their rates."""
    controller = LQRController()
    state = make_state(0.05, psi=0.3, theta=(2.0, 1.0), dphi=0.1, dtheta=(3.0, 1.0))
    z = controller.reduced_state(Observation(time=0.0, state=state))
    R, W = 0.1, 0.5
    np.testing.assert_allclose(
        z, [R / 2 * 3.0, 0.3, 0.05, R / 2 * 4.0, R / W * 2.0, 0.1], atol=1e-12
    )


def test_balances_from_tilt():
    """Released at rest at φ = 0.1 rad, the robot is upright and still after 3 s."""
    controller = LQRController()
    model, observation = _simulate(controller, STILL, make_state(0.1), 3.0)
    assert abs(observation.phi) < 0.01
    assert abs(model.forward_speed(observation.dq)) < 0.05


def test_tracks_constant_velocity():
    """A 0.5 m/s command on absolute positions (integral action) is tracked within 2 cm/s."""
    controller = LQRController()
    reference = CommandReference.for_robot(RobotParams(), Profile.constant(0.5),
                                           position_reference="absolute")
    model, observation = _simulate(controller, reference, make_state(), 4.0)
    assert model.forward_speed(observation.dq) == pytest.approx(0.5, abs=0.02)


def test_torques_saturate():
    """A large error gives torques clipped at ±max_torque."""
    params = RobotParams()
    controller = LQRController(params)
    tau = controller.control(Observation(time=0.0, state=make_state(0.8)), STILL)
    assert np.all(np.abs(tau) <= params.max_torque)
    assert np.max(np.abs(tau)) == pytest.approx(params.max_torque)


def test_info_reports_success_without_qp():
    """The step report says n/a, success, and times the step."""
    controller = LQRController()
    controller.control(Observation(time=0.0, state=make_state(0.1)), STILL)
    assert controller.info.status == "n/a"
    assert controller.info.success
    assert controller.info.solve_time_us > 0.0


def test_config_rejects_unknown_key():
    """An unknown LQR setting raises ConfigError listing the valid keys."""
    with pytest.raises(ConfigError, match="valid keys are: control_period"):
        LQRConfig.from_dict({"horizon": 6})


def test_config_rejects_solver():
    """A solver setting is refused: the LQR solves no QP."""
    with pytest.raises(ConfigError, match="solves no QP"):
        LQRConfig.from_dict({"solver": "osqp"})


def test_config_rejects_negative_weight():
    """A negative weight raises ParameterError."""
    with pytest.raises(ParameterError, match="pitch_weight"):
        LQRConfig(pitch_weight=-1.0)


def test_registry_builds_lqr_with_settings():
    """build_controller('lqr') passes the settings to the LQR."""
    controller = build_controller("lqr", RobotParams(), {"pitch_weight": 50.0})
    assert isinstance(controller, LQRController)
    assert controller.config.pitch_weight == 50.0


def test_registry_unknown_name_lists_choices():
    """An unknown controller name raises ConfigError naming the valid choices."""
    with pytest.raises(ConfigError, match=r"valid choices are: .*dmd-mpc.*lqr"):
        build_controller("pid", RobotParams())


def test_default_controller_is_dmd_mpc():
    """dmd-mpc is registered and the default."""
    assert DEFAULT_CONTROLLER == "dmd-mpc"
    assert "dmd-mpc" in CONTROLLERS
