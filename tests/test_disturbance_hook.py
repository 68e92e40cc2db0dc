"""DMDMPC.set_disturbance: an assumed constant wrench on the body, in both QP forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.disturbances import Push
from twip.exceptions import ParameterError
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import Body, CommandReference, command_reference_horizon
from twip.simulation import TWIPPlant, make_state

PARAMS = RobotParams()
L = PARAMS.axle_to_com


def cases(seed: int, count: int):
    """Seeded near-upright states with a moving reference."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-3, 3), rng.uniform(-3, 3)])
        dq = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-3, 3), rng.uniform(-3, 3)])
        yield q, dq, command_reference_horizon(rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3),
                                               6, 0.1, com_height=L)


@pytest.mark.parametrize("wrench", [(25.0, 0.0), (-40.0, 3.0), (0.0, -5.0)])
def test_condensed_and_sparse_agree_with_a_disturbance(wrench) -> None:
    """Condensed (DAQP) and sparse (PIQP) plans agree with a wrench, and the wrench matters."""
    condensed = DMDMPC(PARAMS, MPCConfig(solver="daqp"))
    sparse = DMDMPC(PARAMS, MPCConfig(solver="piqp"))
    plain = DMDMPC(PARAMS, MPCConfig(solver="daqp"))
    condensed.set_disturbance(*wrench)
    sparse.set_disturbance(*wrench)
    for q, dq, x_ref in cases(5, 8):
        tau_c = condensed.step(q, dq, x_ref)
        tau_s = sparse.step(q, dq, x_ref)
        assert condensed.last.success and sparse.last.success
        np.testing.assert_allclose(tau_c, tau_s, rtol=0, atol=2e-6)
        np.testing.assert_allclose(condensed.last.inputs, sparse.last.inputs, rtol=0, atol=1e-4)
        np.testing.assert_allclose(condensed.last.states, sparse.last.states, rtol=0, atol=1e-6)
        assert np.max(np.abs(plain.step(q, dq, x_ref) - tau_c)) > 1e-3


def test_prediction_carries_the_wrench() -> None:
    """The predicted body accelerations change by exactly F/m_b and T/I_yy per step."""
    ctrl = DMDMPC(PARAMS)
    F, T = 30.0, 2.0
    ctrl.set_disturbance(F, T)
    ctrl.step([0.02, 0.0, 0.0], [0.1, 0.3, 0.3], command_reference_horizon(0, 0, 6, 0.1,
                                                                          com_height=L))
    states, inputs = ctrl.last.states, ctrl.last.inputs
    acc = ctrl.model.acceleration_matrix(0.02)
    dt = ctrl.config.sampling_period
    for k in range(len(inputs)):
        a = (states[k + 1, Body.DS] - states[k, Body.DS]) / dt
        a_phi = (states[k + 1, Body.DPHI] - states[k, Body.DPHI]) / dt
        assert a == pytest.approx(acc[0] @ inputs[k] + F / PARAMS.body_mass, abs=1e-9)
        assert a_phi == pytest.approx(acc[3] @ inputs[k] + T / PARAMS.body_inertia_yy, abs=1e-9)


def test_bad_wrench_is_rejected() -> None:
    """A non-finite wrench raises ParameterError naming the argument."""
    with pytest.raises(ParameterError, match="torque"):
        DMDMPC(PARAMS).set_disturbance(0.0, math.nan)


def hold_a_constant_push(force: float, assumed: float) -> tuple[float, float, float, float]:
    """Hold a constant push at the body CoM (absolute positions); return the steady state.

    Returns (|v| [m/s], pitch φ [rad], pitch reference (19) at k = 1 [rad], spread of the
    predicted pitch over the horizon [rad]).
    """
    ctrl = DMDMPC(PARAMS)
    if assumed:  # not told (assumed 0): the plain design, (19) with no lean offset
        ctrl.set_disturbance(assumed, 0.0)
    plant = TWIPPlant(PARAMS, method="RK45-compiled")
    reference = CommandReference(com_height=L, wheel_radius=PARAMS.wheel_radius,
                                 position_reference="absolute")
    pushes = [Push((force, 0.0, 0.0), (0.0, 0.0, L), 0.0, 100.0)]
    obs = plant.reset(make_state(0.0))
    for _ in range(800):
        obs = plant.step(ctrl.control(obs, reference), ctrl.control_period, pushes)
    speed = 0.5 * PARAMS.wheel_radius * abs(obs.dq[1] + obs.dq[2])
    plan_phi = ctrl.last.body_states[:, Body.PHI]
    return speed, obs.phi, ctrl.last_pitch_reference, float(np.ptp(plan_phi))


def test_a_known_constant_push_is_held_without_a_steady_lean_error() -> None:
    """Told the 25 N push, the MPC stands still leaning as its plan and (19) expect."""
    speed, phi, phi_ref, spread = hold_a_constant_push(25.0, 25.0)
    assert speed < 1e-3 and phi < -0.05  # at rest, leaning against the push
    assert abs(phi - phi_ref) < 1e-3
    _, phi0, phi_ref0, spread0 = hold_a_constant_push(25.0, 0.0)
    assert abs(phi0 - phi_ref0) > 5e-3  # the unknown push leaves a lean error
    assert spread < 0.2 * spread0  # and a plan that expects the body to tip further


# --- the equilibrium lean of the offset-free target ---------------------------------------
@pytest.mark.parametrize("force", [-40.0, -10.0, 10.0, 25.0, 60.0])
def test_equilibrium_lean_is_a_rest_state_of_the_plant_model(force: float) -> None:
    """At φ_eq a pair of equal wheel torques keeps every coordinate of (2) at rest.

    Checked on the plant's full model (an independent implementation of the dynamics):
    the torque that stops the wheels also stops the pitch at φ_eq, and not 0.02 rad away.
    """
    from twip.model import TWIPModel
    from twip.mpc.controller import equilibrium_lean

    model = TWIPModel(PARAMS)
    phi_eq = equilibrium_lean(PARAMS, force, 0.0)
    assert np.sign(phi_eq) == -np.sign(force)  # leaning against the push

    def pitch_acceleration_at_rest(phi: float) -> float:
        def qdd(tau: float) -> np.ndarray:
            return model.accelerations([phi, 0.0, 0.0], [0.0, 0.0, 0.0], [tau, tau],
                                       [force, 0.0, 0.0], [0.0, 0.0, L])
        a0, a1 = qdd(0.0), qdd(1.0)
        tau = -a0[1] / (a1[1] - a0[1])  # the torque that holds the wheels (q̈ is affine in τ)
        held = qdd(tau)
        assert abs(held[1]) < 1e-9 and abs(held[2]) < 1e-9
        return float(held[0])

    assert abs(pitch_acceleration_at_rest(phi_eq)) < 1e-9
    assert abs(pitch_acceleration_at_rest(phi_eq + 0.02)) > 0.1


def test_equilibrium_lean_solves_the_moment_balance_with_a_torque() -> None:
    """m_b g L sin φ + F (R + L cos φ) + T = 0 at the returned lean, for forces and torques."""
    from twip.mpc.controller import equilibrium_lean

    p = PARAMS
    rng = np.random.default_rng(3)
    for _ in range(50):
        F, T = rng.uniform(-60, 60), rng.uniform(-20, 20)
        phi = equilibrium_lean(p, F, T)
        residual = (p.body_mass * p.gravity * L * math.sin(phi)
                    + F * (p.wheel_radius + L * math.cos(phi)) + T)
        assert abs(residual) < 1e-9
    assert equilibrium_lean(p, 0.0, 0.0) == 0.0


def hold_with_relative_positions(disturbance_lean: bool) -> tuple[float, float, float]:
    """A known 25 N push at the CoM, relative positions: return (|v| [m/s], φ, φ_eq)."""
    from twip.mpc.controller import equilibrium_lean

    ctrl = DMDMPC(PARAMS, MPCConfig(disturbance_lean=disturbance_lean))
    ctrl.set_disturbance(25.0, 0.0)
    plant = TWIPPlant(PARAMS, method="RK45-compiled")
    reference = CommandReference(com_height=L, wheel_radius=PARAMS.wheel_radius)
    pushes = [Push((25.0, 0.0, 0.0), (0.0, 0.0, L), 0.0, 100.0)]
    obs = plant.reset(make_state(0.0))
    for _ in range(800):
        obs = plant.step(ctrl.control(obs, reference), ctrl.control_period, pushes)
    speed = 0.5 * PARAMS.wheel_radius * abs(obs.dq[1] + obs.dq[2])
    return speed, obs.phi, equilibrium_lean(PARAMS, 25.0, 0.0)


def test_the_disturbance_lean_holds_a_known_push_without_position_memory() -> None:
    """With relative positions (19) has no position term: only the lean target stops the robot.

    With it the robot stands still at the equilibrium lean; without it, it rolls with the
    push, since (19) asks for a lean only in proportion to the speed.
    """
    speed, phi, phi_eq = hold_with_relative_positions(True)
    assert speed < 1e-3 and abs(phi - phi_eq) < 2e-3
    speed_off, _, _ = hold_with_relative_positions(False)
    assert speed_off > 0.1


def test_position_error_limit_bounds_the_position_term() -> None:
    """Far from the station (19) asks for k_p × limit, not k_p × error."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=5.0, com_height=L)
    at_rest = ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    plain = DMDMPC(PARAMS)
    plain.step(*at_rest, far)
    assert plain.last.pitch_reference[0] == pytest.approx(0.3 * 5.0)
    limited = DMDMPC(PARAMS, MPCConfig(position_error_limit=0.15))
    limited.step(*at_rest, far)
    np.testing.assert_allclose(limited.last.pitch_reference, 0.3 * 0.15, rtol=0, atol=1e-12)
    near = command_reference_horizon(0.0, 0.0, 6, 0.1, position=0.1, com_height=L)
    limited.step(*at_rest, near)
    assert limited.last.pitch_reference[0] == pytest.approx(0.3 * 0.1)  # inside: untouched
    for bad in (0.0, -1.0, math.inf, True):
        with pytest.raises(ParameterError, match="position_error_limit"):
            MPCConfig(position_error_limit=bad)


def test_the_whole_body_mpc_shares_the_position_error_limit() -> None:
    """The whole-body MPC's (19) comes from the same kernel and obeys the same limit."""
    from twip.controllers.wholebody_mpc import WholeBodyMPC, WholeBodyMPCConfig

    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=5.0, com_height=L)
    ctrl = WholeBodyMPC(PARAMS, WholeBodyMPCConfig(position_error_limit=0.15))
    ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert ctrl.last_pitch_reference == pytest.approx(0.3 * 0.15)
    with pytest.raises(ParameterError, match="position_error_limit"):
        WholeBodyMPCConfig(position_error_limit=-0.1)
