r"""A discrete LQR baseline on the full-order model linearized at upright.

The full-order model of [`twip.model`][twip.model] is linearized at the upright equilibrium
([`twip.model.TWIPModel.linearize`][twip.model.TWIPModel.linearize], which includes the motors'
viscous friction),
rewritten in the reduced coordinates

$$
z = [s, \psi, \phi, \dot s, \dot\psi, \dot\phi], \qquad
s = \tfrac{R}{2}(\theta_r + \theta_l), \quad \psi = \tfrac{R}{W}(\theta_r - \theta_l),
$$

discretized with a zero-order hold over the control period (the exponential of the
augmented matrix, as eq. (10)), and regulated by the infinite-horizon discrete LQR

$$
\tau = -K (z - z^{ref}), \qquad
K = (R + B_d^\top P B_d)^{-1} B_d^\top P A_d,
$$

with $P$ the solution of the discrete algebraic Riccati equation. The torques are
then saturated at $\pm\tau_{max}$.

**Reference.** Only the first row (now) of the reference generator is used:
$s^{ref} = s_b^{ref}$, $\psi^{ref}$, $\dot s^{ref} = \dot s_b^{ref}$,
$\dot\psi^{ref}$, and $\phi^{ref} = \dot\phi^{ref} = 0$.
The body reference $s_b^{ref}$ is compared with the *wheel* position
$s = \frac{R}{2}(\theta_r + \theta_l)$ (the axle midpoint's travel), not with
the body CoM position $s_b = s + L\sin\phi$ of eq. (4c). The two agree whenever
the body is upright, which is where the LQR drives it; in steady motion against the
motor friction the body leans by about 1° and the wheels then run
$L\sin\phi \approx 1$ cm behind the body reference. Using the wheel position keeps
the LQR a regulator of the linear model's own coordinates; the pitch is regulated to
zero separately by its own weight.

The position and yaw errors are clipped (``max_position_error``, ``max_yaw_error``) so
that a robot pushed far from its reference returns at a bounded speed instead of
saturating the motors.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from twip._jit import announce_compilation, jit
from twip.config_io import record_from_dict, record_to_dict
from twip.control import StepInfo
from twip.exceptions import ConfigError, ParameterError
from twip.model import DQ_SLICE, Q_SLICE, TWIPModel
from twip.params import RobotParams
from twip.references import Body, ReferenceGenerator
from twip.simulation import Observation
from twip.validation import check_control_inputs

FloatArray = NDArray[np.float64]

#: Indices of the reduced LQR state z = [s, ψ, φ, ṡ, ψ̇, φ̇].
S, PSI, PHI, DS, DPSI, DPHI = range(6)


@dataclass(frozen=True)
class LQRConfig:
    """Weights and limits of the LQR baseline.

    The weights are the diagonals of Q (on z = [s, ψ, φ, ṡ, ψ̇, φ̇]) and R (on τ).

    Attributes:
        control_period: Sampling period of the discrete LQR in [s] (100 Hz default).
        position_weight: Weight on s − s^ref in [1/m²].
        yaw_weight: Weight on ψ − ψ^ref in [1/rad²].
        pitch_weight: Weight on φ in [1/rad²].
        velocity_weight: Weight on ṡ − ṡ^ref in [s²/m²].
        yaw_rate_weight: Weight on ψ̇ − ψ̇^ref in [s²/rad²].
        pitch_rate_weight: Weight on φ̇ in [s²/rad²].
        torque_weight: Weight on each torque in [1/(N·m)²].
        max_position_error: Clip of |s − s^ref| in [m].
        max_yaw_error: Clip of |ψ − ψ^ref| in [rad].
    """

    control_period: float = 0.01
    position_weight: float = 300.0
    yaw_weight: float = 10.0
    pitch_weight: float = 100.0
    velocity_weight: float = 30.0
    yaw_rate_weight: float = 1.0
    pitch_rate_weight: float = 1.0
    torque_weight: float = 1.0
    max_position_error: float = 2.0
    max_yaw_error: float = 0.5

    def __post_init__(self) -> None:
        for name, value in record_to_dict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"lqr.{name}", value, "a real number")
            if not math.isfinite(value) or value < 0.0:
                raise ParameterError(f"lqr.{name}", value, "a finite number >= 0")
            object.__setattr__(self, name, float(value))
        for name in ("control_period", "torque_weight", "max_position_error", "max_yaw_error"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"lqr.{name}", getattr(self, name), "a number > 0")

    def to_dict(self) -> dict[str, Any]:
        """Return the settings as a plain dict."""
        return record_to_dict(self)

    @classmethod
    def from_dict(cls, settings: dict[str, Any]) -> LQRConfig:
        """Build the settings from a dict; missing keys take the defaults.

        Raises:
            ConfigError: On an unknown key, or on ``solver`` (the LQR solves no QP).
        """
        if settings.get("solver") is not None:
            raise ConfigError(
                f"solver = {settings['solver']!r}: the lqr controller solves no QP; "
                "--solver applies to the dmd-mpc controller"
            )
        settings = {k: v for k, v in settings.items() if k != "solver"}
        return record_from_dict(cls, settings, where="[lqr]")


@jit
def lqr_torque(q, dq, row, Z, gain, settings):
    """Return τ = sat(−K (z − z_ref)) of `LQRController.compute_torque` (NaN in, NaN out).

    ``settings`` is ``[max |s error|, max |ψ error|, τ_max, measured ψ, use it (0/1)]``.
    """
    x = np.empty(6)
    for i in range(3):
        x[i] = q[i]
        x[3 + i] = dq[i]
    z = np.zeros(6)
    for i in range(6):
        total = 0.0
        for j in range(6):
            total += Z[i, j] * x[j]
        z[i] = total
    if settings[4] > 0.5:
        z[1] = settings[3]
    # z_ref = [s_b, ψ, φ, ṡ_b, ψ̇] of the reference row (Body order), φ̇_ref = 0
    error = np.empty(6)
    error[0] = min(max(z[0] - row[0], -settings[0]), settings[0])
    error[1] = min(max(z[1] - row[2], -settings[1]), settings[1])
    error[2] = z[2] - row[3]
    error[3] = z[3] - row[4]
    error[4] = z[4] - row[6]
    error[5] = z[5]
    tau = np.empty(2)
    limit = settings[2]
    for r in range(2):
        total = 0.0
        for j in range(6):
            total -= gain[r, j] * error[j]
        tau[r] = min(max(total, -limit), limit)  # NaN stays NaN: min/max keep it
    return tau


def discretize_zoh(
    A: FloatArray, B: FloatArray, period: float
) -> tuple[FloatArray, FloatArray]:
    r"""Return the zero-order-hold discretization (A_d, B_d) of ẋ = A x + B u, eq. (10).

    $$
    \exp\left(\begin{bmatrix} A & B \\ 0 & 0 \end{bmatrix}\Delta t\right)
    = \begin{bmatrix} A_d & B_d \\ 0 & I \end{bmatrix}
    $$

    Args:
        A: (n, n) state matrix in [1/s].
        B: (n, m) input matrix.
        period: Sampling period Δt in [s].
    """
    n, m = B.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = A
    augmented[:n, n:] = B
    exponential = scipy.linalg.expm(augmented * period)
    return exponential[:n, :n], exponential[:n, n:]


def reduced_coordinates_map(model: TWIPModel) -> FloatArray:
    """Return the (6, 6) map from ``[q, dq]`` to z = [s, ψ, φ, ṡ, ψ̇, φ̇].

    The model's speed map turns ``[φ, θ_r, θ_l]`` into ``[s, ψ, φ]`` (up to the
    initial values) and their rates alike.
    """
    T = np.asarray(model.speed_map)
    out = np.zeros((6, 6))
    out[:3, :3] = T
    out[3:, 3:] = T
    return out


class LQRController:
    """Discrete LQR on the upright linearization, tracking the reference's first row.

    Implements [`twip.control.Controller`][twip.control.Controller] (name ``"lqr"``).

    Args:
        params: Robot parameters (the model to linearize and the torque limit).
        config: Weights and limits; the defaults if None.

    Attributes:
        gain: The (2, 6) feedback gain K on z − z^ref, in [N·m] per unit of z.
        last_pitch_reference: Pitch reference of the last step in [rad] (always 0).
    """

    name: str = "lqr"

    def __init__(self, params: RobotParams | None = None, config: LQRConfig | None = None) -> None:
        announce_compilation(lqr_torque)  # before anything compiles
        self.params = params if params is not None else RobotParams()
        self.config = config if config is not None else LQRConfig()
        self.control_period = self.config.control_period
        self.model = TWIPModel(self.params)
        A, B = self.model.linearize()
        Z = reduced_coordinates_map(self.model)
        Zinv = np.linalg.inv(Z)
        self.A = Z @ A @ Zinv  # continuous-time, reduced coordinates
        self.B = Z @ B
        self.A_d, self.B_d = discretize_zoh(self.A, self.B, self.control_period)
        c = self.config
        self.Q = np.diag(
            [
                c.position_weight,
                c.yaw_weight,
                c.pitch_weight,
                c.velocity_weight,
                c.yaw_rate_weight,
                c.pitch_rate_weight,
            ]
        )
        self.R = c.torque_weight * np.eye(2)
        P = scipy.linalg.solve_discrete_are(self.A_d, self.B_d, self.Q, self.R)
        BtP = self.B_d.T @ P
        self.gain: FloatArray = np.linalg.solve(self.R + BtP @ self.B_d, BtP @ self.A_d)
        self._z_map = Z
        self._limits = np.array([c.max_position_error, c.max_yaw_error])
        # [max |s error|, max |ψ error|, τ_max, measured ψ, use it (0/1)] for lqr_torque
        self._settings = np.array([c.max_position_error, c.max_yaw_error,
                                   self.params.max_torque, 0.0, 1.0])
        self._settings_wheel_yaw = self._settings.copy()
        self._settings_wheel_yaw[4] = 0.0
        # compile (or load) the law now, not at the first call: as an MPC's fallback its
        # first call comes during a solver outage
        lqr_torque(np.zeros(3), np.zeros(3), np.zeros(8), self._z_map, self.gain,
                   self._settings)
        self._info = StepInfo()
        self.last_pitch_reference = 0.0
        self._last_torque = np.zeros(2)

    @property
    def info(self) -> StepInfo:
        """Report of the last step (no optimization: status ``"n/a"``, always success)."""
        return self._info

    def reset(self) -> None:
        """Forget the last step's report (the LQR has no other internal state)."""
        self._info = StepInfo()
        self.last_pitch_reference = 0.0
        self._last_torque = np.zeros(2)

    def reduced_state(self, observation: Observation) -> FloatArray:
        """Return z = [s, ψ, φ, ṡ, ψ̇, φ̇] of an observation (ψ is the plant's absolute yaw)."""
        state = observation.state
        z = self._z_map @ np.concatenate([state[Q_SLICE], state[DQ_SLICE]])
        z[PSI] = observation.psi
        return z

    def compute_torque(self, q: FloatArray, dq: FloatArray, row: FloatArray,
                       yaw: float | None = None) -> FloatArray:
        """Return the saturated torques ``[τ_r, τ_l]`` in [N·m] for one measurement.

        Args:
            q: ``[φ, θ_r, θ_l]`` in [rad].
            dq: Their rates in [rad/s].
            row: The body reference (8,) ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]`` now.
            yaw: Measured yaw ψ in [rad]; default R/W (θ_r − θ_l) (4a).

        The result is NaN when an input is not finite
        ([`control`][twip.controllers.lqr.LQRController.control] refuses it).
        """
        settings = self._settings
        if yaw is None:
            settings = self._settings_wheel_yaw
        else:
            settings[3] = yaw
        return lqr_torque(q, dq, row, self._z_map, self.gain, settings)

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Return saturated torques ``[τ_r, τ_l]`` in [N·m] on the body.

        A non-finite observation or reference is refused: the last torques are held
        (zero before the first) and the step is reported as a fallback.

        Args:
            observation: Current plant observation.
            reference: Body reference; only its row at ``observation.time`` is used.
        """
        check_control_inputs(observation, reference)
        start = time.perf_counter()
        state = observation.state
        row = reference.body_reference(np.array([observation.time]), state)[0]
        tau = self.compute_torque(state[Q_SLICE], state[DQ_SLICE], row, observation.psi)
        self.last_pitch_reference = float(row[Body.PHI])
        elapsed_us = 1e6 * (time.perf_counter() - start)
        if not (math.isfinite(tau[0]) and math.isfinite(tau[1])):
            self._info = StepInfo(status="non-finite input", success=False, fallback=True,
                                  solve_time_us=elapsed_us)
            return self._last_torque.copy()
        self._last_torque = tau
        self._info = StepInfo(status="n/a", success=True, solve_time_us=elapsed_us)
        return tau
