r"""The conventional whole-body linear MPC that the paper argues against (Sec. I, III-B).

Instead of decomposing the robot, each tick linearizes the full-order model (2) of
[`twip.model`][twip.model] at the *current* state $x_0$ and the previously applied torques
$u_0$, on the reduced state

$$
x = [\phi, \theta_r, \theta_l, \dot\phi, \dot\theta_r, \dot\theta_l], \qquad
\dot x \approx A x + B u + c, \quad c = f(x_0, u_0) - A x_0 - B u_0,
$$

with the motor torques $u = \tau = [\tau_r, \tau_l]$ as inputs and the Jacobians
computed analytically
([`FullOrderLinearization`][twip.controllers.wholebody_mpc.FullOrderLinearization]; the motors'
viscous friction of
the model is included). One augmented matrix exponential gives the zero-order-hold
discretization at the same $\Delta t$ as the DMD-MPC,

$$
\exp\left(\begin{bmatrix} A & B & c \\ 0 & 0 & 0 \end{bmatrix}\Delta t\right)
= \begin{bmatrix} A_d & B_d & c_d \\ 0 & I & 0 \\ 0 & 0 & 1 \end{bmatrix}.
$$

The cost is (18) on the body state (3), obtained from $x$ by the exact kinematics
(4) linearized at $x_0$
([`compute_body_output`][twip.controllers.wholebody_mpc.compute_body_output]; exact at k = 1), with
the
same weights, torque weight and pitch reference (19) as
[`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC]. The
constraints are the torque limits (23c) for k = 1..N−1 and the motor-speed limits
(23d) for k = 2..N; there is no friction cone: the ground forces are not variables of
this model. The states are eliminated (condensed form), leaving the 2(N−1) torques as
the QP's variables:

$$
X = X_{free} + \Gamma U, \qquad
\min_U \tfrac12 U^\top H U + g^\top U \quad\text{s.t.}\quad
|U| \le \tau_{max}, \;\; |M X| \le \omega_{max},
$$

with $X_{free}$ the response to $x_0$ and $c_d$ and $\Gamma$ the
block lower-triangular matrix of $A_d^j B_d$. The QP's arrays are allocated once
and overwritten each tick, but every number in them changes: the Jacobians, the
matrix exponential and the condensation are recomputed from the state, where the
decomposed model of the paper only rescales a few entries of its $B_d(\phi_c)$.
The per-tick update ([`condense`][twip.controllers.wholebody_mpc.condense]: Jacobians, exponential,
condensation) is one
kernel compiled by numba like the DMD-MPC's (`twip._jit`; ``TWIP_NO_NUMBA=1`` runs
the same source in numpy). *Build* time is everything from the call to the solver
(validation, reference (19), the update); *solve* time is the solver call.
A failed QP falls back to the previous plan, shifted by the time since it was made
(zero torque before any plan), with a warning; ``strict=True`` raises instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip._jit import ENABLED, announce_compilation, jit, matmul, matvec
from twip.config_io import ConfigRecord
from twip.decomposition import zoh_discretize
from twip.exceptions import ParameterError
from twip.mpc.config import check_horizon_settings, check_moved_keys
from twip.mpc.daqp_c import DaqpCall, call_daqp, daqp_library, result_flags
from twip.mpc.fused import entry_point
from twip.mpc.horizon import fill_body_reference, pitch_settings
from twip.mpc.template import MPCTemplate, _clock
from twip.params import RobotParams
from twip.references import BODY_STATE_SIZE, Body
from twip.solvers import BIG, DAQP_STATUS, SOLVERS, DaqpSolver, QPResult, build_solver
from twip.tuning import wholebody_defaults
from twip.validation import check_magnitude

FloatArray = NDArray[np.float64]

_BIG: float = BIG  # a module global the kernel reads as a constant
#: TOML table that holds the whole-body MPC settings in a configuration file.
WHOLEBODY_TABLE: str = "wholebody-mpc"


class Reduced(IntEnum):
    """Indices of the reduced state ``[q, dq]`` of `twip.model.TWIPModel.linearize`."""

    PHI = 0  #: pitch φ [rad]
    THETA_R = 1  #: right wheel angle θ_r [rad]
    THETA_L = 2  #: left wheel angle θ_l [rad]
    DPHI = 3  #: φ̇ [rad/s]
    DTHETA_R = 4  #: θ̇_r [rad/s]
    DTHETA_L = 5  #: θ̇_l [rad/s]


#: Length of the reduced state.
REDUCED_SIZE: int = len(Reduced)
#: Number of inputs, the motor torques ``[τ_r, τ_l]``.
INPUT_SIZE: int = 2


def _dense_solver_names() -> tuple[str, ...]:
    return tuple(name for name, (kind, _) in SOLVERS.items() if kind == "dense")


@dataclass(frozen=True)
class WholeBodyMPCConfig(ConfigRecord):
    r"""Settings of `WholeBodyMPC`; the defaults are those of the DMD-MPC.

    Attributes:
        horizon: Number of horizon states N (k = 1..N; k = 1 is the measurement).
        sampling_period: Δt of the prediction model in [s].
        control_period: Period of the control loop in [s].
        state_weights: Diagonal of Q in (18) for the body state
            ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]`` in SI units (1/m², 1/rad², ...),
            the same as [`twip.mpc.MPCConfig.state_weights`][twip.mpc.config.MPCConfig].
        torque_weight: Diagonal of R in (18) in [1/(N·m)²].
        pitch_gain_p: k_p of the pitch reference (19) in [rad/m].
        pitch_gain_d: k_d of (19) in [rad·s/m].
        pitch_reference: Replace the reference's pitch column by (19).
        pitch_reference_limit: Clip the pitch reference (19) to ±this lean in [rad];
            ``None`` for no clipping.
        position_error_limit: Clip the position error of (19) to ±this distance in
            [m], as in [`twip.mpc.MPCConfig`][twip.mpc.config.MPCConfig]; ``None`` for no clipping.
        motor_speed_limit: Impose (23d) for k = 2..N.
        solver: Dense QP solver (``"daqp"`` or ``"quadprog"``).
        strict: Raise [`SolverError`][twip.exceptions.SolverError] when a QP fails instead of
            falling back.
        fallback: What a failed tick applies: ``"lqr"`` (the default) or
            ``"shifted-plan"``, as in [`twip.mpc.MPCConfig`][twip.mpc.config.MPCConfig].
    """

    horizon: int = 6
    sampling_period: float = 0.1
    control_period: float = 0.01
    state_weights: tuple[float, ...] = (10.0, 0.0, 100.0, 1.0e4, 10.0, 0.0, 10.0, 3.0)
    torque_weight: float = 0.1
    pitch_gain_p: float = 0.3
    pitch_gain_d: float = 0.3
    pitch_reference: bool = True
    pitch_reference_limit: float | str | None = None
    position_error_limit: float | None = None
    motor_speed_limit: bool = True
    solver: str = "daqp"
    strict: bool = False
    fallback: str = "lqr"

    TABLE = WHOLEBODY_TABLE

    @classmethod
    def from_dict(cls, mapping: Any) -> Any:
        """Build the settings from a dict (``position_reference`` moved to the scenario)."""
        check_moved_keys(mapping, f"[{cls.TABLE}]")
        return super().from_dict(mapping)

    def __post_init__(self) -> None:
        check_horizon_settings(self)
        dense = _dense_solver_names()
        if self.solver not in dense:
            raise ParameterError("solver", self.solver,
                                 f"a dense QP solver for the condensed QP: {', '.join(dense)}")



class FullOrderLinearization:
    r"""Analytic Jacobians of the full-order dynamics (2) of `twip.model.TWIPModel`.

    The model is written in the generalized speeds $[v, \omega, \dot\phi]$
    (see [`twip.model`][twip.model]): with $\bar\tau_j = \tau_j + b(\dot\theta_j -
    \dot\phi)$, the generalized forces

    $$
    \begin{aligned}
    F_v &= -\frac{\bar\tau_r + \bar\tau_l}{R} + m_b L s(\dot\phi^2 + \omega^2) \\
    F_\omega &= -\frac{W}{2R}(\bar\tau_r - \bar\tau_l)
        - 2 k_{xz} s c \dot\phi\omega - m_b L s v\omega \\
    F_\phi &= \bar\tau_r + \bar\tau_l + k_{xz} s c \omega^2 + m_b g L s
    \end{aligned}
    $$

    plus the rolling resistance $F_j$ of the wheels
    ([`twip.model.TWIPModel.rolling_resistance`][twip.model.TWIPModel.rolling_resistance]):
    $-(F_r + F_l)$ on $F_v$ and
    $-\tfrac{W}{2}(F_r - F_l)$ on $F_\omega$

    give $[\dot v, \ddot\phi] = M_2(\phi)^{-1}[F_v, F_\phi]$ with
    $M_2 = [[m_v, m_b L c], [m_b L c, J]]$ and
    $\dot\omega = F_\omega / I_\omega(\phi)$; the Jacobians follow by the
    chain rule, $\partial M_2^{-1}/\partial\phi = -M_2^{-1} M_2' M_2^{-1}$.

    Args:
        params: Robot parameters.
    """

    def __init__(self, params: RobotParams) -> None:
        self.params = params
        self.constants = model_constants(params)

    def compute(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        r"""Return (A, B, f) of $\dot x = f(x, u)$ at ``(x, u)``.

        Args:
            x: Reduced state (6,) ordered as [`Reduced`][twip.controllers.wholebody_mpc.Reduced], in
                [rad] and [rad/s].
            u: Torques ``[τ_r, τ_l]`` (2,) in [N·m].

        Returns:
            A (6, 6) in [1/s] and [1/s²], B (6, 2) in [rad/(s²·N·m)], and f(x, u) (6,).
        """
        A = np.zeros((REDUCED_SIZE, REDUCED_SIZE))
        B = np.zeros((REDUCED_SIZE, INPUT_SIZE))
        f = np.zeros(REDUCED_SIZE)
        fill_linearization(A, B, f, np.asarray(x, dtype=np.float64),
                           np.asarray(u, dtype=np.float64), self.constants)
        return A, B, f


def model_constants(params: RobotParams) -> FloatArray:
    """Return the constants of the full-order model that the kernels take, as an array.

    ``[R, W, b, m_b L, m_b g L, m_v, J, I_ω0, k_xz, c_v, C_rr m g / 2, v_ε]``: wheel
    radius in [m], wheel distance in [m], motor viscous friction in [N·m·s/rad], then
    the mass and inertia terms of [`twip.model`][twip.model] in [kg·m], [N·m], [kg] and
    [kg·m²], then the rolling resistance: viscous in [N·s/m], Coulomb force per wheel
    in [N], transition speed in [m/s] (flat ground).
    """
    p = params
    yaw0 = (p.body_inertia_zz + p.wheel_mass * p.wheel_distance**2 / 2.0
            + p.wheel_inertia * p.wheel_distance**2 / (2.0 * p.wheel_radius**2)
            + 2.0 * p.wheel_diametral_inertia)
    return np.array([
        p.wheel_radius,
        p.wheel_distance,
        p.motor_viscous_friction,
        p.body_mass * p.axle_to_com,
        p.body_mass * p.gravity * p.axle_to_com,
        p.body_mass + 2.0 * p.wheel_mass + 2.0 * p.wheel_inertia / p.wheel_radius**2,
        p.body_inertia_yy + p.body_mass * p.axle_to_com**2,
        yaw0,
        p.body_inertia_xx - p.body_inertia_zz + p.body_mass * p.axle_to_com**2,
        p.rolling_resistance_viscous,
        p.rolling_resistance_coefficient * p.total_mass * p.gravity / 2.0,
        p.rolling_resistance_speed,
    ])


# --- kernels (numba-compatible; compiled by twip._jit) -----------------------------------


@jit
def fill_linearization(A, B, f, x, u, constants):
    """Write A (6, 6), B (6, 2) and f (6,) of `FullOrderLinearization` at (x, u)."""
    R, W, b = constants[0], constants[1], constants[2]
    mbL, mbgL, mv, J = constants[3], constants[4], constants[5], constants[6]
    yaw0, kxz = constants[7], constants[8]
    phi, dphi, dth_r, dth_l = x[0], x[3], x[4], x[5]
    s, c = np.sin(phi), np.cos(phi)
    rho, half, k2 = R / W, 0.5 * R, 0.5 * W / R
    v = half * (dth_r + dth_l)
    w = rho * (dth_r - dth_l)
    tr = u[0] + b * (dth_r - dphi)
    tl = u[1] + b * (dth_l - dphi)
    sc, c2s2 = s * c, c * c - s * s
    F_v = -(tr + tl) / R + mbL * s * (dphi * dphi + w * w)
    F_w = -k2 * (tr - tl) - 2.0 * kxz * sc * dphi * w - mbL * s * v * w
    F_p = tr + tl + kxz * sc * w * w + mbgL * s
    # rolling resistance F_j(R θ̇_j) and its slope dF_j/dθ̇_j
    cv, coulomb, speed = constants[9], constants[10], constants[11]
    t_r, t_l = np.tanh(R * dth_r / speed), np.tanh(R * dth_l / speed)
    roll_r = cv * R * dth_r + coulomb * t_r
    roll_l = cv * R * dth_l + coulomb * t_l
    droll_r = R * (cv + coulomb / speed * (1.0 - t_r * t_r))
    droll_l = R * (cv + coulomb / speed * (1.0 - t_l * t_l))
    F_v -= roll_r + roll_l
    F_w -= 0.5 * W * (roll_r - roll_l)
    # ∂[F_v, F_ω, F_φ] / ∂[φ, φ̇, θ̇_r, θ̇_l, τ_r, τ_l]
    D = np.empty((3, 6))
    D[0, 0] = mbL * c * (dphi * dphi + w * w)
    D[0, 1] = 2.0 * b / R + 2.0 * mbL * s * dphi
    D[0, 2] = -b / R + 2.0 * mbL * s * w * rho
    D[0, 3] = -b / R - 2.0 * mbL * s * w * rho
    D[0, 4] = D[0, 5] = -1.0 / R
    D[1, 0] = -2.0 * kxz * c2s2 * dphi * w - mbL * c * v * w
    D[1, 1] = -2.0 * kxz * sc * w
    D[1, 2] = -k2 * b - 2.0 * kxz * sc * dphi * rho - mbL * s * (half * w + v * rho)
    D[1, 3] = k2 * b + 2.0 * kxz * sc * dphi * rho - mbL * s * (half * w - v * rho)
    D[1, 4], D[1, 5] = -k2, k2
    D[2, 0] = kxz * c2s2 * w * w + mbgL * c
    D[2, 1] = -2.0 * b
    D[2, 2] = b + 2.0 * kxz * sc * w * rho
    D[2, 3] = b - 2.0 * kxz * sc * w * rho
    D[2, 4] = D[2, 5] = 1.0
    D[0, 2] -= droll_r
    D[0, 3] -= droll_l
    D[1, 2] -= 0.5 * W * droll_r
    D[1, 3] += 0.5 * W * droll_l
    # [v̇, φ̈] = M_2⁻¹ [F_v, F_φ], M_2 = [[m_v, a], [a, J]], a = m_b L c
    a = mbL * c
    det = mv * J - a * a
    i11, i12, i22 = J / det, -a / det, mv / det
    dv = i11 * F_v + i12 * F_p
    ddphi = i12 * F_v + i22 * F_p
    yaw_inertia = yaw0 + kxz * s * s
    dw = F_w / yaw_inertia
    # the pitch dependence of M_2 (a' = −m_b L s) and of I_ω (2 k_xz s c)
    da = -mbL * s
    for z in range(6):  # z: φ, φ̇, θ̇_r, θ̇_l (columns 0, 3, 4, 5 of A), τ_r, τ_l (of B)
        jv = i11 * D[0, z] + i12 * D[2, z]
        jp = i12 * D[0, z] + i22 * D[2, z]
        jw = D[1, z] / yaw_inertia
        if z == 0:
            jv -= i11 * da * ddphi + i12 * da * dv
            jp -= i12 * da * ddphi + i22 * da * dv
            jw -= dw * 2.0 * kxz * sc / yaw_inertia
        if z < 4:
            col = 0 if z == 0 else z + 2
            A[3, col] = jp
            A[4, col] = (jv + 0.5 * W * jw) / R
            A[5, col] = (jv - 0.5 * W * jw) / R
        else:
            B[3, z - 4] = jp
            B[4, z - 4] = (jv + 0.5 * W * jw) / R
            B[5, z - 4] = (jv - 0.5 * W * jw) / R
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    f[0], f[1], f[2] = dphi, dth_r, dth_l
    f[3] = ddphi
    f[4] = (dv + 0.5 * W * dw) / R
    f[5] = (dv - 0.5 * W * dw) / R


#: Scaling target of [`matrix_exponential`][twip.controllers.wholebody_mpc.matrix_exponential]: ‖M /
#: 2^s‖₁ ≤ this.
EXPM_SCALED_NORM: float = 0.25
#: Taylor order of [`matrix_exponential`][twip.controllers.wholebody_mpc.matrix_exponential]:
#: truncation error ≤ 0.25¹¹/11! ≈ 6e-15.
EXPM_ORDER: int = 10


@jit
def fill_exponential(E, M):
    r"""Write $e^M$ of a small square matrix into ``E`` (see `matrix_exponential`).

    The products are compiled loops (`twip._jit.matmul`), far cheaper than BLAS
    calls on a 9×9 matrix.
    """
    n = M.shape[0]
    norm = 0.0
    for j in range(n):
        column = 0.0
        for i in range(n):
            column += abs(M[i, j])
        norm = max(norm, column)
    squarings = 0
    if norm > EXPM_SCALED_NORM:
        squarings = math.ceil(math.log2(norm / EXPM_SCALED_NORM))
    X = M / 2.0**squarings
    identity = np.eye(n)
    E[:, :] = identity
    for k in range(EXPM_ORDER, 0, -1):  # Horner: I + X/1 (I + X/2 (I + ...))
        E[:, :] = identity + matmul(X, E) / k
    for _ in range(squarings):
        E[:, :] = matmul(E, E)


def matrix_exponential(M: FloatArray) -> FloatArray:
    r"""Return $e^M$ of a small square matrix by scaling and squaring a Taylor series.

    $$
    e^M = \left(\sum_{k=0}^{10} \frac{(M/2^s)^k}{k!}\right)^{2^s}, \qquad
    \|M/2^s\|_1 \le 0.25 .
    $$

    Only matrix products. (SciPy's ``expm`` calls ``scipy.linalg.solve``, which in
    SciPy 1.17 with its threaded OpenBLAS can stall for milliseconds on a machine whose
    cores are all busy; this runs every control tick.)

    Args:
        M: (n, n) matrix.
    """
    M = np.ascontiguousarray(M, dtype=np.float64)
    E = np.empty_like(M)
    fill_exponential(E, M)
    return E


def discretize_affine(A: FloatArray, B: FloatArray, c: FloatArray, dt: float
                      ) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""Return the zero-order-hold (A_d, B_d, c_d) of ẋ = A x + B u + c by one augmented expm.

    $$
    \exp\left(\begin{bmatrix} A & B & c \\ 0 & 0 & 0 \end{bmatrix}\Delta t\right)
    = \begin{bmatrix} A_d & B_d & c_d \\ 0 & I & 0 \\ 0 & 0 & 1 \end{bmatrix}
    $$

    Args:
        A: (n, n) state matrix in [1/s].
        B: (n, m) input matrix.
        c: (n,) affine term.
        dt: Sampling period Δt in [s].
    """
    return zoh_discretize(A, B, c, dt, exponential=matrix_exponential)


@jit
def fill_body_output(C, d, x0, yaw, use_yaw, R, W, L):
    """Write (C, d) of `compute_body_output` into (8, 6) and (8,) arrays."""
    phi, dphi = x0[0], x0[3]
    s, c = np.sin(phi), np.cos(phi)
    rho, half = R / W, 0.5 * R
    C[:, :] = 0.0
    # rows by Body [s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇], columns by Reduced [φ, θ_r, θ_l, rates]
    C[0, 1] = C[0, 2] = C[4, 4] = C[4, 5] = half  # the wheels' part of (4c)
    C[2, 1] = C[6, 4] = rho  # (4a)
    C[2, 2] = C[6, 5] = -rho
    C[3, 0] = C[7, 3] = 1.0
    # the pitch terms of (4b), (4c) and their rates, linearized at (φ_0, φ̇_0)
    C[0, 0] = L * c
    d[0] = L * s - L * c * phi
    C[1, 0] = -L * s
    d[1] = L * c + L * s * phi
    C[4, 0] = -L * s * dphi
    C[4, 3] = L * c
    d[4] = L * s * dphi * phi
    C[5, 0] = -L * c * dphi
    C[5, 3] = -L * s
    d[5] = L * c * dphi * phi
    d[2] = yaw - rho * (x0[1] - x0[2]) if use_yaw else 0.0
    d[3] = d[6] = d[7] = 0.0


def compute_body_output(params: RobotParams, x0: FloatArray, yaw: float | None = None
                        ) -> tuple[FloatArray, FloatArray]:
    r"""Return (C, d): the body state (3) as $x_b \approx C x + d$, exact at ``x0``.

    The kinematics (4) linearized at $(\phi_0, \dot\phi_0)$:

    $$
    \begin{aligned}
    s_b &= \tfrac R2(\theta_r + \theta_l) + L\sin\phi, &
    \dot s_b &= \tfrac R2(\dot\theta_r + \dot\theta_l) + L\cos\phi\,\dot\phi, \\
    z_b &= L\cos\phi, & \dot z_b &= -L\sin\phi\,\dot\phi, \\
    \psi &= \tfrac RW(\theta_r - \theta_l) + \psi_0 - \tfrac RW(\theta_{r0} - \theta_{l0}),
    & \dot\psi &= \tfrac RW(\dot\theta_r - \dot\theta_l).
    \end{aligned}
    $$

    Args:
        params: Robot parameters.
        x0: Reduced state (6,) of the linearization, ordered as
            [`Reduced`][twip.controllers.wholebody_mpc.Reduced].
        yaw: Measured yaw ψ_0 in [rad]; default R/W (θ_r − θ_l) (4a).

    Returns:
        C (8, 6) and d (8,), rows ordered as [`twip.references.Body`][twip.references.Body].
    """
    C = np.zeros((BODY_STATE_SIZE, REDUCED_SIZE))
    d = np.zeros(BODY_STATE_SIZE)
    fill_body_output(C, d, np.asarray(x0, dtype=np.float64), 0.0 if yaw is None else yaw,
                     yaw is not None, params.wheel_radius, params.wheel_distance,
                     params.axle_to_com)
    return C, d


def condense(x0, u0, reference, yaw, use_yaw, constants, L, dt, weights, H_input, M_motor,
             motor_speed_limit, max_motor_speed, A, B, f, block, E, Cy, dy, powers, Gamma,
             X_free, H, g, C, lower, upper):
    """Linearize at (x0, u0), discretize, and fill H, g, C and the bounds of the QP in place.

    Written in the subset of numpy that numba compiles (see `twip._jit`): the
    same source runs compiled
    ([`condense_compiled`][twip.controllers.wholebody_mpc.condense_compiled], the default) or as
    plain numpy.
    """
    nx, nu = A.shape[0], B.shape[1]
    steps, n = X_free.shape[0], H.shape[0]
    # the continuous model into the augmented block [[A, B, c], [0, 0, 0]] Δt, then (10)
    fill_linearization(A, B, f, x0, u0, constants)
    block[:nx, :nx] = A * dt
    block[:nx, nx : nx + nu] = B * dt
    block[:nx, nx + nu] = (f - matvec(A, x0) - matvec(B, u0)) * dt
    fill_exponential(E, block)
    A_d = np.ascontiguousarray(E[:nx, :nx])
    B_d = np.ascontiguousarray(E[:nx, nx : nx + nu])
    c_d = np.ascontiguousarray(E[:nx, nx + nu])
    fill_body_output(Cy, dy, x0, yaw, use_yaw, constants[0], constants[1], L)
    # powers A_d^j B_d, stored so that the last 2(k+1) columns give step k's Γ_k
    free = x0.copy()
    for j in range(steps):
        column = n - nu * (j + 1)
        powers[:, column : column + nu] = B_d
        B_d = matmul(A_d, B_d)
        free = matvec(A_d, free) + c_d
        X_free[j, :] = free
    for k in range(steps):  # X_{k+2} depends on U_1..U_{k+1}
        width = nu * (k + 1)
        Gamma[k, :, :width] = powers[:, n - width :]
    # cost (18) on the body states k = 2..N through x_b = Cy x + dy
    weighted = matmul(Cy.T, weights.reshape((weights.shape[0], 1)) * Cy)  # Cyᵀ Q Cy
    H[:, :] = H_input
    g[:] = 0.0
    for k in range(steps):
        G = Gamma[k]
        residual = (matvec(Cy, X_free[k]) + dy - reference[k + 1]) * weights
        H += 2.0 * matmul(G.T, matmul(weighted, G))
        g += 2.0 * matvec(G.T, matvec(Cy.T, residual))
        if motor_speed_limit:  # (23d) for k = 2..N
            C[2 * k : 2 * k + 2, :] = matmul(M_motor, G)
            offset = matvec(M_motor, X_free[k])
            lower[n + 2 * k : n + 2 * k + 2] = -max_motor_speed - offset
            upper[n + 2 * k : n + 2 * k + 2] = max_motor_speed - offset


#: The compiled kernel (the same source as [`condense`][twip.controllers.wholebody_mpc.condense]).
condense_compiled = jit(condense)


@jit
def tick_solve_wholebody(q, dq, x_ref, yaw, use_yaw, u0, geometry, elapsed, pitch, reference,
                         x0, constants, dt, weights, H_input, M_motor, motor_speed_limit,
                         max_motor_speed, A, B, f, block, E, Cy, dy, powers, Gamma, X_free,
                         H, g, C, lower, upper, daqp_lower, daqp_upper, function, structs,
                         result, x, limit):
    """`WholeBodyMPC.update`, DAQP's C solve and the clip in one call.

    Writes ``x0`` (6,), ``reference`` (N, 8) and the QP as `WholeBodyMPC.update_qp`
    (``geometry`` = [R/2 [m], L [m]]), clamps the bounds to ±1e20 into ``daqp_lower``,
    ``daqp_upper`` as `twip.solvers.DaqpSolver.solve`, and runs ``daqp_quadprog``
    (`twip.mpc.daqp_c.DaqpCall`: ``function``, ``structs``, ``result``, solution ``x``).

    Returns:
        (status, DAQP exit flag, iterations, τ_r, τ_l [N·m]): status 0 done (ξ[0:2]
        clipped to ±limit); 1 an input is not finite; 3 DAQP found no solution; 4 the
        solution is not finite.
    """
    total = q.dot(q) + dq.dot(dq) + x_ref.sum()
    if use_yaw:
        total += yaw
    if total - total != 0.0:  # NaN or inf somewhere (as WholeBodyMPC.update)
        return 1, 0, -1, np.nan, np.nan
    for i in range(3):
        x0[i] = q[i]
        x0[3 + i] = dq[i]
    half, L = geometry[0], geometry[1]
    s_b = half * (q[1] + q[2]) + L * np.sin(q[0])  # (4c)
    ds_b = half * (dq[1] + dq[2]) + L * np.cos(q[0]) * dq[0]
    fill_body_reference(reference, x_ref, s_b, ds_b, elapsed, pitch, q[0])  # (19)
    condense_compiled(x0, u0, reference, yaw, use_yaw, constants, L, dt, weights, H_input,
                      M_motor, motor_speed_limit, max_motor_speed, A, B, f, block, E, Cy, dy,
                      powers, Gamma, X_free, H, g, C, lower, upper)
    for i in range(lower.shape[0]):  # DAQP takes no inf
        daqp_lower[i] = max(lower[i], -_BIG)
        daqp_upper[i] = min(upper[i], _BIG)
    call_daqp(function, structs[0], structs[1], structs[2])
    exitflag, iterations = result_flags(result)
    if exitflag != 1 and exitflag != 2:  # 1 optimal, 2 soft-optimal
        return 3, exitflag, iterations, np.nan, np.nan
    square = x.dot(x)
    if square - square != 0.0:
        return 4, exitflag, iterations, np.nan, np.nan
    return 0, exitflag, iterations, min(max(x[0], -limit), limit), min(max(x[1], -limit), limit)


@dataclass
class WholeBodyStep:
    """The record of the last tick of [`WholeBodyMPC`][twip.controllers.wholebody_mpc.WholeBodyMPC].

    Attributes:
        torque: Applied torques ``[τ_r, τ_l]`` in [N·m].
        status: Solver status in words.
        success: Whether the QP was solved.
        fallback: Whether the torque came from the fallback policy.
        build_time_us: Time to linearize, discretize and condense in [µs].
        solve_time_us: Time in the solver in [µs].
        iterations: Solver iterations (-1 if unknown).
        pitch_reference: The pitch reference (19) for k = 1..N in [rad].
        inputs: Planned torques (N−1, 2) in [N·m] (NaN after a failure).
        states: Predicted reduced states (N, 6) ordered as
            [`Reduced`][twip.controllers.wholebody_mpc.Reduced] (NaN
            after a failure).
        body_states: Predicted body states (N, 8) ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]``
            through the linearized kinematics (NaN after a failure).
    """

    torque: FloatArray = field(default_factory=lambda: np.zeros(2))
    status: str = "not run"
    success: bool = False
    fallback: bool = False
    build_time_us: float = 0.0
    solve_time_us: float = 0.0
    iterations: int = -1
    pitch_reference: FloatArray = field(default_factory=lambda: np.zeros(0))
    inputs: FloatArray = field(default_factory=lambda: np.zeros((0, INPUT_SIZE)))
    states: FloatArray = field(default_factory=lambda: np.zeros((0, REDUCED_SIZE)))
    body_states: FloatArray = field(default_factory=lambda: np.zeros((0, BODY_STATE_SIZE)))

    def __getattr__(self, name: str) -> object:
        # a successful tick leaves its predictions to be computed when first read, from
        # the solution and that tick's condensed prediction (X_free, Γ) and output map
        if name in ("states", "body_states") and "_source" in self.__dict__:
            x, x0, X_free, Gamma, Cy, dy = self.__dict__["_source"]
            states = np.empty((len(X_free) + 1, len(x0)))
            states[0] = x0
            states[1:] = X_free + Gamma @ x
            self.__dict__["states"] = states
            self.__dict__["body_states"] = states @ Cy.T + dy
            return self.__dict__[name]
        raise AttributeError(name)


class WholeBodyMPC(MPCTemplate):
    """Whole-body linear MPC: the full-order model linearized at the current state each tick.

    Implements [`twip.control.Controller`][twip.control.Controller] (name ``"wholebody-mpc"``) with
    the
    same ``step``/``info``/``last`` interface as [`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC].

    Args:
        params: Robot parameters (the controller's model and limits).
        config: Settings; the defaults are the DMD-MPC's (N = 6, Δt = 0.1 s).
        compiled: Run the per-tick update compiled by numba (False: plain numpy, the
            same source; used to check the compiled one).

    Examples:
        >>> ctrl = WholeBodyMPC()
        >>> x_ref = command_reference_horizon(0.0, 0.0, ctrl.config.horizon, 0.1)
        >>> tau = ctrl.step([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], x_ref)
    """

    name = "wholebody-mpc"
    qp_name = "whole-body QP"
    formulation = "condensed"

    def __init__(self, params: RobotParams | None = None,
                 config: WholeBodyMPCConfig | None = None, compiled: bool = True) -> None:
        self.params = params if params is not None else RobotParams()
        # without a config: the robot's tuning (twip.tuning; the paper's on its robot)
        self.config = config if config is not None else WholeBodyMPCConfig.from_dict(
            wholebody_defaults(self.params))
        cfg = self.config
        if compiled:  # before anything compiles (the fallback announces its own kernel)
            announce_compilation(condense_compiled, fill_body_reference)
        self.solver_name = cfg.solver
        self.control_period = cfg.control_period
        self.linearization = FullOrderLinearization(self.params)
        self.solver = build_solver(cfg.solver)
        steps = cfg.horizon - 1
        self.steps = steps
        self._elapsed = cfg.sampling_period * np.arange(cfg.horizon)
        self._pitch_settings = pitch_settings(cfg, self.params)
        self._weights = np.asarray(cfg.state_weights)
        n, nx = INPUT_SIZE * steps, REDUCED_SIZE
        # motor speeds θ̇_j − φ̇ (23d)
        self.M_motor = np.zeros((2, nx))
        self.M_motor[0, [Reduced.DTHETA_R, Reduced.DPHI]] = [1.0, -1.0]
        self.M_motor[1, [Reduced.DTHETA_L, Reduced.DPHI]] = [1.0, -1.0]
        rows = 2 * steps if cfg.motor_speed_limit else 0
        # QP arrays, allocated once: ½ Uᵀ H U + gᵀ U, lower ≤ [U, C U] ≤ upper
        self.H = np.zeros((n, n))
        self.H_input = 2.0 * cfg.torque_weight * np.eye(n)
        self.g = np.zeros(n)
        self.C = np.zeros((rows, n))
        tmax = self.params.max_torque
        self.lower = np.concatenate([np.full(n, -tmax), np.full(rows, -np.inf)])
        self.upper = np.concatenate([np.full(n, tmax), np.full(rows, np.inf)])
        # condensed prediction X_k = X_free,k + Γ_k U for k = 2..N (rows by step)
        self.Gamma = np.zeros((steps, nx, n))
        self.X_free = np.zeros((steps, nx))
        # the output map x_b = Cy x + dy and the kernel's work arrays, written per tick
        self._Cy = np.zeros((BODY_STATE_SIZE, nx))
        self._dy = np.zeros(BODY_STATE_SIZE)
        size = nx + INPUT_SIZE + 1
        self._work = {
            "A": np.zeros((nx, nx)), "B": np.zeros((nx, INPUT_SIZE)), "f": np.zeros(nx),
            "block": np.zeros((size, size)), "E": np.zeros((size, size)),
            "powers": np.zeros((nx, n)),  # [A_d^{N-2} B_d, ..., A_d B_d, B_d]
        }
        self._kernel = condense_compiled if compiled else condense
        self.solution_size = n
        self._compiled_tick: Any = self._build_compiled_tick() if compiled else None
        #: The solver the compiled tick was built over (another one ticks through the template).
        self._compiled_solver = self.solver
        self.reset()

    def _build_compiled_tick(self) -> Any:
        """The compiled tick's arguments and entry (DAQP with its C API), else None."""
        if type(self.solver) is not DaqpSolver or not ENABLED:
            return None
        library = daqp_library()
        if library is None:
            return None
        m = len(self.lower)
        self._daqp_bounds = (np.zeros(m), np.zeros(m))
        self._daqp_sense = np.zeros(m, dtype=np.int32)  # all inequalities, as DaqpSolver
        self._daqp_call = DaqpCall(self.H, self.g, self.C, self._daqp_bounds[1],
                                   self._daqp_bounds[0], self._daqp_sense,
                                   self.solver.primal_tol, library)
        self._previous_torque = np.zeros(INPUT_SIZE)
        self._x0 = np.zeros(REDUCED_SIZE)
        self._reference = np.zeros((self.config.horizon, BODY_STATE_SIZE))
        p = self.params
        self._geometry = np.array([0.5 * p.wheel_radius, p.axle_to_com])
        announce_compilation(tick_solve_wholebody)
        rest = np.zeros(3)
        return entry_point(tick_solve_wholebody, *self._tick_arguments(
            rest, rest, np.zeros((self.config.horizon, BODY_STATE_SIZE)), 0.0, True))

    def _tick_arguments(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float,
                        use_yaw: bool) -> tuple[Any, ...]:
        cfg, w, call = self.config, self._work, self._daqp_call
        return (q, dq, x_ref, yaw, use_yaw, self._previous_torque, self._geometry,
                self._elapsed, self._pitch_settings, self._reference, self._x0,
                self.linearization.constants, cfg.sampling_period, self._weights,
                self.H_input, self.M_motor, cfg.motor_speed_limit,
                self.params.max_motor_speed, w["A"], w["B"], w["f"], w["block"], w["E"],
                self._Cy, self._dy, w["powers"], self.Gamma, self.X_free, self.H, self.g,
                self.C, self.lower, self.upper, *self._daqp_bounds, call.function,
                call.structs, call.result, call.x, self.params.max_torque)

    # --- bookkeeping ----------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan, the linearization torque and the counters."""
        super().reset()
        self._previous_torque = np.zeros(INPUT_SIZE)

    def empty_record(self) -> WholeBodyStep:
        """The record before the first tick."""
        return WholeBodyStep()

    # --- one tick ------------------------------------------------------------------------
    def compute_reference(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray,
                          yaw: float | None) -> FloatArray:
        """Return the body reference (N, 8) of a tick, its φ column replaced by (19).

        Args:
            q: ``[φ, θ_r, θ_l]`` in [rad].
            dq: Their rates in [rad/s].
            x_ref: Body reference (N, 8) for k = 1..N.
            yaw: Measured yaw ψ in [rad], or None.
        """
        p = self.params
        phi, dphi = float(q[0]), float(dq[0])
        half, L = 0.5 * p.wheel_radius, p.axle_to_com
        s_b = half * float(q[1] + q[2]) + L * math.sin(phi)  # (4c)
        ds_b = half * float(dq[1] + dq[2]) + L * math.cos(phi) * dphi
        return fill_body_reference(np.empty_like(x_ref), x_ref, s_b, ds_b, self._elapsed,
                                   self._pitch_settings, phi)  # (19), shared with the DMD-MPC

    def update_qp(self, x0: FloatArray, reference: FloatArray, yaw: float | None) -> None:
        """Linearize at ``x0`` and the previous torques, discretize and condense in place.

        Args:
            x0: Measured reduced state (6,) ordered as
                [`Reduced`][twip.controllers.wholebody_mpc.Reduced].
            reference: Body reference (N, 8) with its pitch column from (19).
            yaw: Measured yaw ψ in [rad], or None for (4a).
        """
        cfg, w = self.config, self._work
        self._kernel(
            x0, self._previous_torque, reference, 0.0 if yaw is None else yaw, yaw is not None,
            self.linearization.constants, self.params.axle_to_com, cfg.sampling_period,
            self._weights, self.H_input, self.M_motor, cfg.motor_speed_limit,
            self.params.max_motor_speed, w["A"], w["B"], w["f"], w["block"], w["E"],
            self._Cy, self._dy, w["powers"], self.Gamma, self.X_free, self.H, self.g, self.C,
            self.lower, self.upper,
        )

    def update(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float | None
               ) -> tuple[FloatArray, FloatArray] | None:
        """Compute the reference (19) and update the QP; None if an input is not finite."""
        total = q.dot(q) + dq.dot(dq) + float(x_ref.sum())
        if yaw is not None:
            total += yaw
        if total - total != 0.0:  # NaN or inf somewhere
            return None
        x0 = np.concatenate([q, dq])
        reference = self.compute_reference(q, dq, x_ref, yaw)
        self.update_qp(x0, reference, yaw)
        return x0, reference

    def solve(self, tick: tuple[FloatArray, FloatArray]) -> QPResult:
        """Solve the condensed whole-body QP."""
        return self.solver.solve(self.H, self.g, self.C, self.lower, self.upper)

    def accept(self, result: QPResult, tick: tuple[FloatArray, FloatArray]
               ) -> tuple[FloatArray, FloatArray, WholeBodyStep]:
        """Return the first planned torques, the plan and the tick's record."""
        x0, reference = tick
        x = result.x
        plan = x.reshape(self.steps, INPUT_SIZE)
        record = object.__new__(WholeBodyStep)  # the predictions are computed when read
        record.__dict__.update(
            torque=None, status=result.status, success=True, fallback=False,
            build_time_us=0.0, solve_time_us=0.0, iterations=result.iterations,
            pitch_reference=reference[:, Body.PHI].copy(), inputs=plan,
            _source=(x, x0, self.X_free.copy(), self.Gamma.copy(), self._Cy.copy(),
                     self._dy.copy()))
        return x[:2].copy(), plan, record

    def failed_record(self, result: QPResult, tick: tuple[FloatArray, FloatArray] | None
                      ) -> WholeBodyStep:
        """The record of a tick without a plan: NaN plan and predictions."""
        steps = self.steps
        return WholeBodyStep(
            status=result.status, success=False, iterations=result.iterations,
            pitch_reference=(tick[1][:, Body.PHI].copy() if tick is not None
                             else np.full(steps + 1, np.nan)),
            inputs=np.full((steps, INPUT_SIZE), np.nan),
            states=np.full((steps + 1, REDUCED_SIZE), np.nan),
            body_states=np.full((steps + 1, BODY_STATE_SIZE), np.nan),
        )

    def step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None = None
             ) -> FloatArray:
        """Solve one whole-body QP and return the torques ``[τ_r, τ_l]`` in [N·m] to apply now.

        See [`twip.mpc.template.MPCTemplate.step`][twip.mpc.template.MPCTemplate.step]. The torques
        the model is
        linearized at next are the finite ones applied now. With DAQP the tick (the
        reference (19), the update and DAQP's C solve) is one compiled call
        (`tick_solve_wholebody`); a tick without a usable plan runs again through the
        template, whose fallback and strict-mode rules then apply.

        Raises:
            ShapeError: If a finite entry of ``q``, ``dq`` or ``x_ref`` exceeds
                [`MAX_STATE_MAGNITUDE`][twip.validation.MAX_STATE_MAGNITUDE] (1e9) in
                magnitude (the QP's squares would overflow), besides the template's checks.
        """
        for value, name in ((q, "q"), (dq, "dq"), (x_ref, "x_ref")):
            check_magnitude(value, name)
        if self._compiled_tick is not None and self.solver is self._compiled_solver:
            torque = self._compiled_step(q, dq, x_ref, yaw)
            if torque is not None:
                self._previous_torque[:] = torque
                return torque.copy()
        torque = super().step(q, dq, x_ref, yaw)
        self._previous_torque[:] = torque
        return torque

    def _compiled_step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike,
                       yaw: float | None) -> FloatArray | None:
        """One compiled tick; None when it gives no usable plan."""
        start = _clock()
        q, dq, x_ref, yaw = self.check_compiled_inputs(q, dq, x_ref, yaw)
        arguments = self._tick_arguments(q, dq, x_ref, 0.0 if yaw is None else yaw,
                                         yaw is not None)
        built = _clock()
        status, exitflag, iterations, tau_r, tau_l = self._compiled_tick(*arguments)
        solved = _clock()
        if status != 0:
            return None
        x = self._daqp_call.x.copy()
        record = object.__new__(WholeBodyStep)  # the predictions are computed when read
        torque = np.array((tau_r, tau_l))
        record.__dict__.update(
            torque=torque, status=DAQP_STATUS[exitflag], success=True, fallback=False,
            build_time_us=(built - start) * 1e6, solve_time_us=(solved - built) * 1e6,
            iterations=iterations, pitch_reference=self._reference[:, Body.PHI].copy(),
            inputs=x.reshape(self.steps, INPUT_SIZE),
            _source=(x, self._x0.copy(), self.X_free.copy(), self.Gamma.copy(),
                     self._Cy.copy(), self._dy.copy()))
        policy = self.fallback_policy
        if policy.needs_plan:
            policy.store(record.inputs)
        self.last = record
        self._applied = torque
        self.step_count += 1
        return torque


def build_wholebody_mpc(params: RobotParams, settings: dict[str, Any]) -> WholeBodyMPC:
    """Controller-registry factory: a `WholeBodyMPC` from a settings dict.

    Raises:
        ConfigError: On an unknown key.
        ParameterError: On an invalid value.
    """
    return WholeBodyMPC(params, WholeBodyMPCConfig.from_dict(
        {**wholebody_defaults(params), **settings}))


