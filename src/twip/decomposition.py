r"""The decomposed models of Section II: the body (3)–(10) and the wheels (11)–(16).

Dynamic Model Decomposition splits the robot into the body and two wheels joined by
the interaction forces $h_j, v_j$ and the motor torques $\tau_j$. With the
pitch frozen at $\phi_c$ over the horizon, both are linear, time-invariant
double integrators

$$
\dot{x} = A x + B u + G, \qquad A = \begin{bmatrix} 0 & I \\ 0 & 0 \end{bmatrix},
$$

whose zero-order-hold discretizations (10) are computed by one augmented matrix
exponential. Because $A$ does not depend on $\phi_c$, the discrete input
matrix is $B_d(\phi_c) = \Gamma B(\phi_c)$ with the constant
$\Gamma = \int_0^{\Delta t} e^{A\tau}\,d\tau$: it is computed once, and each
control tick only rescales the acceleration rows of $B$.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from twip._jit import jit
from twip.params import RobotParams
from twip.references import BODY_STATE_SIZE, Body

FloatArray = NDArray[np.float64]


class BodyInput(IntEnum):
    """Indices of the body input u_b of eq. (5): forces from the wheels, motor torques."""

    H_R = 0  #: horizontal interaction force from the right wheel h_r [N]
    H_L = 1  #: h_l [N]
    V_R = 2  #: vertical interaction force from the right wheel v_r [N]
    V_L = 3  #: v_l [N]
    TAU_R = 4  #: motor torque on the body τ_r [N·m]
    TAU_L = 5  #: τ_l [N·m]


class Wheel(IntEnum):
    """Indices of a wheel state x_j of eq. (11)."""

    S = 0  #: straight-line position of the wheel CoM s_j [m]
    Z = 1  #: wheel CoM height z_j [m] (relative to rolling height)
    THETA = 2  #: wheel angle θ_j [rad]
    DS = 3  #: ṡ_j [m/s]
    DZ = 4  #: ż_j [m/s]
    DTHETA = 5  #: θ̇_j [rad/s]


class WheelInput(IntEnum):
    """Indices of a wheel input u_j of eq. (13)."""

    H = 0  #: h_j [N] (the wheel receives −h_j)
    V = 1  #: v_j [N] (the wheel receives −v_j)
    TAU = 2  #: τ_j [N·m] (the wheel receives −τ_j)
    F = 3  #: tangential ground force f_j [N]
    N = 4  #: normal ground force n_j [N]


BODY_INPUT_SIZE: int = len(BodyInput)
WHEEL_STATE_SIZE: int = len(Wheel)
WHEEL_INPUT_SIZE: int = len(WheelInput)


def yaw_inertia(params: RobotParams, phi: float) -> float:
    r"""Return the body yaw inertia (7), $I_{xx}\sin^2\phi + I_{zz}\cos^2\phi$, in [kg·m²]."""
    s, c = math.sin(phi), math.cos(phi)
    return params.body_inertia_xx * s * s + params.body_inertia_zz * c * c


def double_integrator(positions: int) -> FloatArray:
    """Return A of a chain of ``positions`` double integrators, state [positions, velocities]."""
    n = 2 * positions
    A = np.zeros((n, n))
    A[:positions, positions:] = np.eye(positions)
    return A


def zoh_discretize(A: FloatArray, B: FloatArray, G: FloatArray, dt: float,
                   exponential: Callable[[FloatArray], FloatArray] = expm
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""Return the exact zero-order-hold discretization (10) by one augmented expm.

    $$
    \exp\left(\begin{bmatrix} A & B & G \\ 0 & 0 & 0 \end{bmatrix}\Delta t\right)
    = \begin{bmatrix} A_d & B_d & G_d \\ 0 & I & 0 \\ 0 & 0 & 1 \end{bmatrix}
    $$

    Args:
        A: (n, n) state matrix.
        B: (n, m) input matrix.
        G: (n,) constant term.
        dt: Sampling period Δt in [s].
        exponential: The matrix exponential to use (scipy's ``expm`` by default).
    """
    n, m = B.shape
    block = np.zeros((n + m + 1, n + m + 1))
    block[:n, :n] = A
    block[:n, n : n + m] = B
    block[:n, -1] = G
    exp = exponential(block * dt)
    return exp[:n, :n], exp[:n, n : n + m], exp[:n, -1]


def input_integral(A: FloatArray, dt: float) -> FloatArray:
    r"""Return $\Gamma = \int_0^{\Delta t} e^{A\tau}\,d\tau$ by the augmented expm."""
    n = A.shape[0]
    _, gamma, _ = zoh_discretize(A, np.eye(n), np.zeros(n), dt)
    return gamma


class BodyModel:
    """The body subsystem (6)/(8) with the pitch frozen at φ_c, and its discretization (9).

    Args:
        params: Robot parameters.
        sampling_period: Δt in [s].
    """

    def __init__(self, params: RobotParams, sampling_period: float) -> None:
        self.params = params
        self.sampling_period = sampling_period
        self.A = double_integrator(4)
        self.G = np.zeros(BODY_STATE_SIZE)
        self.G[Body.DZ] = -params.gravity
        self.gamma = input_integral(self.A, sampling_period)
        self.A_d = expm(self.A * sampling_period)
        self.G_d = self.gamma @ self.G
        # constant entries of (6); fill_acceleration adds the φ_c-dependent ones
        m, iyy = params.body_mass, params.body_inertia_yy
        self._template = np.zeros((4, BODY_INPUT_SIZE))
        self._template[Body.S, [BodyInput.H_R, BodyInput.H_L]] = 1.0 / m
        self._template[Body.Z, [BodyInput.V_R, BodyInput.V_L]] = 1.0 / m
        self._template[Body.PHI, [BodyInput.TAU_R, BodyInput.TAU_L]] = 1.0 / iyy

    def acceleration_matrix(self, phi_c: float) -> FloatArray:
        r"""Return the (4, 6) map from u_b to ``[s̈_b, z̈_b, ψ̈, φ̈]`` of (6) at φ_c.

        $$
        m_b\ddot s_b = \mathcal H,\quad m_b\ddot z_b = \mathcal V - m_b g,\quad
        I_\psi\ddot\psi = \tfrac W2(h_r - h_l),\quad
        I_{yy}\ddot\phi = \mathcal V L\sin\phi_c - \mathcal H L\cos\phi_c + \mathcal T
        $$
        """
        p = self.params
        return fill_acceleration(np.empty_like(self._template), self._template, float(phi_c),
                                 p.axle_to_com, p.body_inertia_yy, 0.5 * p.wheel_distance,
                                 p.body_inertia_xx, p.body_inertia_zz)

    def continuous(self, phi_c: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return (A_b, B_b(φ_c), G_b) of eq. (8)."""
        B = np.zeros((BODY_STATE_SIZE, BODY_INPUT_SIZE))
        B[4:, :] = self.acceleration_matrix(phi_c)
        return self.A, B, self.G

    def discrete(self, phi_c: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return the discrete (A_b, B_b(φ_c), G_b) of eqs. (9)–(10)."""
        _, B, _ = self.continuous(phi_c)
        return self.A_d, self.gamma @ B, self.G_d


class WheelModel:
    """A wheel subsystem (14)/(15) and its discretization (16); identical for both wheels.

    Args:
        params: Robot parameters.
        sampling_period: Δt in [s].
    """

    def __init__(self, params: RobotParams, sampling_period: float) -> None:
        self.params = params
        self.sampling_period = sampling_period
        m, iw, R = params.wheel_mass, params.wheel_inertia, params.wheel_radius
        self.A = double_integrator(3)
        self.B = np.zeros((WHEEL_STATE_SIZE, WHEEL_INPUT_SIZE))
        # eq. (14): m_w s̈ = f − h, m_w z̈ = n − v − m_w g, I_w θ̈ = −f R − τ
        self.B[Wheel.DS, [WheelInput.F, WheelInput.H]] = [1 / m, -1 / m]
        self.B[Wheel.DZ, [WheelInput.N, WheelInput.V]] = [1 / m, -1 / m]
        self.B[Wheel.DTHETA, [WheelInput.F, WheelInput.TAU]] = [-R / iw, -1 / iw]
        self.G = np.zeros(WHEEL_STATE_SIZE)
        self.G[Wheel.DZ] = -params.gravity
        self.A_d, self.B_d, self.G_d = zoh_discretize(self.A, self.B, self.G, sampling_period)

    @property
    def acceleration_matrix(self) -> FloatArray:
        """Return the (3, 5) map from u_j to ``[s̈_j, z̈_j, θ̈_j]``."""
        return self.B[3:, :]


@dataclass(frozen=True)
class MeasuredState:
    """The body and wheel states (3) and (11) built from a measurement of q and q̇.

    Attributes:
        body: Body state (8,) with s_b from (4c), z_b from (4b), ψ from (4a) plus the
            measured yaw offset, and their rates.
        right: Right wheel state (6,) with s_r = Rθ_r (12b), z_r = 0 (12a).
        left: Left wheel state (6,).
    """

    body: FloatArray
    right: FloatArray
    left: FloatArray


def measured_state(params: RobotParams, q: FloatArray, dq: FloatArray, yaw: float | None = None
                   ) -> MeasuredState:
    """Return the body and wheel states for ``q`` in [rad] and ``dq`` in [rad/s].

    Args:
        params: Robot parameters.
        q: ``[φ, θ_r, θ_l]`` in [rad].
        dq: Their rates in [rad/s].
        yaw: Measured yaw ψ in [rad]; by default ψ = R/W (θ_r − θ_l) of (4a).
    """
    out = np.empty(STACKED_STATE_SIZE)
    fill_measured_state(out, np.asarray(q, dtype=np.float64), np.asarray(dq, dtype=np.float64),
                        0.0 if yaw is None else float(yaw), yaw is not None,
                        params.wheel_radius, params.wheel_distance, params.axle_to_com)
    body = out[:BODY_STATE_SIZE].copy()
    right = out[RIGHT_OFFSET:LEFT_OFFSET].copy()
    left = out[LEFT_OFFSET:].copy()
    return MeasuredState(body=body, right=right, left=left)


class StackedInput(IntEnum):
    """Indices of the stacked input of one horizon step: u_b of (5), then f_j, n_j of (13)."""

    H_R = 0
    H_L = 1
    V_R = 2
    V_L = 3
    TAU_R = 4
    TAU_L = 5
    F_R = 6
    F_L = 7
    N_R = 8
    N_L = 9


STACKED_INPUT_SIZE: int = len(StackedInput)
#: Stacked state of one horizon step: [x_b (8), x_r (6), x_l (6)].
STACKED_STATE_SIZE: int = BODY_STATE_SIZE + 2 * WHEEL_STATE_SIZE
#: Offsets of the right and left wheel states in the stacked state.
RIGHT_OFFSET: int = BODY_STATE_SIZE
LEFT_OFFSET: int = BODY_STATE_SIZE + WHEEL_STATE_SIZE
#: The wheel inputs u_j = [h_j, v_j, τ_j, f_j, n_j] of (13) inside the stacked input.
RIGHT_INPUTS = (StackedInput.H_R, StackedInput.V_R, StackedInput.TAU_R, StackedInput.F_R,
                StackedInput.N_R)
LEFT_INPUTS = (StackedInput.H_L, StackedInput.V_L, StackedInput.TAU_L, StackedInput.F_L,
               StackedInput.N_L)


class Coordinate(IntEnum):
    """The ten position coordinates of the stacked model (their rates are the velocities)."""

    S_B = 0
    Z_B = 1
    PSI = 2
    PHI = 3
    S_R = 4
    Z_R = 5
    THETA_R = 6
    S_L = 7
    Z_L = 8
    THETA_L = 9


COORDINATE_COUNT: int = len(Coordinate)
#: Where each coordinate and its rate sit in the stacked state.
POSITION_INDEX: NDArray[np.intp] = np.array(
    [0, 1, 2, 3, RIGHT_OFFSET, RIGHT_OFFSET + 1, RIGHT_OFFSET + 2,
     LEFT_OFFSET, LEFT_OFFSET + 1, LEFT_OFFSET + 2]
)
VELOCITY_INDEX: NDArray[np.intp] = np.array(
    [4, 5, 6, 7, RIGHT_OFFSET + 3, RIGHT_OFFSET + 4, RIGHT_OFFSET + 5,
     LEFT_OFFSET + 3, LEFT_OFFSET + 4, LEFT_OFFSET + 5]
)

#: Names of the kinematic relations of (22), one row each of
#: [`StackedModel.kinematics`][twip.decomposition.StackedModel.kinematics].
KINEMATIC_RELATIONS: tuple[str, ...] = (
    "z_r = 0 (22a-b)",
    "z_l = 0 (22a-b)",
    "s_r = R θ_r (22c-d)",
    "s_l = R θ_l (22c-d)",
    "ψ = R/W (θ_r − θ_l) (22e-f)",
    "z_b = L cos φ_c + a* (φ − φ_c) (22g-h)",
    "s_b = R/2 (θ_r + θ_l) + L sin φ_c + b* (φ − φ_c) (22i-j)",
)


class StackedModel:
    """Body and both wheels as one linear model over a horizon step, eqs. (9), (16), (22).

    The stacked state is ``[x_b, x_r, x_l]`` (20) and the stacked input
    ``[h_r, h_l, v_r, v_l, τ_r, τ_l, f_r, f_l, n_r, n_l]`` (10): the body's inputs (5)
    followed by the ground forces, the wheels' inputs (13) being a selection of it.

    Args:
        params: Robot parameters.
        sampling_period: Δt in [s].
        couple_body_wheels: Include the relation (22i–j) between s_b and the wheels.
    """

    def __init__(self, params: RobotParams, sampling_period: float,
                 couple_body_wheels: bool = True) -> None:
        self.params = params
        self.sampling_period = sampling_period
        self.body = BodyModel(params, sampling_period)
        self.wheel = WheelModel(params, sampling_period)
        self.couple_body_wheels = couple_body_wheels
        n = STACKED_STATE_SIZE
        self.A_d = np.zeros((n, n))
        self.A_d[:BODY_STATE_SIZE, :BODY_STATE_SIZE] = self.body.A_d
        for offset in (RIGHT_OFFSET, LEFT_OFFSET):
            self.A_d[offset : offset + WHEEL_STATE_SIZE, offset : offset + WHEEL_STATE_SIZE] = (
                self.wheel.A_d
            )
        self.G_d = np.concatenate([self.body.G_d, self.wheel.G_d, self.wheel.G_d])
        # constant part of the acceleration map: the wheels (14)
        self._acc = np.zeros((COORDINATE_COUNT, STACKED_INPUT_SIZE))
        for rows, inputs in ((slice(4, 7), RIGHT_INPUTS), (slice(7, 10), LEFT_INPUTS)):
            self._acc[rows, list(inputs)] = self.wheel.acceleration_matrix
        self._acc[:4, :BODY_INPUT_SIZE] = self.body.acceleration_matrix(0.0)
        self.gravity = np.zeros(COORDINATE_COUNT)
        self.gravity[[Coordinate.Z_B, Coordinate.Z_R, Coordinate.Z_L]] = -params.gravity
        self.relation_count = len(KINEMATIC_RELATIONS) - (0 if couple_body_wheels else 1)
        self._kinematics = self._kinematic_coefficients()

    @property
    def acceleration_template(self) -> FloatArray:
        """The constant entries of `acceleration_matrix` (its value at φ_c = 0)."""
        return self._acc

    @property
    def kinematics_template(self) -> FloatArray:
        """The gain-independent entries of `kinematics` (zero gains)."""
        return self._kinematics

    def acceleration_matrix(self, phi_c: float, out: FloatArray | None = None) -> FloatArray:
        """Return the (10, 10) map from the stacked input to the coordinates' accelerations."""
        p = self.params
        out = np.empty_like(self._acc) if out is None else out
        return fill_acceleration(out, self._acc, float(phi_c), p.axle_to_com,
                                 p.body_inertia_yy, 0.5 * p.wheel_distance,
                                 p.body_inertia_xx, p.body_inertia_zz)

    def input_matrix(self, phi_c: float) -> FloatArray:
        """Return the discrete (20, 10) input matrix B_d(φ_c) of the stacked model."""
        dt = self.sampling_period
        acc = self.acceleration_matrix(phi_c)
        B = np.zeros((STACKED_STATE_SIZE, STACKED_INPUT_SIZE))
        B[POSITION_INDEX] = 0.5 * dt * dt * acc
        B[VELOCITY_INDEX] = dt * acc
        return B

    def _kinematic_coefficients(self) -> FloatArray:
        R, W = self.params.wheel_radius, self.params.wheel_distance
        K = np.zeros((len(KINEMATIC_RELATIONS), COORDINATE_COUNT))
        K[0, Coordinate.Z_R] = 1.0
        K[1, Coordinate.Z_L] = 1.0
        K[2, [Coordinate.S_R, Coordinate.THETA_R]] = [1.0, -R]
        K[3, [Coordinate.S_L, Coordinate.THETA_L]] = [1.0, -R]
        K[4, [Coordinate.PSI, Coordinate.THETA_R, Coordinate.THETA_L]] = [1.0, -R / W, R / W]
        K[5, Coordinate.Z_B] = 1.0
        K[6, [Coordinate.S_B, Coordinate.THETA_R, Coordinate.THETA_L]] = [1.0, -R / 2, -R / 2]
        return K[: self.relation_count].copy()

    def kinematics(self, gain_z: float, gain_s: float) -> FloatArray:
        """Return the (m, 10) coefficients of the kinematic relations (22) on the coordinates.

        Row i applied to the positions gives relation i of
        [`KINEMATIC_RELATIONS`][twip.decomposition.KINEMATIC_RELATIONS]
        (constant right-hand side) and applied to the velocities its rate form (zero
        right-hand side). The last row, (22i–j), is left out when the body and the
        wheels are not coupled.

        Args:
            gain_z: OLQP gain a* of (22g) in [m/rad].
            gain_s: OLQP gain b* of (22i) in [m/rad].
        """
        return fill_kinematics(np.empty_like(self._kinematics), self._kinematics,
                               float(gain_z), float(gain_s))


def stack_state(measured: MeasuredState) -> FloatArray:
    """Return the stacked state (20,) ``[x_b, x_r, x_l]`` of a measurement."""
    return np.concatenate([measured.body, measured.right, measured.left])


# --- kernels (numba-compatible; compiled by twip._jit) -----------------------------------


@jit
def fill_measured_state(out, q, dq, yaw, use_yaw, R, W, L):
    """Write the stacked state [x_b, x_r, x_l] (20) of a measurement into ``out``.

    Eqs. (4a–c) for the body (ψ from the wheels unless ``use_yaw``), (12) for the wheels.
    """
    phi, th_r, th_l = q[0], q[1], q[2]
    dphi, dth_r, dth_l = dq[0], dq[1], dq[2]
    s, c = np.sin(phi), np.cos(phi)
    out[0] = 0.5 * R * (th_r + th_l) + L * s  # (4c)
    out[1] = L * c  # (4b)
    out[2] = yaw if use_yaw else R / W * (th_r - th_l)  # (4a)
    out[3] = phi
    out[4] = 0.5 * R * (dth_r + dth_l) + L * c * dphi
    out[5] = -L * s * dphi
    out[6] = R / W * (dth_r - dth_l)
    out[7] = dphi
    for offset, th, dth in ((8, th_r, dth_r), (14, th_l, dth_l)):  # (12)
        out[offset] = R * th
        out[offset + 1] = 0.0
        out[offset + 2] = th
        out[offset + 3] = R * dth
        out[offset + 4] = 0.0
        out[offset + 5] = dth
    return out


@jit
def fill_acceleration(out, template, phi_c, L, iyy, half_W, ixx, izz):
    """Write the stacked acceleration map at φ_c into ``out``.

    The template holds the constant entries (1/m_b, 1/I_yy, the wheels); this adds the
    φ_c-dependent ones of (6c), (6d) and (7).
    """
    out[:, :] = template
    s, c = np.sin(phi_c), np.cos(phi_c)
    yaw = half_W / (ixx * s * s + izz * c * c)
    out[2, 0] = yaw
    out[2, 1] = -yaw
    out[3, 0] = out[3, 1] = -L * c / iyy
    out[3, 2] = out[3, 3] = L * s / iyy
    return out


@jit
def fill_kinematics(out, template, gain_z, gain_s):
    """Write the kinematic relations (22) with the OLQP gains into ``out``."""
    out[:, :] = template
    out[5, 3] = -gain_z
    if out.shape[0] > 6:
        out[6, 3] = -gain_s
    return out
