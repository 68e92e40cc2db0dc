"""Property tests of the full-order model :class:`twip.TWIPModel`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twip import RobotParams, ShapeError, State, TWIPModel, TWIPPlant, make_state
from twip.model import DQ_SLICE, Q_SLICE, push_array

PARAMS = RobotParams()
FRICTIONLESS = PARAMS.replace(
    motor_viscous_friction=0.0, rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0
)
#: Slope of the incline tests in [rad] (10°).
SLOPE = math.radians(10.0)
#: A tilted, pitching and turning state (θ̇_r ≠ θ̇_l).
TILTED_TURNING = make_state(0.3, psi=0.4, theta=(0.2, -0.1), dphi=0.5, dtheta=(6.0, 2.0))
#: Push of the power-balance test: force in [N] (heading frame), point in [m] (body).
PUSH_FORCE = np.array([20.0, -12.0, 8.0])
PUSH_POINT = np.array([0.05, 0.03, 0.9])


def random_states(seed: int, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return seeded random (q, dq), tilted and turning."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        q = np.array([rng.uniform(-1.0, 1.0), *rng.uniform(-3.0, 3.0, 2)])
        dq = np.array([rng.uniform(-2.0, 2.0), *rng.uniform(-15.0, 15.0, 2)])
        out.append((q, dq))
    return out


def kinetic_energy(model: TWIPModel, q: np.ndarray, dq: np.ndarray) -> float:
    """Return the kinetic energy: total energy minus its value at rest."""
    return model.energy(q, dq) - model.energy(q, np.zeros(3))


# --- energy and power ------------------------------------------------------------------------


def test_energy_is_conserved_without_torque_friction_or_push() -> None:
    """With τ = 0, b = 0 and no push the energy drifts < 1e-6 over 5 s (DOP853, 1e-12)."""
    model = TWIPModel(FRICTIONLESS)
    tau = np.zeros(2)
    solution = solve_ivp(
        model.state_derivative,
        (0.0, 5.0),
        TILTED_TURNING,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        args=(tau,),
        dense_output=True,
    )
    assert solution.success
    energy = [
        model.energy(state[Q_SLICE], state[DQ_SLICE])
        for state in solution.sol(np.linspace(0.0, 5.0, 201)).T
    ]
    drift = np.max(np.abs(np.array(energy) - energy[0])) / abs(energy[0])
    assert drift < 1e-6
    # the motion is not trivial: the robot falls and turns
    assert np.ptp(solution.y[State.PHI]) > 1.0
    assert np.ptp(solution.y[State.PSI]) > 1.0


@pytest.mark.parametrize(("q", "dq"), random_states(seed=1, count=8))
def test_power_is_the_rate_of_energy(q: np.ndarray, dq: np.ndarray) -> None:
    """dE/dt along the flow (central difference) equals TWIPModel.power at random states."""
    model = TWIPModel(PARAMS)
    tau = np.array([3.0, -1.5])
    ddq = model.accelerations(q, dq, tau, PUSH_FORCE, PUSH_POINT)
    h = 1e-5
    rate = (model.energy(q + h * dq, dq + h * ddq) - model.energy(q - h * dq, dq - h * ddq)) / (
        2.0 * h
    )
    power = model.power(q, dq, tau, PUSH_FORCE, PUSH_POINT)
    assert rate == pytest.approx(power, rel=1e-7, abs=1e-6)


def test_integrated_power_equals_energy_change() -> None:
    """E(t) − E(0) equals ∫ power dt with torques, friction and an offset push."""
    model = TWIPModel(PARAMS)
    tau = np.array([2.0, -0.7])
    pushes = push_array(PUSH_FORCE, PUSH_POINT, PARAMS.axle_to_com)

    def augmented(t: float, z: np.ndarray) -> np.ndarray:
        state = z[:-1]
        work = model.power(state[Q_SLICE], state[DQ_SLICE], tau, PUSH_FORCE, PUSH_POINT)
        return np.append(model.state_derivative(t, state, tau, pushes), work)

    z0 = np.append(TILTED_TURNING, 0.0)
    solution = solve_ivp(augmented, (0.0, 1.0), z0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert solution.success
    energy = np.array([model.energy(z[Q_SLICE], z[DQ_SLICE]) for z in solution.y[:-1].T])
    work = solution.y[-1]
    assert np.max(np.abs(energy - energy[0] - work)) < 1e-8 * np.max(np.abs(energy))
    assert np.max(np.abs(work)) > 10.0  # the inputs do a sizeable work


# --- symmetry ---------------------------------------------------------------------------------


def mirror_push(force: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the push mirrored through the sagittal plane."""
    return force * np.array([1.0, -1.0, 1.0]), point * np.array([1.0, -1.0, 1.0])


def mirror_state(state: np.ndarray) -> np.ndarray:
    """Return the full state mirrored through the sagittal plane (wheels swapped)."""
    return np.array(
        [
            state[State.X],
            -state[State.Y],
            -state[State.PSI],
            state[State.PHI],
            state[State.THETA_L],
            state[State.THETA_R],
            state[State.DPHI],
            state[State.DTHETA_L],
            state[State.DTHETA_R],
        ]
    )


@pytest.mark.parametrize(("q", "dq"), random_states(seed=2, count=6))
def test_left_right_mirror_symmetry(q: np.ndarray, dq: np.ndarray) -> None:
    """Swapping the wheels and negating lateral quantities mirrors the accelerations."""
    model = TWIPModel(PARAMS)
    tau = np.array([4.0, -2.5])
    force, point = PUSH_FORCE, PUSH_POINT
    m_force, m_point = mirror_push(force, point)
    swap = [0, 2, 1]
    ddq = model.accelerations(q, dq, tau, force, point)
    mirrored = model.accelerations(q[swap], dq[swap], tau[::-1], m_force, m_point)
    np.testing.assert_allclose(mirrored, ddq[swap], rtol=1e-13, atol=1e-12)

    ground = model.ground_forces(q, dq, tau, force, point)
    m_ground = model.ground_forces(q[swap], dq[swap], tau[::-1], m_force, m_point)
    np.testing.assert_allclose(m_ground.tangential, ground.tangential[::-1], rtol=1e-12)
    np.testing.assert_allclose(m_ground.normal, ground.normal[::-1], rtol=1e-12)
    assert m_ground.lateral == pytest.approx(-ground.lateral, rel=1e-12, abs=1e-12)


def test_mirror_symmetry_of_the_state_derivative() -> None:
    """The full state derivative commutes with the mirror (y, ψ negated, wheels swapped)."""
    model = TWIPModel(PARAMS)
    state = TILTED_TURNING.copy()
    state[State.X], state[State.Y] = 1.2, -0.4
    tau = np.array([1.0, 3.0])
    m_force, m_point = mirror_push(PUSH_FORCE, PUSH_POINT)
    pushes = np.array([[*PUSH_FORCE, *PUSH_POINT]])
    m_pushes = np.array([[*m_force, *m_point]])
    rate = model.state_derivative(0.0, state, tau, pushes)
    m_rate = model.state_derivative(0.0, mirror_state(state), tau[::-1], m_pushes)
    np.testing.assert_allclose(m_rate, mirror_state(rate), rtol=1e-13, atol=1e-12)


def test_straight_motion_keeps_the_heading() -> None:
    """Equal wheels, equal torques and a push on the centre plane never turn the robot."""
    model = TWIPModel(PARAMS)
    state = make_state(0.2, psi=0.7, theta=(0.3, 0.3), dphi=0.3, dtheta=(4.0, 4.0))
    tau = np.array([2.0, 2.0])
    pushes = np.array([[30.0, 0.0, -10.0, 0.1, 0.0, 0.8]])
    solution = solve_ivp(
        model.state_derivative, (0.0, 2.0), state, rtol=1e-10, atol=1e-12, args=(tau, pushes)
    )
    assert solution.success
    y = solution.y
    np.testing.assert_allclose(y[State.PSI], 0.7, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(y[State.THETA_R], y[State.THETA_L], rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(y[State.DTHETA_R], y[State.DTHETA_L], rtol=0.0, atol=1e-12)
    # the axle midpoint stays on the line through the start along the heading
    lateral = -math.sin(0.7) * y[State.X] + math.cos(0.7) * y[State.Y]
    np.testing.assert_allclose(lateral, 0.0, atol=1e-12)
    assert np.ptp(y[State.X]) > 0.1


# --- inertia matrix and linearization ------------------------------------------------------


@pytest.mark.parametrize(("q", "dq"), random_states(seed=3, count=5))
def test_mass_matrix_is_the_hessian_of_kinetic_energy(q: np.ndarray, dq: np.ndarray) -> None:
    """M(q) is symmetric positive definite and equals ∂²T/∂q̇² by finite differences."""
    model = TWIPModel(PARAMS)
    mass = model.mass_matrix(q[0])
    np.testing.assert_array_equal(mass, mass.T)
    assert np.min(np.linalg.eigvalsh(mass)) > 0.0
    h = 0.5  # T is quadratic in q̇: central differences are exact up to rounding
    hessian = np.zeros((3, 3))
    eye = np.eye(3)
    for i in range(3):
        for j in range(3):
            hessian[i, j] = (
                kinetic_energy(model, q, dq + h * eye[i] + h * eye[j])
                - kinetic_energy(model, q, dq + h * eye[i] - h * eye[j])
                - kinetic_energy(model, q, dq - h * eye[i] + h * eye[j])
                + kinetic_energy(model, q, dq - h * eye[i] - h * eye[j])
            ) / (4.0 * h * h)
    np.testing.assert_allclose(hessian, mass, rtol=1e-10, atol=1e-10 * np.max(mass))
    assert kinetic_energy(model, q, dq) == pytest.approx(0.5 * dq @ mass @ dq, rel=1e-12)


def hand_linear_model(p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    r"""Return (A, B) of the planar model linearized at upright, with yaw decoupled.

    Near upright, with s the forward position of the axle midpoint, to second order

    .. math::
        T = \tfrac12 m_v \dot s^2 + m_b L \dot s\dot\phi + \tfrac12 J \dot\phi^2
            + \tfrac12 I_{\psi 0}\dot\psi^2, \qquad V = m_b g L (1 - \phi^2/2),

    with m_v = m_b + 2 m_w + 2 I_w/R² (body, wheels, wheel spin), J = I_yy + m_b L²,
    and I_ψ0 = I_zz + m_w W²/2 + 2 I_wd + I_w W²/(2R²) (body, wheel centres, wheels
    turning about a diameter, wheel spin θ̇_j = ±W ψ̇/(2R)). The motor torques do work
    τ̄_j (δφ − δθ_j), with τ̄_j = τ_j + b(θ̇_j − φ̇), and δθ_j = (δs ± W δψ/2)/R.
    """
    R, W, L = p.wheel_radius, p.wheel_distance, p.axle_to_com
    m_v = p.body_mass + 2.0 * p.wheel_mass + 2.0 * p.wheel_inertia / R**2
    J = p.body_inertia_yy + p.body_mass * L**2
    yaw_inertia = (
        p.body_inertia_zz
        + p.wheel_mass * W**2 / 2.0
        + 2.0 * p.wheel_diametral_inertia
        + p.wheel_inertia * W**2 / (2.0 * R**2)
    )
    planar_mass = np.array([[m_v, p.body_mass * L], [p.body_mass * L, J]])  # on (s, φ)
    per_sum_torque = np.linalg.solve(planar_mass, [-1.0 / R, 1.0])  # (s̈, φ̈) per Στ̄
    per_tilt = np.linalg.solve(planar_mass, [0.0, p.body_mass * p.gravity * L])  # per φ
    per_difference = -W / (2.0 * R * yaw_inertia)  # ψ̈ per τ̄_r − τ̄_l
    b = p.motor_viscous_friction
    # rolling resistance F_j ≈ d v_j near rest, d = c_v + C_rr (m g / 2) / v_ε; its
    # couple −R F_j does the work −F_j δs_j, δs_j = δs ± W δψ / 2
    coulomb = p.rolling_resistance_coefficient * p.total_mass * p.gravity / 2.0
    d = p.rolling_resistance_viscous + coulomb / p.rolling_resistance_speed
    per_force = np.linalg.solve(planar_mass, [1.0, 0.0])  # (s̈, φ̈) per force on s
    roll_sum_row = np.array([0.0, 0.0, 0.0, 0.0, -d * R, -d * R])  # −(F_r + F_l)
    roll_diff_row = np.array([0.0, 0.0, 0.0, 0.0, -d * R, d * R])  # −(F_r − F_l)
    # rows of [s̈, φ̈, ψ̈] over x = [φ, θ_r, θ_l, φ̇, θ̇_r, θ̇_l] and u = [τ_r, τ_l]
    sum_row = np.array([0.0, 0.0, 0.0, -2.0 * b, b, b])  # Στ̄ from the state
    diff_row = np.array([0.0, 0.0, 0.0, 0.0, b, -b])  # τ̄_r − τ̄_l from the state
    s_dd = (per_tilt[0] * np.eye(6)[0] + per_sum_torque[0] * sum_row
            + per_force[0] * roll_sum_row)
    phi_dd = (per_tilt[1] * np.eye(6)[0] + per_sum_torque[1] * sum_row
              + per_force[1] * roll_sum_row)
    psi_dd = per_difference * diff_row + W / 2.0 * roll_diff_row / yaw_inertia
    s_dd_u = per_sum_torque[0] * np.array([1.0, 1.0])
    phi_dd_u = per_sum_torque[1] * np.array([1.0, 1.0])
    psi_dd_u = per_difference * np.array([1.0, -1.0])
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[0:3, 3:6] = np.eye(3)
    A[3] = phi_dd
    A[4] = (s_dd + W / 2.0 * psi_dd) / R
    A[5] = (s_dd - W / 2.0 * psi_dd) / R
    B[3] = phi_dd_u
    B[4] = (s_dd_u + W / 2.0 * psi_dd_u) / R
    B[5] = (s_dd_u - W / 2.0 * psi_dd_u) / R
    return A, B


@pytest.mark.parametrize("params", [PARAMS, FRICTIONLESS, PARAMS.replace(axle_to_com=0.3)])
def test_linearization_matches_hand_derived_planar_model(params: RobotParams) -> None:
    """linearize() at upright equals the hand-derived planar model plus decoupled yaw."""
    A, B = TWIPModel(params).linearize()
    A_hand, B_hand = hand_linear_model(params)
    np.testing.assert_allclose(A, A_hand, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(B, B_hand, rtol=1e-6, atol=1e-6)
    # the upright robot is unstable: one eigenvalue in the right half plane
    assert np.max(np.linalg.eigvals(A).real) > 1.0


# --- decomposition -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_planar_motion_satisfies_the_decomposed_equations(seed: int) -> None:
    """Body (6a), (6b), (6d) and wheel (14a)–(14c) hold with the full model's forces."""
    rng = np.random.default_rng(seed)
    p = PARAMS
    model = TWIPModel(p)
    theta, dtheta = rng.uniform(-3.0, 3.0), rng.uniform(-15.0, 15.0)
    q = np.array([rng.uniform(-0.8, 0.8), theta, theta])
    dq = np.array([rng.uniform(-2.0, 2.0), dtheta, dtheta])
    torque = rng.uniform(-10.0, 10.0)
    tau = np.array([torque, torque])
    ddq = model.accelerations(q, dq, tau)
    ground = model.ground_forces(q, dq, tau)
    R, L, m_b, m_w, g = p.wheel_radius, p.axle_to_com, p.body_mass, p.wheel_mass, p.gravity
    phi, dphi, ddphi = q[0], dq[0], ddq[0]
    s, c = math.sin(phi), math.cos(phi)
    s_b_dd = R / 2.0 * (ddq[1] + ddq[2]) + L * (c * ddphi - s * dphi**2)  # (4c) twice
    z_b_dd = -L * (s * ddphi + c * dphi**2)  # (4b) twice
    s_j_dd = R * ddq[1:]  # (12b) twice; z_j = 0 by (12a)
    h = ground.tangential - m_w * s_j_dd  # (14a)
    v = ground.normal - m_w * g  # (14b)
    tau_bar = tau + p.motor_viscous_friction * (dq[1:] - dphi)
    H, V, T = h.sum(), v.sum(), tau_bar.sum()
    scale = p.total_mass * g
    assert m_b * s_b_dd == pytest.approx(H, abs=1e-10 * scale)  # (6a)
    assert m_b * z_b_dd == pytest.approx(V - m_b * g, abs=1e-10 * scale)  # (6b)
    assert h[0] == pytest.approx(h[1], abs=1e-10 * scale)  # (6c) with ψ̈ = 0
    assert p.body_inertia_yy * ddphi == pytest.approx(
        V * L * s - H * L * c + T, abs=1e-10 * scale
    )  # (6d)
    rolling = model.rolling_resistance(dq)
    np.testing.assert_allclose(
        p.wheel_inertia * ddq[1:], -ground.tangential * R - tau_bar - R * rolling,
        atol=1e-10 * scale,
    )  # (14c) with the rolling-resistance couple
    np.testing.assert_allclose(m_w * s_j_dd, ground.tangential - h, atol=1e-10 * scale)
    np.testing.assert_allclose(0.0, ground.normal - v - m_w * g, atol=1e-10 * scale)
    assert ground.lateral == pytest.approx(0.0, abs=1e-10 * scale)


# --- equilibrium ----------------------------------------------------------------------------------


def test_upright_at_rest_is_an_equilibrium() -> None:
    """Upright with zero velocity and torque has zero acceleration and stays put."""
    model = TWIPModel(PARAMS)
    np.testing.assert_array_equal(model.accelerations(np.zeros(3), np.zeros(3), np.zeros(2)), 0.0)
    state = make_state(0.0, x=1.0, y=-2.0, psi=0.5, theta=(0.3, -1.0))
    np.testing.assert_array_equal(model.state_derivative(0.0, state, np.zeros(2)), 0.0)
    plant = TWIPPlant(PARAMS)
    plant.reset(state)
    for _ in range(10):
        observation = plant.step(np.zeros(2), 0.1)
    np.testing.assert_array_equal(observation.state, state)
    np.testing.assert_allclose(observation.ground.normal, PARAMS.total_mass * PARAMS.gravity / 2)
    np.testing.assert_array_equal(observation.ground.tangential, 0.0)


def test_energy_is_minimal_hanging_down() -> None:
    """The potential energy is m_b g L cos φ: maximal upright, minimal hanging down."""
    model = TWIPModel(PARAMS)
    mgl = PARAMS.body_mass * PARAMS.gravity * PARAMS.axle_to_com
    assert model.energy([0.0, 1.0, 2.0], np.zeros(3)) == pytest.approx(mgl)
    assert model.energy([math.pi, 0.0, 0.0], np.zeros(3)) == pytest.approx(-mgl)


# --- bad inputs ---------------------------------------------------------------------------

GOOD_Q, GOOD_DQ, GOOD_TAU = np.zeros(3), np.zeros(3), np.zeros(2)


@pytest.mark.parametrize(
    ("q", "dq", "tau", "match"),
    [
        (np.zeros(2), GOOD_DQ, GOOD_TAU, r"q of shape \(2,\) does not match expected shape \(3,\)"),
        (np.zeros((3, 1)), GOOD_DQ, GOOD_TAU, r"q of shape \(3, 1\)"),
        (GOOD_Q, np.zeros(4), GOOD_TAU, r"dq of shape \(4,\) does not match expected shape \(3,\)"),
        (GOOD_Q, GOOD_DQ, np.zeros(3), r"tau of shape \(3,\) does not match expected shape \(2,\)"),
        ([0.0, np.nan, 0.0], GOOD_DQ, GOOD_TAU, r"q = .* holds NaN or inf"),
        (GOOD_Q, [0.0, 0.0, np.inf], GOOD_TAU, r"dq = .* holds NaN or inf"),
        (GOOD_Q, GOOD_DQ, [np.nan, 0.0], r"tau = .* holds NaN or inf"),
    ],
)
def test_bad_state_or_torque_raises_shape_error(q, dq, tau, match: str) -> None:
    """Wrong shapes or non-finite values of q, dq, tau raise ShapeError naming them."""
    model = TWIPModel(PARAMS)
    with pytest.raises(ShapeError, match=match):
        model.accelerations(q, dq, tau)
    with pytest.raises(ShapeError, match=match):
        model.ground_forces(q, dq, tau)
    with pytest.raises(ShapeError, match=match):
        model.power(q, dq, tau)


@pytest.mark.parametrize(
    ("force", "point", "match"),
    [
        ([1.0, 2.0], None, r"push force of shape \(2,\) and point of shape \(\): expected \(3,\)"),
        ([1.0, 2.0, 3.0], [0.0, 0.0], r"push force of shape \(3,\) and point of shape \(2,\)"),
        (np.zeros((2, 3)), np.zeros((1, 3)), r"\(k, 3\) each for k simultaneous pushes"),
        (None, [0.0, 0.0, 0.5], "a push point was given without a force"),
        ([np.nan, 0.0, 0.0], None, "push force or point holds NaN or inf"),
        ([1.0, 0.0, 0.0], [0.0, np.inf, 0.5], "push force or point holds NaN or inf"),
    ],
)
def test_bad_push_raises_shape_error(force, point, match: str) -> None:
    """A push of the wrong shape, non-finite, or a point without a force raises ShapeError."""
    model = TWIPModel(PARAMS)
    with pytest.raises(ShapeError, match=match):
        model.accelerations(GOOD_Q, GOOD_DQ, GOOD_TAU, force, point)
    with pytest.raises(ShapeError, match=match):
        model.ground_forces(GOOD_Q, GOOD_DQ, GOOD_TAU, force, point)


def test_bad_inputs_of_other_methods_raise_shape_error() -> None:
    """energy, coriolis, gravity, friction and linearize validate their arguments too."""
    model = TWIPModel(PARAMS)
    with pytest.raises(ShapeError, match=r"dq of shape \(2,\)"):
        model.energy(GOOD_Q, np.zeros(2))
    with pytest.raises(ShapeError, match=r"q = .* holds NaN"):
        model.coriolis([np.nan, 0.0, 0.0], GOOD_DQ)
    with pytest.raises(ShapeError, match=r"q of shape \(4,\)"):
        model.gravity(np.zeros(4))
    with pytest.raises(ShapeError, match=r"dq = .* holds NaN"):
        model.friction([0.0, np.nan, 0.0])
    with pytest.raises(ShapeError, match=r"tau of shape \(1,\)"):
        model.linearize(tau=[0.0])


def test_equation_terms_assemble_the_accelerations() -> None:
    """M q̈ + C + F + G = B τ + push holds with the terms of eq. (2) at a random state."""
    model = TWIPModel(PARAMS)
    ((q, dq),) = random_states(seed=4, count=1)
    tau = np.array([2.0, -3.0])
    ddq = model.accelerations(q, dq, tau, PUSH_FORCE, PUSH_POINT)
    lhs = (
        model.mass_matrix(q[0]) @ ddq
        + model.coriolis(q, dq)
        + model.friction(dq)
        + model.gravity(q)
    )
    rhs = np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]) @ tau + model.generalized_push_force(
        q[0], PUSH_FORCE, PUSH_POINT
    )
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-10)


# --- rolling resistance and the incline ---------------------------------------------------------


def rest_rows_power(model: TWIPModel, dq: np.ndarray) -> float:
    """Return the power in [W] of the rolling resistance alone, −Σ F_j R θ̇_j."""
    return -float(model.rolling_resistance(dq) @ (model.params.wheel_radius * dq[1:]))


@pytest.mark.parametrize(("q", "dq"), random_states(seed=7, count=4))
def test_rolling_resistance_power_is_dissipative_and_additive(q: np.ndarray,
                                                             dq: np.ndarray) -> None:
    """The power with rolling resistance minus without it is −Σ F_j v_j < 0."""
    tau = np.array([1.0, -2.0])
    with_rolling = TWIPModel(PARAMS).power(q, dq, tau)
    without = TWIPModel(PARAMS.replace(rolling_resistance_viscous=0.0,
                                       rolling_resistance_coefficient=0.0)).power(q, dq, tau)
    rolling = rest_rows_power(TWIPModel(PARAMS), dq)
    assert with_rolling - without == pytest.approx(rolling, rel=1e-12)
    assert rolling < 0.0


def test_rolling_resistance_is_viscous_plus_smooth_coulomb() -> None:
    """F_j = c_v v_j + C_rr (m g / 2) tanh(v_j / v_ε): odd, and each part where it dominates."""
    model = TWIPModel(PARAMS)
    p = PARAMS
    R = p.wheel_radius
    coulomb = p.rolling_resistance_coefficient * p.total_mass * p.gravity / 2.0
    fast = model.rolling_resistance([0.0, 20.0, -20.0])  # 2 m/s: tanh saturated
    saturated = p.rolling_resistance_viscous * 20.0 * R + coulomb
    np.testing.assert_allclose(fast, np.array([1.0, -1.0]) * saturated, rtol=1e-12)
    slow = model.rolling_resistance([0.0, 1e-4, 0.0])
    slope = p.rolling_resistance_viscous + coulomb / p.rolling_resistance_speed
    assert slow[0] == pytest.approx(slope * 1e-4 * R, rel=1e-6)
    assert slow[1] == 0.0


@pytest.mark.parametrize("speed", [0.45, 1.35, -0.5])
def test_steady_motion_leans_into_the_motion_against_rolling_resistance(speed: float) -> None:
    """At constant speed the body leans by asin(R ΣF / (m_b g L)); motor friction alone: 0."""
    from scipy.optimize import fsolve

    R, L = PARAMS.wheel_radius, PARAMS.axle_to_com
    dq = np.array([0.0, speed / R, speed / R])

    def steady(params: RobotParams) -> np.ndarray:
        model = TWIPModel(params)
        return fsolve(lambda z: model.accelerations([z[0], 0.0, 0.0], dq, [z[1], z[1]])[:2],
                      [0.0, 0.0], xtol=1e-12)

    model = TWIPModel(PARAMS)
    lean, torque = steady(PARAMS)
    expected = math.asin(R * float(np.sum(model.rolling_resistance(dq)))
                         / (PARAMS.body_mass * PARAMS.gravity * L))
    assert lean == pytest.approx(expected, rel=1e-9)
    assert np.sign(lean) == np.sign(speed)
    # the motors supply the motor friction and the rolling couple: τ = −b v/R − R F
    assert torque == pytest.approx(-PARAMS.motor_viscous_friction * speed / R
                                   - R * model.rolling_resistance(dq)[0], rel=1e-9)
    # the ground's tangential force vanishes: the couple, not a force, resists
    forces = model.ground_forces([lean, 0.0, 0.0], dq, [torque, torque])
    np.testing.assert_allclose(forces.tangential, 0.0, atol=1e-9)
    no_rolling = PARAMS.replace(rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0)
    assert abs(steady(no_rolling)[0]) < 1e-12
    if speed == 1.35:
        assert 0.5 < math.degrees(lean) < 1.5  # the defaults: a lean of the order of 1°


def full_energy(model: TWIPModel, state: np.ndarray) -> float:
    """Return the energy of a full state (x and ψ matter on an incline)."""
    return model.energy(state[Q_SLICE], state[DQ_SLICE], x=state[State.X], psi=state[State.PSI])


def test_energy_is_conserved_on_the_incline_without_friction() -> None:
    """On a 10° slope with τ = 0, no friction and no push the energy drifts < 1e-6."""
    model = TWIPModel(FRICTIONLESS, incline=SLOPE)
    solution = solve_ivp(model.state_derivative, (0.0, 3.0), TILTED_TURNING, method="DOP853",
                         rtol=1e-12, atol=1e-12, args=(np.zeros(2),), dense_output=True)
    assert solution.success
    energy = np.array([full_energy(model, z) for z in solution.sol(np.linspace(0, 3, 151)).T])
    assert np.max(np.abs(energy - energy[0])) < 1e-6 * np.max(np.abs(energy))
    # gravity did work along the slope: the robot rolled down and turned
    assert abs(solution.y[State.X, -1] - TILTED_TURNING[State.X]) > 0.1
    assert np.ptp(solution.y[State.PSI]) > 0.5


@pytest.mark.parametrize("seed", range(4))
def test_power_is_the_rate_of_energy_on_the_incline(seed: int) -> None:
    """dE/dt of the full state on a slope equals the power of motors, friction and push."""
    rng = np.random.default_rng(seed)
    model = TWIPModel(PARAMS, incline=SLOPE)
    state = make_state(rng.uniform(-0.8, 0.8), x=rng.uniform(-2, 2), psi=rng.uniform(-3, 3),
                       dphi=rng.uniform(-2, 2), dtheta=tuple(rng.uniform(-15, 15, 2)))
    tau = rng.uniform(-5.0, 5.0, 2)
    pushes = push_array(PUSH_FORCE, PUSH_POINT, PARAMS.axle_to_com)
    rate_of_state = model.state_derivative(0.0, state, tau, pushes)
    h = 1e-5
    rate = (full_energy(model, state + h * rate_of_state)
            - full_energy(model, state - h * rate_of_state)) / (2.0 * h)
    power = model.power(state[Q_SLICE], state[DQ_SLICE], tau, PUSH_FORCE, PUSH_POINT)
    assert rate == pytest.approx(power, rel=1e-7, abs=1e-6)


@pytest.mark.parametrize("heading", [0.0, math.pi, math.pi / 2])
def test_holding_still_on_the_incline(heading: float) -> None:
    """At rest on a slope: Σ τ = −R m g sin α cos ψ, the body's moment balance, ground forces.

    Zero accelerations at the solved (φ, τ); the ground carries the in-plane weight as
    tangential and lateral force and m g cos α as normal force.
    """
    from scipy.optimize import fsolve

    p = PARAMS
    model = TWIPModel(p, incline=SLOPE)
    def residual(z: np.ndarray) -> np.ndarray:
        return model.accelerations([z[0], 0.0, 0.0], np.zeros(3), [z[1], z[1]], psi=heading)[:2]

    phi, torque = fsolve(residual, [0.0, 0.0], xtol=1e-12)
    np.testing.assert_allclose(
        model.accelerations([phi, 0.0, 0.0], np.zeros(3), [torque, torque], psi=heading), 0.0,
        atol=1e-9)
    uphill = math.sin(SLOPE) * math.cos(heading)
    weight = p.total_mass * p.gravity
    assert 2.0 * torque == pytest.approx(-p.wheel_radius * weight * uphill, rel=1e-9, abs=1e-12)
    # body balance about the axle: m_b g L (cos α sin φ − sin α cos ψ cos φ) = R m g sin α cos ψ
    mgl = p.body_mass * p.gravity * p.axle_to_com
    assert mgl * (math.cos(SLOPE) * math.sin(phi) - uphill * math.cos(phi)) == pytest.approx(
        p.wheel_radius * weight * uphill, abs=1e-9)
    forces = model.ground_forces([phi, 0.0, 0.0], np.zeros(3), [torque, torque], psi=heading)
    assert np.sum(forces.tangential) == pytest.approx(weight * uphill, abs=1e-9)
    assert np.sum(forces.normal) == pytest.approx(weight * math.cos(SLOPE), rel=1e-12)
    # sideways the ground holds the weight's cross-slope part
    assert forces.lateral == pytest.approx(-weight * math.sin(SLOPE) * math.sin(heading),
                                           abs=1e-9)


def test_incline_of_zero_is_flat_ground_and_bad_incline_raises() -> None:
    """incline=0 reproduces the flat model exactly; a vertical or non-number slope raises."""
    from twip import ParameterError

    state = TILTED_TURNING
    np.testing.assert_array_equal(
        TWIPModel(PARAMS, incline=0.0).state_derivative(0.0, state, np.ones(2)),
        TWIPModel(PARAMS).state_derivative(0.0, state, np.ones(2)))
    for bad in (math.pi / 2, float("nan"), "5deg"):
        with pytest.raises(ParameterError, match="incline"):
            TWIPModel(PARAMS, incline=bad)  # type: ignore[arg-type]


def test_plant_on_the_incline_rolls_downhill_without_torque() -> None:
    """Unpowered on a 10° slope the plant rolls down −x; compiled and solve_ivp RK45 agree."""
    final = {}
    for method in ("RK45", "RK45-compiled"):
        plant = TWIPPlant(PARAMS, incline=SLOPE, method=method, rtol=1e-9, atol=1e-11)
        plant.reset(make_state(SLOPE, psi=0.3, dtheta=(2.0, 1.0)))
        final[method] = plant.step(np.zeros(2), 0.3).state
    assert final["RK45"][State.X] < -0.01
    np.testing.assert_allclose(final["RK45-compiled"], final["RK45"], rtol=1e-6, atol=1e-8)
