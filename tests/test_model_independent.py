r"""Independent check of :mod:`twip.model` against a sympy derivation.

The dynamics are derived here from scratch with ``sympy.physics.mechanics`` (Kane's
method) over the full coordinates ``x, y, ψ, φ, θ_r, θ_l`` with the rolling
constraints as velocity constraints, from the geometry and inertia of the three rigid
bodies only; nothing is taken from ``model.py``. The ground reaction forces are derived
separately by Newton–Euler on the whole robot with the contact forces as unknowns.

Geometry: ground frame N (z up); heading frame A = N turned by ψ about N.z (x forward,
y left); body frame B = A pitched by φ about A.y (φ > 0 leans the CoM forward, the
long axis is B.z); wheel j = A turned by θ_j about A.y. The axle midpoint O is at
height R; the wheel centres are at O ∓ (W/2) A.y (right wheel on the −y side); the
body CoM is at O + L B.z; the contact point of wheel j is R below its centre.

The ground is the plane N.x–N.y, inclined by α: gravity is −g(sin α N.x + cos α N.z)
(the plane rises along N.x). The rolling resistance is a couple −R F_j A.y from the
ground on wheel j, F_j = c_v v_j + C_rr (m_b + 2 m_w) g cos α / 2 · tanh(v_j / v_ε),
v_j = R θ̇_j; in the Newton–Euler balance it is a moment from the ground.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from twip import RobotParams, TWIPModel

sp = pytest.importorskip(
    "sympy", reason='the symbolic derivation needs sympy: pip install "twip-mpc[symbolic]"'
)
import sympy.physics.mechanics as me  # noqa: E402

#: Relative tolerance of the agreement between the model and the derivation.
RELATIVE_TOLERANCE: float = 1e-9
#: Number of seeded random states of the agreement tests.
NUM_STATES: int = 20


@dataclass(frozen=True)
class Derivation:
    """Lambdified functions of the independent derivation."""

    mass_matrix: Any  # (q6, u6, params, inputs) -> (6, 6), rows for u = [φ̇, θ̇_r, θ̇_l, ẋ, ẏ, ψ̇]
    forcing: Any  # (q6, u6, params, inputs) -> (6, 1)
    contact_matrix: Any  # (q6, u6, du6, params, inputs) -> (6, 5) Newton–Euler in unknowns
    contact_offset: Any  # (q6, u6, du6, params, inputs) -> (6, 1) the rest
    holonomic_mass_matrix: Any  # (q3, dq3, params, inputs) -> (3, 3), the "wrong" model
    holonomic_rest: Any  # (q3, dq3, params, inputs) -> (3, 1)


@functools.lru_cache(maxsize=1)
def derive() -> Derivation:
    """Derive the equations of motion and the contact-force equations once."""
    t = me.dynamicsymbols._t
    x, y, psi, phi, th_r, th_l = me.dynamicsymbols("x y psi phi theta_r theta_l")
    u_x, u_y, u_psi, u_phi, u_r, u_l = me.dynamicsymbols("u_x u_y u_psi u_phi u_r u_l")
    params = sp.symbols("m_b m_w I_xx I_yy I_zz I_w I_wd W L R g b c_v C_rr v_eps alpha")
    m_b, m_w, I_xx, I_yy, I_zz, I_w, I_wd, W, L, R, g, b, c_v, C_rr, v_eps, alpha = params
    inputs = sp.symbols("tau_r tau_l f_x f_y f_z p_x p_y p_z")
    tau_r, tau_l, f_x, f_y, f_z, p_x, p_y, p_z = inputs

    N = me.ReferenceFrame("N")
    A = N.orientnew("A", "Axis", (psi, N.z))
    B = A.orientnew("B", "Axis", (phi, A.y))
    wheel_r = A.orientnew("Wr", "Axis", (th_r, A.y))
    wheel_l = A.orientnew("Wl", "Axis", (th_l, A.y))
    A.set_ang_vel(N, u_psi * N.z)
    B.set_ang_vel(A, u_phi * A.y)
    wheel_r.set_ang_vel(A, u_r * A.y)
    wheel_l.set_ang_vel(A, u_l * A.y)

    origin = me.Point("origin")
    origin.set_vel(N, 0)
    O = origin.locatenew("O", x * N.x + y * N.y + R * N.z)
    O.set_vel(N, u_x * N.x + u_y * N.y)
    G = O.locatenew("G", L * B.z)
    G.v2pt_theory(O, N, B)
    C_r = O.locatenew("C_r", -W / 2 * A.y)
    C_r.v2pt_theory(O, N, A)
    C_l = O.locatenew("C_l", W / 2 * A.y)
    C_l.v2pt_theory(O, N, A)
    P = O.locatenew("P", p_x * B.x + p_y * B.y + p_z * B.z)
    P.v2pt_theory(O, N, B)
    K_r = C_r.locatenew("K_r", -R * N.z)  # contact points
    K_l = C_l.locatenew("K_l", -R * N.z)

    body = me.RigidBody("body", G, B, m_b, (me.inertia(B, I_xx, I_yy, I_zz), G))
    right = me.RigidBody("right", C_r, wheel_r, m_w, (me.inertia(A, I_wd, I_w, I_wd), C_r))
    left = me.RigidBody("left", C_l, wheel_l, m_w, (me.inertia(A, I_wd, I_w, I_wd), C_l))
    bodies = [body, right, left]

    motor_r = tau_r + b * (u_r - u_phi)  # torque of motor r on the body, friction included
    motor_l = tau_l + b * (u_l - u_phi)
    push = f_x * A.x + f_y * A.y + f_z * A.z
    down = -(sp.sin(alpha) * N.x + sp.cos(alpha) * N.z)  # direction of gravity

    def rolling(speed: Any) -> Any:
        load = C_rr * (m_b + 2 * m_w) * g * sp.cos(alpha) / 2
        return c_v * R * speed + load * sp.tanh(R * speed / v_eps)

    couple_r = -R * rolling(u_r) * A.y  # from the ground on each wheel
    couple_l = -R * rolling(u_l) * A.y
    loads = [
        (G, m_b * g * down),
        (C_r, m_w * g * down),
        (C_l, m_w * g * down),
        (B, (motor_r + motor_l) * A.y),
        (wheel_r, -motor_r * A.y + couple_r),
        (wheel_l, -motor_l * A.y + couple_l),
        (P, push),
    ]

    v = R / 2 * (u_r + u_l)
    kane = me.KanesMethod(
        N,
        q_ind=[x, y, psi, phi, th_r, th_l],
        u_ind=[u_phi, u_r, u_l],
        u_dependent=[u_x, u_y, u_psi],
        kd_eqs=[
            x.diff(t) - u_x,
            y.diff(t) - u_y,
            psi.diff(t) - u_psi,
            phi.diff(t) - u_phi,
            th_r.diff(t) - u_r,
            th_l.diff(t) - u_l,
        ],
        velocity_constraints=[
            u_x - v * sp.cos(psi),
            u_y - v * sp.sin(psi),
            u_psi - R / W * (u_r - u_l),
        ],
    )
    kane.kanes_equations(bodies, loads)

    q6 = [x, y, psi, phi, th_r, th_l]
    u6 = [u_phi, u_r, u_l, u_x, u_y, u_psi]

    # Newton–Euler on the whole robot, unknowns [f_r, f_l, Λ, n_r, n_l]: forces in A,
    # and moments about the axle midpoint O (a moving point: Σ M_O = Σ dH_G/dt + r_OG ×
    # m a_G). The lateral force only enters through its total Λ (both contacts lie on
    # the axle line, R below O), so each wheel carries Λ/2 here.
    f_r, f_l, lateral, n_r, n_l = unknowns = sp.symbols("f_r f_l Lambda n_r n_l")
    contact_r = f_r * A.x + lateral / 2 * A.y + n_r * A.z
    contact_l = f_l * A.x + lateral / 2 * A.y + n_l * A.z
    force_balance = contact_r + contact_l + push
    moment_balance = (
        K_r.pos_from(O).cross(contact_r)
        + K_l.pos_from(O).cross(contact_l)
        + P.pos_from(O).cross(push)
        + couple_r
        + couple_l
    )
    for part in bodies:
        weight = part.mass * g * down
        inertial = -part.mass * part.masscenter.acc(N)
        force_balance += weight + inertial
        moment_balance += part.masscenter.pos_from(O).cross(weight + inertial)
        moment_balance -= part.angular_momentum(part.masscenter, N).dt(N)
    balance = sp.Matrix([*force_balance.to_matrix(A), *moment_balance.to_matrix(A)])
    du6 = sp.symbols("du0:6")
    balance = me.msubs(
        balance, dict(zip([u.diff(t) for u in u6], du6, strict=True)), kane.kindiffdict()
    )
    contact_matrix = balance.jacobian(unknowns)
    contact_offset = me.msubs(balance, dict.fromkeys(unknowns, 0))

    # The "wrong" model: the rolling constraints substituted into the kinetic energy as
    # if they were holonomic, then Lagrange's equations in q = [φ, θ_r, θ_l] alone.
    qs = sp.symbols("q0:3")
    dqs = sp.symbols("dq0:3")
    plain = {phi: qs[0], th_r: qs[1], th_l: qs[2], psi: R / W * (qs[1] - qs[2])}
    speeds = {u_phi: dqs[0], u_r: dqs[1], u_l: dqs[2]}
    v_plain = R / 2 * (dqs[1] + dqs[2])
    speeds.update(
        {
            u_x: v_plain * sp.cos(psi),
            u_y: v_plain * sp.sin(psi),
            u_psi: R / W * (dqs[1] - dqs[2]),
        }
    )

    def to_plain(expr: sp.Expr) -> sp.Expr:
        return me.msubs(me.msubs(expr, speeds), plain)

    kinetic = to_plain(sum(part.kinetic_energy(N) for part in bodies))
    generalized = [sp.S.Zero] * 3
    for where, load in loads:
        velocity = where.vel(N) if isinstance(where, me.Point) else where.ang_vel_in(N)
        velocity = velocity.subs(speeds)
        for k in range(3):
            generalized[k] += to_plain(load.dot(velocity.diff(dqs[k], N)))
    holonomic_mass = sp.hessian(kinetic, dqs)
    holonomic_rest = sp.Matrix(
        [
            sum(kinetic.diff(dqs[k]).diff(qs[j]) * dqs[j] for j in range(3))
            - kinetic.diff(qs[k])
            - generalized[k]
            for k in range(3)
        ]
    )

    def lam(args: list[Any], expr: sp.Matrix) -> Any:
        return sp.lambdify(args, expr, modules="numpy", cse=True)

    return Derivation(
        mass_matrix=lam([q6, u6, params, inputs], kane.mass_matrix),
        forcing=lam([q6, u6, params, inputs], kane.forcing),
        contact_matrix=lam([q6, u6, du6, params, inputs], contact_matrix),
        contact_offset=lam([q6, u6, du6, params, inputs], contact_offset),
        holonomic_mass_matrix=lam([qs, dqs, params, inputs], holonomic_mass),
        holonomic_rest=lam([qs, dqs, params, inputs], holonomic_rest),
    )


@pytest.fixture(scope="module")
def derivation() -> Derivation:
    return derive()


# --- helpers ------------------------------------------------------------------------------


def param_vector(p: RobotParams) -> list[float]:
    """Return the parameters in the order of the derivation's symbols."""
    return [
        p.body_mass,
        p.wheel_mass,
        p.body_inertia_xx,
        p.body_inertia_yy,
        p.body_inertia_zz,
        p.wheel_inertia,
        p.wheel_diametral_inertia,
        p.wheel_distance,
        p.axle_to_com,
        p.wheel_radius,
        p.gravity,
        p.motor_viscous_friction,
        p.rolling_resistance_viscous,
        p.rolling_resistance_coefficient,
        p.rolling_resistance_speed,
    ]


def full_speeds(p: RobotParams, psi: float, dq: np.ndarray) -> list[float]:
    """Return u = [φ̇, θ̇_r, θ̇_l, ẋ, ẏ, ψ̇] satisfying the rolling constraints."""
    v = p.wheel_radius / 2.0 * (dq[1] + dq[2])
    yaw_rate = p.wheel_radius / p.wheel_distance * (dq[1] - dq[2])
    return [dq[0], dq[1], dq[2], v * np.cos(psi), v * np.sin(psi), yaw_rate]


@dataclass(frozen=True)
class Case:
    """One random test case: parameters, state, torques and a push."""

    params: RobotParams
    psi: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    force: np.ndarray
    point: np.ndarray
    incline: float = 0.0

    @property
    def parameters(self) -> list[float]:
        """Return the parameter values in the order of the derivation's symbols."""
        return [*param_vector(self.params), self.incline]

    def model(self) -> TWIPModel:
        """Return the model under test on this case's ground."""
        return TWIPModel(self.params, incline=self.incline)

    @property
    def inputs(self) -> list[float]:
        """Return [τ_r, τ_l, force, point] in the order of the derivation's symbols."""
        return [*self.tau, *self.force, *self.point]

    @property
    def q6(self) -> list[float]:
        """Return the full coordinates [x, y, ψ, φ, θ_r, θ_l] (x, y are arbitrary)."""
        return [0.3, -0.2, self.psi, *self.q]


def random_params(rng: np.random.Generator) -> RobotParams:
    """Return physically valid random parameters (the body is a random solid box)."""
    body_mass = rng.uniform(5.0, 30.0)
    depth, width, height = rng.uniform(0.1, 1.2, 3)
    wheel_mass = rng.uniform(0.5, 5.0)
    radius = rng.uniform(0.05, 0.3)
    wheel_inertia = rng.uniform(0.3, 0.5) * wheel_mass * radius**2
    return RobotParams(
        body_mass=body_mass,
        wheel_mass=wheel_mass,
        body_inertia_xx=body_mass * (width**2 + height**2) / 12.0,
        body_inertia_yy=body_mass * (depth**2 + height**2) / 12.0,
        body_inertia_zz=body_mass * (depth**2 + width**2) / 12.0,
        wheel_inertia=wheel_inertia,
        wheel_diametral_inertia=rng.uniform(0.5, 1.0) * wheel_inertia,
        wheel_distance=rng.uniform(0.2, 0.8),
        axle_to_com=rng.uniform(0.1, 1.0),
        wheel_radius=radius,
        gravity=rng.uniform(1.0, 20.0),
        motor_viscous_friction=rng.uniform(0.0, 0.5),
        rolling_resistance_viscous=rng.uniform(0.0, 10.0),
        rolling_resistance_coefficient=rng.uniform(0.0, 0.1),
        rolling_resistance_speed=rng.uniform(0.01, 2.0),
    )


def random_cases(seed: int = 20240601) -> list[Case]:
    """Return seeded random cases: tilted, pitching and turning, with random pushes."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(NUM_STATES):
        params = RobotParams() if i == 0 else random_params(rng)
        phi = rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 1.2)
        dth_r, dth_l = rng.uniform(-15.0, 15.0, 2)
        if abs(dth_r - dth_l) < 1.0:
            dth_l = dth_r - 2.0
        cases.append(
            Case(
                params=params,
                psi=rng.uniform(-np.pi, np.pi),
                q=np.array([phi, *rng.uniform(-3.0, 3.0, 2)]),
                dq=np.array([rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 3.0), dth_r, dth_l]),
                tau=rng.uniform(-12.0, 12.0, 2),
                force=rng.uniform(-150.0, 150.0, 3),
                point=np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.2, 1.5)]),
                incline=0.0 if i == 0 else float(rng.uniform(-0.4, 0.4)),
            )
        )
    return cases


CASES = random_cases()


def independent_speed_rates(derivation: Derivation, case: Case) -> np.ndarray:
    """Return du = d/dt [φ̇, θ̇_r, θ̇_l, ẋ, ẏ, ψ̇] from Kane's equations."""
    p = case.parameters
    u = full_speeds(case.params, case.psi, case.dq)
    mass = np.asarray(derivation.mass_matrix(case.q6, u, p, case.inputs), dtype=float)
    forcing = np.asarray(derivation.forcing(case.q6, u, p, case.inputs), dtype=float)
    return np.linalg.solve(mass, forcing.ravel())


def independent_ground_forces(
    derivation: Derivation, case: Case
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Return (tangential, normal, lateral, residual) from Newton–Euler on the robot.

    Six balance equations for five unknowns: the least-squares residual must vanish,
    which also checks the accelerations.
    """
    p = case.parameters
    u = full_speeds(case.params, case.psi, case.dq)
    du = independent_speed_rates(derivation, case)
    matrix = np.asarray(derivation.contact_matrix(case.q6, u, du, p, case.inputs), dtype=float)
    offset = np.asarray(
        derivation.contact_offset(case.q6, u, du, p, case.inputs), dtype=float
    ).ravel()
    solution, *_ = np.linalg.lstsq(matrix, -offset, rcond=None)
    residual = float(np.max(np.abs(matrix @ solution + offset)))
    return solution[:2], solution[3:], float(solution[2]), residual


def holonomic_equations(derivation: Derivation, case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Return (M, rest) of the wrong model M q̈ + rest = 0."""
    if case.incline != 0.0:
        raise ValueError("the holonomic comparison is made on flat ground (its ψ is θ-bound)")
    p = case.parameters
    args = (case.q, case.dq, p, case.inputs)
    mass = np.asarray(derivation.holonomic_mass_matrix(*args), dtype=float)
    rest = np.asarray(derivation.holonomic_rest(*args), dtype=float).ravel()
    return mass, rest


def relative_error(got: np.ndarray, expected: np.ndarray) -> float:
    """Return max |got − expected| relative to max(1, max |expected|)."""
    expected = np.asarray(expected, dtype=float)
    scale = max(1.0, float(np.max(np.abs(expected))))
    return float(np.max(np.abs(np.asarray(got) - expected))) / scale


# --- tests ------------------------------------------------------------------------------


def test_rolling_constraints_stop_the_contact_points() -> None:
    """The velocity constraints used in the derivation make both contact points still."""
    t = me.dynamicsymbols._t
    psi, th_r, th_l = me.dynamicsymbols("psi theta_r theta_l")
    W, R = sp.symbols("W R", positive=True)
    N = me.ReferenceFrame("N")
    A = N.orientnew("A", "Axis", (psi, N.z))
    v = R / 2 * (th_r.diff(t) + th_l.diff(t))
    O = me.Point("O")
    O.set_vel(N, v * sp.cos(psi) * N.x + v * sp.sin(psi) * N.y)
    A.set_ang_vel(N, R / W * (th_r.diff(t) - th_l.diff(t)) * N.z)
    for side, theta in ((-1, th_r), (1, th_l)):
        wheel = A.orientnew("Wj", "Axis", (theta, A.y))
        centre = O.locatenew("C", side * W / 2 * A.y)
        centre.v2pt_theory(O, N, A)
        contact = centre.locatenew("K", -R * N.z)
        contact.v2pt_theory(centre, N, wheel)
        assert sp.simplify(contact.vel(N).to_matrix(N)) == sp.zeros(3, 1)


@pytest.mark.parametrize("index", range(NUM_STATES))
def test_accelerations_match_independent_derivation(derivation: Derivation, index: int) -> None:
    """TWIPModel.accelerations equals Kane's equations at a random tilted turning state."""
    case = CASES[index]
    expected = independent_speed_rates(derivation, case)[:3]
    got = case.model().accelerations(case.q, case.dq, case.tau, case.force, case.point,
                                     psi=case.psi)
    assert relative_error(got, expected) < RELATIVE_TOLERANCE


@pytest.mark.parametrize("index", range(NUM_STATES))
def test_state_derivative_matches_independent_derivation(
    derivation: Derivation, index: int
) -> None:
    """state_derivative gives Kane's accelerations and the rolling kinematics ẋ, ẏ, ψ̇."""
    case = CASES[index]
    du = independent_speed_rates(derivation, case)
    u = full_speeds(case.params, case.psi, case.dq)
    state = np.array([*case.q6[:3], *case.q, *case.dq])
    pushes = np.array([[*case.force, *case.point]])
    got = case.model().state_derivative(0.0, state, case.tau, pushes)
    expected = np.array([u[3], u[4], u[5], *case.dq, *du[:3]])
    assert relative_error(got, expected) < RELATIVE_TOLERANCE


def test_two_simultaneous_pushes_match_independent_derivation(derivation: Derivation) -> None:
    """Two pushes given as (2, 3) arrays act as the sum of their separate effects."""
    case = CASES[3]
    other = Case(
        case.params,
        case.psi,
        case.q,
        case.dq,
        np.zeros(2),
        np.array([-40.0, 25.0, 60.0]),
        np.array([0.1, -0.2, 0.4]),
    )
    # superposition: Kane(push1 + tau) + Kane(push2) - Kane(no push, no tau)
    none = Case(case.params, case.psi, case.q, case.dq, np.zeros(2), np.zeros(3), np.zeros(3))
    expected = (
        independent_speed_rates(derivation, case)
        + independent_speed_rates(derivation, other)
        - independent_speed_rates(derivation, none)
    )[:3]
    got = case.model().accelerations(
        case.q,
        case.dq,
        case.tau,
        np.vstack([case.force, other.force]),
        np.vstack([case.point, other.point]),
        psi=case.psi,
    )
    assert relative_error(got, expected) < RELATIVE_TOLERANCE


@pytest.mark.parametrize("index", range(NUM_STATES))
def test_ground_forces_match_newton_euler(derivation: Derivation, index: int) -> None:
    """Tangential, normal and total lateral ground forces equal Newton–Euler's."""
    case = CASES[index]
    tangential, normal, lateral, residual = independent_ground_forces(derivation, case)
    scale = case.params.total_mass * case.params.gravity
    assert residual < RELATIVE_TOLERANCE * max(scale, float(np.max(np.abs(normal))))
    got = case.model().ground_forces(case.q, case.dq, case.tau, case.force, case.point,
                                     psi=case.psi)
    assert relative_error(got.tangential, tangential) < RELATIVE_TOLERANCE
    assert relative_error(got.normal, normal) < RELATIVE_TOLERANCE
    assert relative_error([got.lateral], [lateral]) < RELATIVE_TOLERANCE


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_turn_at_speed_loads_the_outer_wheel(derivation: Derivation, direction: float) -> None:
    """A left turn forward loads the right (outer) wheel more, a right turn the left one."""
    params = RobotParams()
    # upright, 1.5 m/s forward, turning at 1.2 rad/s to the left (direction = 1)
    v, yaw_rate = 1.5, direction * 1.2
    half = yaw_rate * params.wheel_distance / 2.0
    dq = np.array([0.0, (v + half) / params.wheel_radius, (v - half) / params.wheel_radius])
    case = Case(params, 0.0, np.zeros(3), dq, np.zeros(2), np.zeros(3), np.zeros(3))
    _, normal, lateral, _ = independent_ground_forces(derivation, case)
    got = TWIPModel(params).ground_forces(case.q, case.dq, case.tau)
    outer, inner = (0, 1) if direction > 0 else (1, 0)
    assert normal[outer] > normal[inner] + 1.0
    assert got.normal[outer] > got.normal[inner] + 1.0
    assert np.sum(got.normal) == pytest.approx(params.total_mass * params.gravity, rel=1e-12)
    # the ground pushes the robot towards the centre of the turn
    assert np.sign(got.lateral) == np.sign(yaw_rate) == np.sign(lateral)


def test_holonomic_substitution_matches_when_not_turning_or_upright(
    derivation: Derivation,
) -> None:
    """The wrong model agrees with TWIPModel when ψ̇ = 0 or φ = 0: the test is fair."""
    for case in CASES[:5]:
        straight = Case(
            case.params,
            case.psi,
            case.q,
            np.array([case.dq[0], case.dq[1], case.dq[1]]),
            case.tau,
            case.force,
            case.point,
        )
        upright = Case(
            case.params,
            case.psi,
            np.array([0.0, *case.q[1:]]),
            case.dq,
            case.tau,
            case.force,
            case.point,
        )
        for variant in (straight, upright):
            mass, rest = holonomic_equations(derivation, variant)
            wrong = np.linalg.solve(mass, -rest)
            model = TWIPModel(variant.params)
            got = model.accelerations(
                variant.q, variant.dq, variant.tau, variant.force, variant.point
            )
            assert relative_error(got, wrong) < RELATIVE_TOLERANCE


@pytest.mark.parametrize("index", range(5))
def test_holonomic_substitution_is_caught(derivation: Derivation, index: int) -> None:
    """Substituting the rolling constraints into the Lagrangian misses two terms.

    On a tilted, turning state the wrong model's accelerations differ from TWIPModel's
    far beyond the test tolerance, and its equations evaluated at TWIPModel's
    accelerations leave exactly −m_b L sinφ ψ̇² (forward) and m_b L sinφ v ψ̇ (yaw)
    unbalanced, mapped to q by the transpose of u = T q̇.
    """
    case = dataclasses.replace(CASES[index], incline=0.0)
    p = case.params
    mass, rest = holonomic_equations(derivation, case)
    wrong = np.linalg.solve(mass, -rest)
    model = TWIPModel(p)
    got = model.accelerations(case.q, case.dq, case.tau, case.force, case.point)
    assert relative_error(got, wrong) > 1e4 * RELATIVE_TOLERANCE
    # the inertia matrix is the same; only the velocity terms differ
    assert relative_error(model.mass_matrix(case.q[0]), mass) < RELATIVE_TOLERANCE
    R, W = p.wheel_radius, p.wheel_distance
    T = np.array([[0.0, R / 2, R / 2], [0.0, R / W, -R / W], [1.0, 0.0, 0.0]])
    v, yaw_rate, _ = T @ case.dq
    mbl_s = p.body_mass * p.axle_to_com * np.sin(case.q[0])
    # wrong equations at the true accelerations: (wrong − true) forward term, yaw term
    missing_u = np.array([mbl_s * yaw_rate**2, -mbl_s * v * yaw_rate, 0.0])
    assert relative_error(mass @ got + rest, T.T @ missing_u) < RELATIVE_TOLERANCE
    assert np.max(np.abs(missing_u)) > 1e-2
