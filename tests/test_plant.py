"""Tests of the built-in plant :class:`twip.TWIPPlant`."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twip import (
    Observation,
    ParameterError,
    Plant,
    Push,
    RobotParams,
    ShapeError,
    State,
    TWIPModel,
    TWIPPlant,
    make_state,
)
from twip.disturbances import push_rows

PARAMS = RobotParams()
FRICTIONLESS = PARAMS.replace(
    motor_viscous_friction=0.0, rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0
)
PERIOD: float = 0.01  # [s]


def upright_yaw_inertia(p: RobotParams) -> float:
    """Return the yaw inertia in [kg·m²] of the upright robot, derived by hand.

    Body I_zz; each wheel centre at W/2 (m_w W²/4); each wheel turning about a diameter
    (I_wd); each wheel spinning at θ̇_j = ±W ψ̇/(2R) while the axle midpoint stands
    still (I_w W²/(4R²)).
    """
    return (
        p.body_inertia_zz
        + 2.0 * p.wheel_mass * (p.wheel_distance / 2.0) ** 2
        + 2.0 * p.wheel_diametral_inertia
        + 2.0 * p.wheel_inertia * (p.wheel_distance / (2.0 * p.wheel_radius)) ** 2
    )


def spinning_state(p: RobotParams, yaw_rate: float) -> np.ndarray:
    """Return the upright state spinning on the spot at ``yaw_rate`` in [rad/s]."""
    wheel_rate = yaw_rate * p.wheel_distance / (2.0 * p.wheel_radius)
    return make_state(0.0, dtheta=(wheel_rate, -wheel_rate))


def run(plant: TWIPPlant, steps: int, tau=(0.0, 0.0), pushes=()) -> Observation:
    """Step the plant ``steps`` control periods and return the last observation."""
    observation = plant.observe()
    for _ in range(steps):
        observation = plant.step(tau, PERIOD, pushes)
    return observation


# --- pushes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("start", [0.015, 0.0137, 0.02])
def test_push_starting_mid_period_lasts_exactly_its_duration(start: float) -> None:
    """A 100 ms push starting mid-period (or on an edge) changes ψ̇ by exactly M·0.1/I_ψ.

    Upright and spinning on the spot, a lateral push at a forward offset d on the axle
    line (a couple M = d·f_y about the vertical axis) neither pitches nor drives the
    robot; the yaw angular momentum is then changed by the push alone (the ground
    forces act on the axle line), so Δψ̇ = M·duration/I_ψ and ψ grows by the exact
    piecewise-quadratic law. A push rounded to 90 or 110 ms would be 10 % off.
    """
    p = FRICTIONLESS
    yaw_rate, offset, lateral, duration = 0.3, 0.2, 40.0, 0.1
    plant = TWIPPlant(p, rtol=1e-11, atol=1e-12)
    plant.reset(spinning_state(p, yaw_rate))
    push = Push(force=(0.0, lateral, 0.0), point=(offset, 0.0, 0.0), start=start, duration=duration)
    observation = run(plant, 25, pushes=[push])
    end = observation.time
    assert end == pytest.approx(0.25)
    acceleration = offset * lateral / upright_yaw_inertia(p)
    model = plant.model
    final_rate = model.yaw_rate(observation.dq)
    assert final_rate - yaw_rate == pytest.approx(acceleration * duration, rel=1e-9)
    expected_psi = yaw_rate * end + acceleration * duration * (end - start - duration / 2.0)
    assert observation.psi == pytest.approx(expected_psi, rel=1e-9)
    # no pitching and no forward motion
    np.testing.assert_allclose(observation.state[[State.PHI, State.DPHI]], 0.0, atol=1e-12)
    assert model.forward_speed(observation.dq) == pytest.approx(0.0, abs=1e-12)


def test_push_matches_an_integration_aligned_to_its_edges() -> None:
    """Stepping a tilted, moving plant with a mid-period push equals one aligned integration."""
    start, duration = 0.015, 0.1
    push = Push(force=(60.0, -25.0, 10.0), point=(0.05, 0.03, 0.9), start=start, duration=duration)
    state0 = make_state(0.05, dphi=-0.2, dtheta=(3.0, 2.0))
    tau = np.array([0.8, -0.4])
    plant = TWIPPlant(PARAMS, rtol=1e-11, atol=1e-12)
    plant.reset(state0)
    observation = run(plant, 20, tau=tau, pushes=[push])

    model = TWIPModel(PARAMS)
    on = push_rows([push], start)
    off = np.empty((0, 6))
    state = state0
    segments = ((0.0, start, off), (start, start + duration, on), (start + duration, 0.2, off))
    for a, b, rows in segments:
        result = solve_ivp(
            model.state_derivative, (a, b), state, rtol=1e-11, atol=1e-12, args=(tau, rows)
        )
        state = result.y[:, -1]
    np.testing.assert_allclose(observation.state, state, rtol=1e-8, atol=1e-9)

    # the test discriminates: a push 10 ms shorter ends in a clearly different state
    short = Push(push.force, push.point, start, duration - PERIOD)
    plant.reset(state0)
    other = run(plant, 20, tau=tau, pushes=[short])
    assert np.max(np.abs(other.state - state)) > 1e-3


def test_ground_forces_at_the_end_of_a_step_include_the_active_push() -> None:
    """The observation's ground forces are the model's at the final state with the push."""
    push = Push(force=(0.0, 0.0, -50.0), point=(0.0, 0.0, 0.5), start=0.0, duration=1.0)
    plant = TWIPPlant(PARAMS)
    plant.reset(make_state(0.0))
    observation = plant.step([0.0, 0.0], PERIOD, [push])
    expected = plant.model.ground_forces(
        observation.q, observation.dq, observation.applied_torque, [push.force], [push.point]
    )
    np.testing.assert_allclose(observation.ground.normal, expected.normal)
    assert np.sum(observation.ground.normal) == pytest.approx(
        PARAMS.total_mass * PARAMS.gravity + 50.0, rel=1e-9
    )


# --- reset, observe, step -------------------------------------------------------------------------


def test_reset_and_observe() -> None:
    """Reset sets state and time; observe returns copies and does not advance time."""
    plant = TWIPPlant(PARAMS)
    state = make_state(0.1, x=1.0, y=2.0, psi=0.3, theta=(0.4, 0.5), dphi=0.2, dtheta=(1.0, 2.0))
    observation = plant.reset(state, time=2.5)
    assert plant.time == 2.5 and observation.time == 2.5
    np.testing.assert_array_equal(observation.state, state)
    np.testing.assert_array_equal(observation.applied_torque, 0.0)
    np.testing.assert_array_equal(observation.slip, 0.0)
    observation.state[:] = 99.0  # the plant keeps its own copy
    state[:] = 77.0
    again = plant.observe()
    assert again.time == 2.5
    assert again.state[State.X] == 1.0


def test_reset_at_rest_reports_static_ground_forces() -> None:
    """At rest upright each wheel carries half the weight and no tangential force."""
    observation = TWIPPlant(PARAMS).reset(make_state(0.0))
    np.testing.assert_allclose(observation.ground.normal, PARAMS.total_mass * PARAMS.gravity / 2)
    np.testing.assert_array_equal(observation.ground.tangential, 0.0)
    assert observation.ground.lateral == 0.0


def test_step_advances_time_and_follows_the_model() -> None:
    """A step integrates the model over the period and advances the time by it."""
    plant = TWIPPlant(PARAMS, rtol=1e-11, atol=1e-12)
    state0 = make_state(0.1, dphi=0.3, dtheta=(2.0, 1.0))
    plant.reset(state0, time=1.0)
    tau = np.array([1.0, 2.0])
    observation = plant.step(tau, 0.05)
    assert observation.time == pytest.approx(1.05)
    result = solve_ivp(
        plant.model.state_derivative,
        (0.0, 0.05),
        state0,
        rtol=1e-11,
        atol=1e-12,
        args=(tau, np.empty((0, 6))),
    )
    np.testing.assert_allclose(observation.state, result.y[:, -1], rtol=1e-8, atol=1e-10)
    np.testing.assert_array_equal(observation.applied_torque, tau)


def test_torques_saturate_at_the_motor_limit() -> None:
    """Torques beyond ±max_torque are clipped, and the motion is that of the clipped ones."""
    limit = PARAMS.max_torque
    state0 = make_state(0.05)
    saturating = TWIPPlant(PARAMS)
    saturating.reset(state0)
    clipped = saturating.step([3.0 * limit, -100.0], PERIOD)
    np.testing.assert_array_equal(clipped.applied_torque, [limit, -limit])
    reference = TWIPPlant(PARAMS, saturate=False)
    reference.reset(state0)
    expected = reference.step([limit, -limit], PERIOD)
    np.testing.assert_allclose(clipped.state, expected.state, rtol=1e-12, atol=1e-15)
    # torques within the limit pass unchanged
    within = saturating.step([0.5 * limit, -0.25 * limit], PERIOD)
    np.testing.assert_array_equal(within.applied_torque, [0.5 * limit, -0.25 * limit])


def test_saturation_can_be_disabled() -> None:
    """With saturate=False the plant applies torques beyond the limit."""
    plant = TWIPPlant(PARAMS, saturate=False)
    plant.reset(make_state(0.0))
    observation = plant.step([50.0, -50.0], PERIOD)
    np.testing.assert_array_equal(observation.applied_torque, [50.0, -50.0])


def test_observation_properties() -> None:
    """Observation exposes q, dq, phi, psi and position from its state."""
    state = make_state(0.1, x=1.0, y=-2.0, psi=0.3, theta=(0.4, 0.5), dphi=0.2, dtheta=(1.5, 2.5))
    observation = Observation(time=0.0, state=state)
    np.testing.assert_array_equal(observation.q, [0.1, 0.4, 0.5])
    np.testing.assert_array_equal(observation.dq, [0.2, 1.5, 2.5])
    assert observation.phi == 0.1 and isinstance(observation.phi, float)
    assert observation.psi == 0.3 and isinstance(observation.psi, float)
    np.testing.assert_array_equal(observation.position, [1.0, -2.0])
    assert observation.ground is None


def test_plant_satisfies_the_protocol() -> None:
    """TWIPPlant is a Plant (runtime-checkable protocol); a bare object is not."""
    assert isinstance(TWIPPlant(PARAMS), Plant)
    assert not isinstance(object(), Plant)


# --- errors -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "tau", [[1.0, 2.0, 3.0], [1.0], [[1.0, 2.0]], [np.nan, 0.0], [0.0, np.inf]]
)
def test_bad_torque_raises_shape_error(tau) -> None:
    """Torques that are not two finite numbers raise ShapeError."""
    plant = TWIPPlant(PARAMS)
    with pytest.raises(ShapeError, match=r"expected 2 finite numbers \[tau_r, tau_l\] in N·m"):
        plant.step(tau, PERIOD)
    assert plant.time == 0.0


@pytest.mark.parametrize(
    ("state", "match"),
    [
        (np.zeros(8), r"plant state of shape \(8,\) does not match the state size \(9,\)"),
        (np.zeros((9, 1)), r"plant state of shape \(9, 1\)"),
        (np.full(9, np.nan), "holds NaN or inf"),
    ],
)
def test_bad_state_raises_shape_error(state: np.ndarray, match: str) -> None:
    """A state that is not 9 finite numbers raises ShapeError on reset."""
    with pytest.raises(ShapeError, match=match):
        TWIPPlant(PARAMS).reset(state)


@pytest.mark.parametrize("duration", [0.0, -0.01, np.nan])
def test_non_positive_duration_raises_parameter_error(duration: float) -> None:
    """A step duration that is not > 0 raises ParameterError."""
    with pytest.raises(ParameterError, match=r"^duration = .* a step duration > 0 s"):
        TWIPPlant(PARAMS).step([0.0, 0.0], duration)


def test_non_positive_tolerance_raises_parameter_error() -> None:
    """Non-positive integrator tolerances raise ParameterError."""
    with pytest.raises(ParameterError, match="positive tolerances"):
        TWIPPlant(PARAMS, rtol=0.0)
    with pytest.raises(ParameterError, match="positive tolerances"):
        TWIPPlant(PARAMS, atol=-1.0)


def test_compiled_rk45_agrees_with_solve_ivp() -> None:
    """The compiled Dormand–Prince plant follows solve_ivp's RK45 to the tolerance, with pushes."""
    initial = make_state(0.1, dtheta=(2.0, 1.0), dphi=-0.3)
    push = Push((30.0, 5.0, -4.0), (0.02, 0.03, 1.0), 0.105, 0.1)
    plants = [TWIPPlant(method=m, rtol=1e-9, atol=1e-11) for m in ("RK45", "RK45-compiled")]
    reference = TWIPPlant(method="DOP853", rtol=1e-12, atol=1e-13)
    for plant in (*plants, reference):
        plant.reset(initial)
        for _ in range(50):
            plant.step([1.0, 0.5], 0.01, [push])
    exact = reference.observe().state
    for plant in plants:
        assert np.max(np.abs(plant.observe().state - exact)) < 1e-6
    assert np.max(np.abs(plants[0].observe().state - plants[1].observe().state)) < 1e-6
