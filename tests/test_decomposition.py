"""Tests of twip.decomposition: the body and wheel models of Section II, eqs. (3)–(16)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm

from twip import RobotParams, TWIPModel
from twip.decomposition import (
    BODY_INPUT_SIZE,
    COORDINATE_COUNT,
    KINEMATIC_RELATIONS,
    LEFT_INPUTS,
    LEFT_OFFSET,
    POSITION_INDEX,
    RIGHT_INPUTS,
    RIGHT_OFFSET,
    STACKED_INPUT_SIZE,
    STACKED_STATE_SIZE,
    VELOCITY_INDEX,
    WHEEL_INPUT_SIZE,
    WHEEL_STATE_SIZE,
    BodyInput,
    BodyModel,
    Coordinate,
    StackedInput,
    StackedModel,
    Wheel,
    WheelInput,
    WheelModel,
    input_integral,
    measured_state,
    stack_state,
    yaw_inertia,
    zoh_discretize,
)
from twip.linearization import PitchLinearization
from twip.references import BODY_STATE_SIZE, Body

PARAMS = RobotParams()
#: Sampling period of the paper's MPC model in [s].
DT: float = 0.1
#: Pitch angles φ_c in [rad] at which the frozen-pitch models are checked.
PITCHES: tuple[float, ...] = (-0.6, -0.2, 0.0, 0.05, 0.3, 1.0)


# --- independent references, written out from the paper ----------------------------------------


def body_accelerations(p: RobotParams, phi: float, u: np.ndarray) -> np.ndarray:
    """Return ``[s̈_b, z̈_b, ψ̈, φ̈]`` of eq. (6) for u_b = [h_r, h_l, v_r, v_l, τ_r, τ_l] (5)."""
    h_r, h_l, v_r, v_l, tau_r, tau_l = u
    H, V, T = h_r + h_l, v_r + v_l, tau_r + tau_l
    i_psi = p.body_inertia_xx * math.sin(phi) ** 2 + p.body_inertia_zz * math.cos(phi) ** 2  # (7)
    L = p.axle_to_com
    return np.array(
        [
            H / p.body_mass,  # (6a)
            (V - p.body_mass * p.gravity) / p.body_mass,  # (6b)
            0.5 * p.wheel_distance * (h_r - h_l) / i_psi,  # (6c)
            (V * L * math.sin(phi) - H * L * math.cos(phi) + T) / p.body_inertia_yy,  # (6d)
        ]
    )


def wheel_accelerations(p: RobotParams, u: np.ndarray) -> np.ndarray:
    """Return ``[s̈_j, z̈_j, θ̈_j]`` of eq. (14) for u_j = [h_j, v_j, τ_j, f_j, n_j] (13)."""
    h, v, tau, f, n = u
    m = p.wheel_mass
    return np.array(
        [
            (f - h) / m,  # (14a)
            (n - v - m * p.gravity) / m,  # (14b)
            (-f * p.wheel_radius - tau) / p.wheel_inertia,  # (14c)
        ]
    )


def affine_state_space(accelerations, positions: int, inputs: int):
    """Return (A, B, G) of ẋ = Ax + Bu + G for x = [positions, rates], probing ``accelerations``.

    ``accelerations(u)`` is affine in u; its columns are read off by unit inputs.
    """
    n = 2 * positions
    A = np.zeros((n, n))
    A[:positions, positions:] = np.eye(positions)
    G = np.zeros(n)
    G[positions:] = accelerations(np.zeros(inputs))
    B = np.zeros((n, inputs))
    for j in range(inputs):
        B[positions:, j] = accelerations(np.eye(inputs)[j]) - G[positions:]
    return A, B, G


def body_continuous(p: RobotParams, phi_c: float):
    """Return (A_b, B_b(φ_c), G_b) of eq. (8), built from eq. (6) written out."""
    return affine_state_space(lambda u: body_accelerations(p, phi_c, u), 4, BODY_INPUT_SIZE)


def wheel_continuous(p: RobotParams):
    """Return (A_j, B_j, G_j) of eq. (15), built from eq. (14) written out."""
    return affine_state_space(lambda u: wheel_accelerations(p, u), 3, WHEEL_INPUT_SIZE)


def integral_of_expm(A: np.ndarray, dt: float) -> np.ndarray:
    """Return ∫_0^Δt e^{Aτ} dτ by adaptive quadrature (independent of any augmented expm)."""
    value, error = quad_vec(lambda t: expm(A * t), 0.0, dt, epsabs=1e-15, epsrel=1e-13)
    assert error < 1e-12
    return value


def simulate(A, B, G, x0, u, dt: float) -> np.ndarray:
    """Return x(Δt) of ẋ = Ax + Bu + G from x0 under the constant input u (DOP853, 1e-13)."""
    solution = solve_ivp(
        lambda t, x: A @ x + B @ u + G, (0.0, dt), x0, method="DOP853", rtol=1e-13, atol=1e-13
    )
    assert solution.success
    return solution.y[:, -1]


def olqp_kappa(radius: float = 0.2, samples: int = 41) -> float:
    """Return κ = Σ sin(δ_i) δ_i / Σ δ_i² on the uniform grid of the OLQP region of interest."""
    delta = np.linspace(-radius, radius, samples)
    return float(np.sum(np.sin(delta) * delta) / np.sum(delta * delta))


def random_measurement(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Return a random (q, dq): pitch, wheel angles in [rad] and their rates in [rad/s]."""
    q = np.array([rng.uniform(-0.8, 0.8), *rng.uniform(-20.0, 20.0, 2)])
    dq = np.array([rng.uniform(-3.0, 3.0), *rng.uniform(-30.0, 30.0, 2)])
    return q, dq


# --- zero-order hold (10) ---------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_zoh_matches_expm_and_quadrature_for_a_general_system(seed: int) -> None:
    """zoh_discretize gives A_d = e^{AΔt} and B_d, G_d = ∫e^{Aτ}dτ·(B, G) for any (A, B, G)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(5, 5))
    B = rng.normal(size=(5, 3))
    G = rng.normal(size=5)
    A_d, B_d, G_d = zoh_discretize(A, B, G, DT)
    gamma = integral_of_expm(A, DT)
    np.testing.assert_allclose(A_d, expm(A * DT), rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(B_d, gamma @ B, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(G_d, gamma @ G, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(input_integral(A, DT), gamma, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1])
def test_zoh_step_equals_integrating_a_general_system(seed: int) -> None:
    """One ZOH step A_d x + B_d u + G_d equals solve_ivp of ẋ = Ax + Bu + G with u held."""
    rng = np.random.default_rng(seed + 10)
    A = rng.normal(size=(4, 4))
    B = rng.normal(size=(4, 2))
    G = rng.normal(size=4)
    x0, u = rng.normal(size=4), rng.normal(size=2)
    A_d, B_d, G_d = zoh_discretize(A, B, G, DT)
    np.testing.assert_allclose(A_d @ x0 + B_d @ u + G_d, simulate(A, B, G, x0, u, DT),
                               rtol=1e-11, atol=1e-12)


# --- body model (6)–(10) ----------------------------------------------------------------------


def test_yaw_inertia_is_eq_7() -> None:
    """I_ψ(φ) = I_xx sin²φ + I_zz cos²φ: I_zz upright, I_xx lying flat, even in φ."""
    p = PARAMS
    assert yaw_inertia(p, 0.0) == pytest.approx(p.body_inertia_zz, rel=1e-15)
    assert yaw_inertia(p, math.pi / 2) == pytest.approx(p.body_inertia_xx, rel=1e-15)
    for phi in np.linspace(-1.5, 1.5, 13):
        expected = p.body_inertia_xx * math.sin(phi) ** 2 + p.body_inertia_zz * math.cos(phi) ** 2
        assert yaw_inertia(p, phi) == pytest.approx(expected, rel=1e-14)
        assert yaw_inertia(p, -phi) == yaw_inertia(p, phi)


@pytest.mark.parametrize("phi_c", PITCHES)
def test_body_acceleration_matrix_is_eq_6(phi_c: float) -> None:
    """acceleration_matrix(φ_c)·u_b + [0, −g, 0, 0] equals eq. (6) for random inputs u_b."""
    body = BodyModel(PARAMS, DT)
    rng = np.random.default_rng(5)
    gravity = np.array([0.0, -PARAMS.gravity, 0.0, 0.0])
    for _ in range(10):
        u = rng.normal(scale=[40, 40, 80, 80, 10, 10])
        np.testing.assert_allclose(body.acceleration_matrix(phi_c) @ u + gravity,
                                   body_accelerations(PARAMS, phi_c, u), rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("phi_c", PITCHES)
def test_body_continuous_model_is_eq_8(phi_c: float) -> None:
    """BodyModel.continuous(φ_c) is the (A_b, B_b(φ_c), G_b) of (8) built from (6)."""
    A, B, G = BodyModel(PARAMS, DT).continuous(phi_c)
    A_ref, B_ref, G_ref = body_continuous(PARAMS, phi_c)
    np.testing.assert_array_equal(A, A_ref)
    np.testing.assert_allclose(B, B_ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(G, G_ref, rtol=0, atol=1e-13)
    assert G[Body.DZ] == -PARAMS.gravity


@pytest.mark.parametrize("phi_c", PITCHES)
def test_body_discretization_matches_expm_and_quadrature(phi_c: float) -> None:
    """The discrete body model (9) is (10): A_d = e^{AΔt}, B_d, G_d = ∫e^{Aτ}dτ·(B(φ_c), G)."""
    A_d, B_d, G_d = BodyModel(PARAMS, DT).discrete(phi_c)
    A, B, G = body_continuous(PARAMS, phi_c)
    gamma = integral_of_expm(A, DT)
    np.testing.assert_allclose(A_d, expm(A * DT), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(B_d, gamma @ B, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(G_d, gamma @ G, rtol=1e-12, atol=1e-15)


def test_body_discrete_input_matrix_is_gamma_times_b() -> None:
    """B_d(φ_c) = Γ·B(φ_c) at every φ_c, with one constant Γ (A_b does not depend on φ_c)."""
    body = BodyModel(PARAMS, DT)
    gamma = integral_of_expm(body_continuous(PARAMS, 0.0)[0], DT)
    # a double integrator: Γ = [[Δt I, Δt²/2 I], [0, Δt I]]
    closed_form = np.block([[DT * np.eye(4), 0.5 * DT**2 * np.eye(4)],
                            [np.zeros((4, 4)), DT * np.eye(4)]])
    np.testing.assert_allclose(gamma, closed_form, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(body.gamma, closed_form, rtol=1e-13, atol=1e-16)
    for phi_c in PITCHES:
        _, B_d, _ = body.discrete(phi_c)
        _, B, _ = body_continuous(PARAMS, phi_c)
        np.testing.assert_allclose(B_d, gamma @ B, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(B_d, zoh_discretize(body.A, B, body.G, DT)[1],
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("phi_c", [-0.3, 0.0, 0.2])
def test_body_step_equals_integrating_eq_8(phi_c: float) -> None:
    """x_b[k+1] of (9) equals solve_ivp of (8) over Δt with u_b held and the pitch frozen."""
    body = BodyModel(PARAMS, DT)
    A_d, B_d, G_d = body.discrete(phi_c)
    A, B, G = body_continuous(PARAMS, phi_c)
    rng = np.random.default_rng(7)
    x0 = rng.normal(size=BODY_STATE_SIZE)
    u = np.array([12.0, -7.0, 70.0, 80.0, 3.0, -5.0])
    np.testing.assert_allclose(A_d @ x0 + B_d @ u + G_d, simulate(A, B, G, x0, u, DT),
                               rtol=1e-11, atol=1e-12)


# --- wheel model (14)–(16) --------------------------------------------------------------------


def test_wheel_acceleration_matrix_is_eq_14() -> None:
    """WheelModel's accelerations plus gravity equal eq. (14) for random u_j."""
    wheel = WheelModel(PARAMS, DT)
    gravity = np.array([0.0, -PARAMS.gravity, 0.0])
    rng = np.random.default_rng(8)
    for _ in range(10):
        u = rng.normal(scale=[40, 80, 10, 60, 100])
        np.testing.assert_allclose(wheel.acceleration_matrix @ u + gravity,
                                   wheel_accelerations(PARAMS, u), rtol=1e-13, atol=1e-11)
    A, B, G = wheel_continuous(PARAMS)
    np.testing.assert_array_equal(wheel.A, A)
    np.testing.assert_allclose(wheel.B, B, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(wheel.G, G, rtol=0, atol=1e-13)


def test_wheel_discretization_matches_expm_quadrature_and_integration() -> None:
    """The discrete wheel model (16) is the ZOH of (15), and steps like solve_ivp of (15)."""
    wheel = WheelModel(PARAMS, DT)
    A, B, G = wheel_continuous(PARAMS)
    gamma = integral_of_expm(A, DT)
    np.testing.assert_allclose(wheel.A_d, expm(A * DT), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(wheel.B_d, gamma @ B, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(wheel.G_d, gamma @ G, rtol=1e-12, atol=1e-15)
    x0 = np.array([0.3, 0.0, 3.0, 1.2, 0.0, 12.0])
    u = np.array([-20.0, 75.0, 4.0, -30.0, 100.0])
    np.testing.assert_allclose(wheel.A_d @ x0 + wheel.B_d @ u + wheel.G_d,
                               simulate(A, B, G, x0, u, DT), rtol=1e-11, atol=1e-11)


# --- measured state (4), (12) -----------------------------------------------------------------


def body_position_from_q(p: RobotParams, q: np.ndarray) -> np.ndarray:
    """Return ``[s_b, z_b, ψ]`` of the kinematic relations (4c), (4b), (4a)."""
    phi, th_r, th_l = q
    R, W, L = p.wheel_radius, p.wheel_distance, p.axle_to_com
    return np.array([R / 2 * (th_r + th_l) + L * math.sin(phi), L * math.cos(phi),
                     R / W * (th_r - th_l)])


@pytest.mark.parametrize("seed", range(5))
def test_measured_state_satisfies_eq_4_and_12(seed: int) -> None:
    """measured_state gives s_b, z_b, ψ of (4), s_j = Rθ_j and z_j = 0 of (12), and their rates."""
    p = PARAMS
    rng = np.random.default_rng(seed)
    q, dq = random_measurement(rng)
    m = measured_state(p, q, dq)
    R = p.wheel_radius
    np.testing.assert_allclose(m.body[[Body.S, Body.Z, Body.PSI]], body_position_from_q(p, q),
                               rtol=1e-14, atol=1e-14)
    assert m.body[Body.PHI] == q[0]
    assert m.body[Body.DPHI] == dq[0]
    # the rates are the time derivatives of (4) along q + t·dq (central differences)
    h = 1e-6
    rates = (body_position_from_q(p, q + h * dq) - body_position_from_q(p, q - h * dq)) / (2 * h)
    np.testing.assert_allclose(m.body[[Body.DS, Body.DZ, Body.DPSI]], rates, rtol=1e-8, atol=1e-8)
    for wheel, theta, rate in ((m.right, q[1], dq[1]), (m.left, q[2], dq[2])):
        assert wheel[Wheel.Z] == 0.0 and wheel[Wheel.DZ] == 0.0  # (12a)
        assert wheel[Wheel.S] == pytest.approx(R * theta, rel=1e-15)  # (12b)
        assert wheel[Wheel.DS] == pytest.approx(R * rate, rel=1e-15)
        assert wheel[Wheel.THETA] == theta and wheel[Wheel.DTHETA] == rate


def test_measured_state_takes_the_measured_yaw() -> None:
    """A measured yaw replaces ψ of (4a); nothing else changes."""
    q, dq = np.array([0.1, 2.0, -1.0]), np.array([0.2, 3.0, 1.0])
    default = measured_state(PARAMS, q, dq)
    measured = measured_state(PARAMS, q, dq, yaw=0.7)
    assert measured.body[Body.PSI] == 0.7
    keep = [i for i in range(BODY_STATE_SIZE) if i != Body.PSI]
    np.testing.assert_array_equal(measured.body[keep], default.body[keep])


def test_stack_state_orders_body_right_left() -> None:
    """stack_state is [x_b, x_r, x_l] with the wheels at RIGHT_OFFSET and LEFT_OFFSET."""
    m = measured_state(PARAMS, np.array([0.1, 2.0, -1.0]), np.array([0.2, 3.0, 1.0]))
    x = stack_state(m)
    assert x.shape == (STACKED_STATE_SIZE,)
    np.testing.assert_array_equal(x[:BODY_STATE_SIZE], m.body)
    np.testing.assert_array_equal(x[RIGHT_OFFSET : RIGHT_OFFSET + WHEEL_STATE_SIZE], m.right)
    np.testing.assert_array_equal(x[LEFT_OFFSET : LEFT_OFFSET + WHEEL_STATE_SIZE], m.left)
    # the coordinate index tables point at the positions and the rates of the same coordinate
    np.testing.assert_array_equal(x[POSITION_INDEX[[Coordinate.PHI, Coordinate.THETA_R]]],
                                  [0.1, 2.0])
    np.testing.assert_array_equal(x[VELOCITY_INDEX[[Coordinate.PHI, Coordinate.THETA_L]]],
                                  [0.2, 1.0])


# --- stacked model -------------------------------------------------------------------------------


def stacked_continuous(p: RobotParams, phi_c: float):
    """Return the continuous stacked (A, B, G) on [x_b, x_r, x_l] and [h, v, τ, f, n] inputs."""
    A_b, B_b, G_b = body_continuous(p, phi_c)
    A_w, B_w, G_w = wheel_continuous(p)
    A = np.zeros((STACKED_STATE_SIZE, STACKED_STATE_SIZE))
    B = np.zeros((STACKED_STATE_SIZE, STACKED_INPUT_SIZE))
    A[:8, :8] = A_b
    B[:8, :BODY_INPUT_SIZE] = B_b
    G = np.concatenate([G_b, G_w, G_w])
    selections = (
        (RIGHT_OFFSET, [StackedInput.H_R, StackedInput.V_R, StackedInput.TAU_R,
                        StackedInput.F_R, StackedInput.N_R]),
        (LEFT_OFFSET, [StackedInput.H_L, StackedInput.V_L, StackedInput.TAU_L,
                       StackedInput.F_L, StackedInput.N_L]),
    )
    for offset, columns in selections:
        rows = slice(offset, offset + WHEEL_STATE_SIZE)
        A[rows, rows] = A_w
        B[rows, columns] = B_w
    return A, B, G


def test_stacked_input_layout_matches_the_body_and_wheel_inputs() -> None:
    """The stacked input starts with u_b (5) and holds each wheel's u_j (13) in its order."""
    for name in BodyInput.__members__:
        assert StackedInput[name] == BodyInput[name]
    for inputs, side in ((RIGHT_INPUTS, "R"), (LEFT_INPUTS, "L")):
        for index, name in zip(inputs, ("H", "V", "TAU", "F", "N"), strict=True):
            assert index == StackedInput[f"{name}_{side}"]
            assert WheelInput[name] == inputs.index(index)


@pytest.mark.parametrize("phi_c", PITCHES)
def test_stacked_discrete_model_matches_expm(phi_c: float) -> None:
    """StackedModel's A_d, B_d(φ_c), G_d are the ZOH (10)/(16) of body and wheels stacked."""
    model = StackedModel(PARAMS, DT)
    A, B, G = stacked_continuous(PARAMS, phi_c)
    _, B_d, G_d = zoh_discretize(A, B, G, DT)  # checked against quadrature above
    np.testing.assert_allclose(model.A_d, expm(A * DT), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(model.input_matrix(phi_c), B_d, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(model.G_d, G_d, rtol=1e-12, atol=1e-15)
    # acceleration map: the rate rows of the continuous B, on the coordinates
    np.testing.assert_allclose(model.acceleration_matrix(phi_c), B[VELOCITY_INDEX],
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(model.gravity, G[VELOCITY_INDEX], rtol=0, atol=1e-13)


def test_stacked_model_ignores_the_pitch_it_was_last_evaluated_at() -> None:
    """input_matrix(φ_c) depends only on φ_c, not on earlier calls at other pitches."""
    model = StackedModel(PARAMS, DT)
    first = model.input_matrix(0.25).copy()
    for phi_c in (-0.7, 0.4, 1.1):
        model.input_matrix(phi_c)
        model.acceleration_matrix(phi_c)
    np.testing.assert_array_equal(model.input_matrix(0.25), first)


def kinematic_constants(p: RobotParams, phi_c: float, a_star: float, b_star: float) -> np.ndarray:
    """Return the right-hand sides of the position relations (22a, c, e, g, i) moved to the left.

    Row i of ``kinematics`` applied to the positions equals entry i: z_r = z_l = 0,
    s_j − Rθ_j = 0, ψ − R/W(θ_r − θ_l) = 0, z_b − a*φ = L cos φ_c − a*φ_c,
    s_b − R/2(θ_r + θ_l) − b*φ = L sin φ_c − b*φ_c.
    """
    L = p.axle_to_com
    return np.array([0.0, 0.0, 0.0, 0.0, 0.0, L * math.cos(phi_c) - a_star * phi_c,
                     L * math.sin(phi_c) - b_star * phi_c])


@pytest.mark.parametrize("method", ["olqp", "jacobian"])
@pytest.mark.parametrize("seed", range(4))
def test_kinematic_relations_hold_on_a_measured_state(method: str, seed: int) -> None:
    """On a measured state the position rows of (22) hold, and with Jacobian gains the rate rows.

    With OLQP gains a* = −κ L sin φ_c, b* = κ L cos φ_c the measured rates miss the rate
    relations (22h), (22j) by exactly (1 − κ)·(−L sin φ·φ̇) and (1 − κ)·(L cos φ·φ̇).
    """
    p = PARAMS
    rng = np.random.default_rng(100 + seed)
    q, dq = random_measurement(rng)
    phi = q[0]
    model = StackedModel(p, DT)
    a_star, b_star = PitchLinearization(p.axle_to_com, method).gains(phi)
    kappa = olqp_kappa() if method == "olqp" else 1.0
    L = p.axle_to_com
    assert a_star == pytest.approx(-kappa * L * math.sin(phi), rel=1e-13, abs=1e-16)
    assert b_star == pytest.approx(kappa * L * math.cos(phi), rel=1e-13, abs=1e-16)
    K = model.kinematics(a_star, b_star)
    assert K.shape == (len(KINEMATIC_RELATIONS), COORDINATE_COUNT)
    x = stack_state(measured_state(p, q, dq))
    np.testing.assert_allclose(K @ x[POSITION_INDEX], kinematic_constants(p, phi, a_star, b_star),
                               rtol=0, atol=1e-13)
    rate_mismatch = K @ x[VELOCITY_INDEX]
    expected = np.zeros(len(KINEMATIC_RELATIONS))
    expected[5] = (1.0 - kappa) * (-L * math.sin(phi) * dq[0])
    expected[6] = (1.0 - kappa) * (L * math.cos(phi) * dq[0])
    np.testing.assert_allclose(rate_mismatch, expected, rtol=0, atol=1e-13)
    if method == "jacobian":
        assert np.max(np.abs(rate_mismatch)) < 1e-13
    elif abs(dq[0]) > 0.1:
        # the OLQP mismatch is real: κ ≈ 0.99581 for ±0.2 rad, 41 samples
        assert np.max(np.abs(rate_mismatch)) > 1e-4 * abs(dq[0])


def test_kinematic_rows_are_the_relations_of_eq_22() -> None:
    """Each row of kinematics(a*, b*) is its relation of (22) written on the coordinates."""
    p = PARAMS
    R, W = p.wheel_radius, p.wheel_distance
    a_star, b_star = -0.03, 0.48
    K = StackedModel(p, DT).kinematics(a_star, b_star)
    expected = np.zeros((7, COORDINATE_COUNT))
    C = Coordinate
    expected[0, C.Z_R] = 1.0  # (22a-b)
    expected[1, C.Z_L] = 1.0
    expected[2, [C.S_R, C.THETA_R]] = [1.0, -R]  # (22c-d)
    expected[3, [C.S_L, C.THETA_L]] = [1.0, -R]
    expected[4, [C.PSI, C.THETA_R, C.THETA_L]] = [1.0, -R / W, R / W]  # (22e-f)
    expected[5, [C.Z_B, C.PHI]] = [1.0, -a_star]  # (22g-h)
    expected[6, [C.S_B, C.THETA_R, C.THETA_L, C.PHI]] = [1.0, -R / 2, -R / 2, -b_star]  # (22i-j)
    np.testing.assert_array_equal(K, expected)
    uncoupled = StackedModel(p, DT, couple_body_wheels=False).kinematics(a_star, b_star)
    np.testing.assert_array_equal(uncoupled, expected[:6])


def test_kinematics_does_not_keep_earlier_gains() -> None:
    """kinematics(a*, b*) depends only on its arguments, and the caller may modify its result."""
    model = StackedModel(PARAMS, DT)
    first = model.kinematics(-0.05, 0.45).copy()
    scratch = model.kinematics(0.3, 0.1)
    scratch[:] = 99.0
    np.testing.assert_array_equal(model.kinematics(-0.05, 0.45), first)


# --- the decomposition is exact (Dynamic Model Decomposition) -------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_body_and_wheels_recompose_the_full_model_in_planar_motion(seed: int) -> None:
    """With the full model's ground forces, (14) and the body's (6) reproduce its accelerations.

    In planar motion (θ̇_r = θ̇_l, no motor friction, no rolling resistance: the paper's
    (14c) has neither) the interaction forces follow from the wheels (14a–b) with
    z̈_j = 0 and s̈_j = Rθ̈_j; then (6a), (6b), (6d) at the actual φ must hold for the
    body accelerations implied by (4b–c).
    """
    p = PARAMS.replace(motor_viscous_friction=0.0, rolling_resistance_viscous=0.0,
                       rolling_resistance_coefficient=0.0)
    model = TWIPModel(p)
    rng = np.random.default_rng(200 + seed)
    phi, dphi, rate = rng.uniform(-0.6, 0.6), rng.uniform(-2.0, 2.0), rng.uniform(-20.0, 20.0)
    q = np.array([phi, rng.uniform(-3, 3), rng.uniform(-3, 3)])
    dq = np.array([dphi, rate, rate])
    tau = rng.uniform(-10.0, 10.0, 2)
    tau[1] = tau[0]  # equal torques keep the motion planar
    qdd = model.accelerations(q, dq, tau)
    ground = model.ground_forces(q, dq, tau)
    R, L, m_w, g = p.wheel_radius, p.axle_to_com, p.wheel_mass, p.gravity
    u_b = np.zeros(BODY_INPUT_SIZE)
    for j, (h, v, t) in enumerate(((BodyInput.H_R, BodyInput.V_R, BodyInput.TAU_R),
                                   (BodyInput.H_L, BodyInput.V_L, BodyInput.TAU_L))):
        f, n, theta_dd = ground.tangential[j], ground.normal[j], qdd[1 + j]
        # (14c) holds for the full model's tangential force
        assert p.wheel_inertia * theta_dd == pytest.approx(-f * R - tau[j], rel=1e-10, abs=1e-10)
        u_b[h] = f - m_w * R * theta_dd  # (14a) with s̈_j = R θ̈_j
        u_b[v] = n - m_w * g  # (14b) with z̈_j = 0
        u_b[t] = tau[j]
    phi_dd = qdd[0]
    s_dd = R / 2 * (qdd[1] + qdd[2]) + L * math.cos(phi) * phi_dd - L * math.sin(phi) * dphi**2
    z_dd = -L * math.sin(phi) * phi_dd - L * math.cos(phi) * dphi**2
    predicted = body_accelerations(p, phi, u_b)
    np.testing.assert_allclose(predicted[[0, 1, 3]], [s_dd, z_dd, phi_dd], rtol=1e-9, atol=1e-9)
    assert predicted[2] == pytest.approx(0.0, abs=1e-9)  # no yaw without a force difference
