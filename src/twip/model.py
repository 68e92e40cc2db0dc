r"""Full-order nonlinear dynamics of the two-wheeled inverted pendulum, eq. (2).

Derivation (Kane's method, checked against an independent sympy derivation in the
tests). Generalized coordinates are $q = [\phi, \theta_r, \theta_l]$; the
rolling constraints give the forward speed of the axle midpoint and the yaw rate

$$
v = \tfrac{R}{2}(\dot\theta_r + \dot\theta_l), \qquad
\omega = \dot\psi = \tfrac{R}{W}(\dot\theta_r - \dot\theta_l), \qquad
\dot x = v\cos\psi, \quad \dot y = v\sin\psi .
$$

With the generalized speeds $u = [v, \omega, \dot\phi]$ (a constant linear map
$u = T\dot q$), $s = \sin\phi$, $c = \cos\phi$, the equations are

$$
\begin{aligned}
m_v \dot v + m_b L c \ddot\phi - m_b L s (\dot\phi^2 + \omega^2) &= F_v \\
I_\omega(\phi)\dot\omega + 2(I_{xx} - I_{zz} + m_b L^2) s c \dot\phi\omega
    + m_b L s v \omega &= F_\omega \\
m_b L c \dot v + (I_{yy} + m_b L^2)\ddot\phi
    + (I_{zz} - I_{xx} - m_b L^2) s c \omega^2 - m_b g L s &= F_\phi
\end{aligned}
$$

with $m_v = m_b + 2 m_w + 2 I_w/R^2$ and
$I_\omega = I_{xx}s^2 + I_{zz}c^2 + m_b L^2 s^2 + m_w W^2/2 + I_w W^2/(2R^2) + 2 I_{wd}$.
The terms $-m_b L s\omega^2$ and $m_b L s v\omega$ come from the
nonholonomic constraint and are lost if the constraints are substituted into the
Lagrangian. The generalized forces of the motor torques $\tau_j$ (on the body;
the wheel receives $-\tau_j$), of the motors' viscous friction
$b(\dot\theta_j - \dot\phi)$ (same path as the torque) and of the rolling
resistance (a couple $-R\,F_j$ about wheel j's axle from the ground) are

$$
\begin{gathered}
F_v = -\frac{\bar\tau_r + \bar\tau_l}{R} - (F_r + F_l), \quad
F_\omega = -\frac{W}{2R}(\bar\tau_r - \bar\tau_l) - \frac{W}{2}(F_r - F_l), \quad
F_\phi = \bar\tau_r + \bar\tau_l, \\
\bar\tau_j = \tau_j + b(\dot\theta_j - \dot\phi), \qquad
F_j = c_v v_j + C_{rr}\,\frac{m g\cos\alpha}{2}\tanh\frac{v_j}{v_\epsilon}, \qquad
v_j = R\dot\theta_j,
\end{gathered}
$$

plus the push terms of
[`TWIPModel.generalized_push_force`][twip.model.TWIPModel.generalized_push_force]. In $q$
coordinates, $M(q) = T^\top M_u T$, $C = T^\top c_u$, and
$B = [[1, 1], [-1, 0], [0, -1]]$; the rolling resistance's generalized force
on $q$ is $[0, -R F_r, -R F_l]$ (nothing on φ: the couple acts between
ground and wheel). The motor friction is internal (body against wheel) and leaves
the body upright in steady motion; the rolling resistance is reacted by the ground,
and in steady straight motion at speed v the body must lean into the motion by
$\sin\phi = R(F_r + F_l)/(m_b g L)$ for gravity to supply the torque
(the paper's Fig. 4). With the defaults that is 0.93° at 1.35 m/s.

Incline: the ground may be a plane inclined by α (``incline``) that rises along its
own x axis. Every coordinate is then in the plane's frame: x, y in the plane (x
uphill), ψ the heading in the plane measured from its x axis, φ the pitch from the
plane's normal. Gravity is $g(-\sin\alpha\,\hat x - \cos\alpha\,\hat z)$ in
that frame: its normal part replaces g by g cos α, and its in-plane part acts as a
force $m_i g \sin\alpha$ downhill at every body's centre of mass, which in
the heading frame is $(-\cos\psi, \sin\psi)\,m_i g\sin\alpha$. The body is
balanced upright in the world, $\phi = \alpha$ when facing uphill.

Frames: the *heading frame* has axes forward, left, up and turns with ψ; the *body
frame* is the heading frame pitched by φ about the left axis (φ > 0 leans the CoM
forward), with axes forward, left and along the body's long axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip._jit import jit
from twip.exceptions import ParameterError, ShapeError
from twip.params import RobotParams
from twip.validation import as_vector

FloatArray = NDArray[np.float64]


class State(IntEnum):
    """Indices of the full plant state ``[x, y, ψ, φ, θ_r, θ_l, φ̇, θ̇_r, θ̇_l]``.

    x, y: axle-midpoint position on the ground in [m]; ψ: yaw in [rad]; φ: pitch in
    [rad]; θ_j: wheel angles in [rad] (relative to the vertical); then their rates.
    """

    X = 0
    Y = 1
    PSI = 2
    PHI = 3
    THETA_R = 4
    THETA_L = 5
    DPHI = 6
    DTHETA_R = 7
    DTHETA_L = 8


#: Length of the full plant state.
STATE_SIZE: int = len(State)
#: Slice of the generalized coordinates q = [φ, θ_r, θ_l] in the full state.
Q_SLICE = slice(State.PHI, State.THETA_L + 1)
#: Slice of the generalized velocities dq in the full state.
DQ_SLICE = slice(State.DPHI, State.DTHETA_L + 1)

#: Torque input matrix B of eq. (2): τ_j acts + on the pitch and − on wheel j.
INPUT_MATRIX: FloatArray = np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
INPUT_MATRIX.flags.writeable = False


@dataclass(frozen=True)
class GroundForces:
    """Ground reaction forces on the wheels, from the full model.

    Attributes:
        tangential: ``[f_r, f_l]`` forward tangential force on each wheel in [N].
        normal: ``[n_r, n_l]`` normal force on each wheel in [N]; negative means the
            wheel would lift off.
        lateral: Total sideways (leftward) ground force on both wheels in [N]; the
            rolling model fixes only the sum, not its split between the wheels.
    """

    tangential: FloatArray
    normal: FloatArray
    lateral: float

    def friction_ratio(self) -> FloatArray:
        r"""Return $|f_j| / n_j$ for each wheel (inf where $n_j \le 0$)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.abs(self.tangential) / self.normal
        return np.where(self.normal > 0.0, ratio, np.inf)


_NO_PUSH: FloatArray = np.empty((0, 6))

#: Indices into [`TWIPModel.constants`][twip.model.TWIPModel], the array the compiled kernels take.
#: ``GRAVITY_TORQUE`` is m_b g L cos α; ``SLOPE_GRAVITY`` is g sin α in [m/s²].
K_R, K_W, K_B, K_MBL, K_GRAVITY_TORQUE, K_KXZ, K_MV, K_J, K_YAW0 = range(9)
K_ROLL_VISCOUS, K_ROLL_COULOMB, K_ROLL_SPEED, K_SLOPE_GRAVITY, K_TOTAL_MASS = range(9, 14)
#: Further constants of the ground-force kernel: L in [m], m_b, m_w in [kg], I_w, I_xx,
#: I_yy, I_zz in [kg·m²] and ``NORMAL_WEIGHT`` m g cos α in [N].
K_L, K_MB, K_MW, K_IW, K_IXX, K_IYY, K_IZZ, K_NORMAL_WEIGHT = range(14, 22)


def push_array(force: ArrayLike | None, point: ArrayLike | None, com_height: float) -> FloatArray:
    """Return pushes as a validated (k, 6) array of ``[force, point]`` rows.

    Args:
        force: Force in [N], heading frame, (3,) or (k, 3); None for no push (k = 0).
        point: Application point in [m], body coordinates, same shape; None for the
            body CoM ``(0, 0, com_height)``.
        com_height: Axle-to-CoM distance L in [m].
    """
    if force is None:
        if point is not None:
            raise ShapeError("a push point was given without a force")
        return np.empty((0, 6))
    f = np.atleast_2d(np.asarray(force, dtype=np.float64))
    if point is None:
        p = np.tile([0.0, 0.0, com_height], (f.shape[0], 1))
    else:
        p = np.atleast_2d(np.asarray(point, dtype=np.float64))
    if f.ndim != 2 or f.shape[1] != 3 or p.shape != f.shape:
        raise ShapeError(
            f"push force of shape {np.asarray(force).shape} and point of shape "
            f"{() if point is None else np.asarray(point).shape}: "
            "expected (3,) each, or (k, 3) each for k simultaneous pushes"
        )
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(p))):
        raise ShapeError("push force or point holds NaN or inf; expected finite values")
    return np.hstack([f, p])


class TWIPModel:
    """Full-order nonlinear model of the robot: eq. (2) with yaw and pushes.

    Args:
        params: Robot parameters.

    All methods take the generalized coordinates ``q = [φ, θ_r, θ_l]`` in [rad], their
    rates ``dq`` in [rad/s], motor torques ``tau = [τ_r, τ_l]`` in [N·m] (on the body),
    and optionally a push: ``force`` in [N] in the heading frame (forward, left, up)
    applied at ``point`` in [m] in body coordinates relative to the axle midpoint
    (forward, left, along the long axis; the top of the body is ``(0, 0, 2L)``). The
    default point is the body CoM ``(0, 0, L)``. Several simultaneous pushes are
    given as (k, 3) arrays.
    """

    def __init__(self, params: RobotParams | None = None, *, incline: float = 0.0) -> None:
        self.params = params if params is not None else RobotParams()
        if (isinstance(incline, bool) or not isinstance(incline, (int, float))
                or not math.isfinite(incline) or abs(incline) >= 0.5 * math.pi):
            raise ParameterError(
                "incline", incline,
                "a slope angle in (-pi/2, pi/2) rad (0.0873 rad is 5 degrees)",
            )
        #: Slope of the ground in [rad]: the plane rises along its x axis (see module doc).
        self.incline = float(incline)
        p = self.params
        self._R = p.wheel_radius
        self._W = p.wheel_distance
        self._L = p.axle_to_com
        self._mb = p.body_mass
        self._b = p.motor_viscous_friction
        self._mv = p.body_mass + 2.0 * p.wheel_mass + 2.0 * p.wheel_inertia / p.wheel_radius**2
        self._mbL = p.body_mass * p.axle_to_com
        self._J = p.body_inertia_yy + p.body_mass * p.axle_to_com**2
        self._mbgL = p.body_mass * p.gravity * p.axle_to_com
        self._cos_incline = math.cos(self.incline)
        self._slope_gravity = p.gravity * math.sin(self.incline)
        #: Coulomb part of the rolling resistance of each wheel in [N] (static load).
        self.rolling_coulomb_force = (
            p.rolling_resistance_coefficient * p.total_mass * p.gravity * self._cos_incline / 2.0
        )
        # I_ω(φ) = yaw0 + yaw_s2 · sin²φ
        self._yaw0 = (
            p.body_inertia_zz
            + p.wheel_mass * p.wheel_distance**2 / 2.0
            + p.wheel_inertia * p.wheel_distance**2 / (2.0 * p.wheel_radius**2)
            + 2.0 * p.wheel_diametral_inertia
        )
        self._kxz = p.body_inertia_xx - p.body_inertia_zz + p.body_mass * p.axle_to_com**2
        self.constants = self._constants = np.array([
            self._R, self._W, self._b, self._mbL, self._mbgL * self._cos_incline, self._kxz,
            self._mv, self._J, self._yaw0,
            p.rolling_resistance_viscous, self.rolling_coulomb_force,
            p.rolling_resistance_speed, self._slope_gravity, p.total_mass,
            p.axle_to_com, p.body_mass, p.wheel_mass, p.wheel_inertia, p.body_inertia_xx,
            p.body_inertia_yy, p.body_inertia_zz, p.total_mass * p.gravity * self._cos_incline,
        ])
        # map u = [v, ω, φ̇] = T q̇
        R, W = self._R, self._W
        self.speed_map: FloatArray = np.array(
            [[0.0, R / 2.0, R / 2.0], [0.0, R / W, -R / W], [1.0, 0.0, 0.0]]
        )
        self.speed_map.flags.writeable = False

    # --- kinematics -----------------------------------------------------------------
    def forward_speed(self, dq: ArrayLike) -> float:
        """Forward speed v of the axle midpoint in [m/s] from ``dq`` in [rad/s]."""
        dq = np.asarray(dq, dtype=np.float64)
        return 0.5 * self._R * float(dq[1] + dq[2])

    def yaw_rate(self, dq: ArrayLike) -> float:
        """Yaw rate ψ̇ in [rad/s] from ``dq`` in [rad/s]."""
        dq = np.asarray(dq, dtype=np.float64)
        return self._R / self._W * float(dq[1] - dq[2])

    # --- eq. (2) terms ------------------------------------------------------------------
    def _mass_matrix_u(self, phi: float) -> FloatArray:
        s, c = math.sin(phi), math.cos(phi)
        a = self._mbL * c
        return np.array(
            [
                [self._mv, 0.0, a],
                [0.0, self._yaw0 + self._kxz * s * s, 0.0],
                [a, 0.0, self._J],
            ]
        )

    def mass_matrix(self, phi: float) -> FloatArray:
        """Return the (3, 3) inertia matrix M(q) of eq. (2); it depends only on φ in [rad]."""
        T = self.speed_map
        return T.T @ self._mass_matrix_u(float(phi)) @ T

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """Return C(q, q̇) of eq. (2), Coriolis and centrifugal terms, in [N·m]."""
        q = as_vector(q, 3, "q")
        dq = as_vector(dq, 3, "dq")
        return self.speed_map.T @ self._coriolis_u(q[0], dq)

    def _coriolis_u(self, phi: float, dq: FloatArray) -> FloatArray:
        s, c = math.sin(phi), math.cos(phi)
        v, w, dphi = self.speed_map @ dq
        return np.array(
            [
                -self._mbL * s * (dphi * dphi + w * w),
                2.0 * self._kxz * s * c * dphi * w + self._mbL * s * v * w,
                -self._kxz * s * c * w * w,
            ]
        )

    def gravity(self, q: ArrayLike, *, psi: float = 0.0) -> FloatArray:
        """Return G(q) of eq. (2) in [N·m].

        Args:
            q: ``[φ, θ_r, θ_l]`` in [rad].
            psi: Heading ψ in [rad] in the plane's frame; matters only on an incline.
        """
        q = as_vector(q, 3, "q")
        flat = np.array([-self._constants[K_GRAVITY_TORQUE] * math.sin(q[0]), 0.0, 0.0])
        if self._slope_gravity == 0.0:
            return flat
        slope = np.array(slope_on_speeds(self._constants, float(q[0]), float(psi)))
        return flat - self.speed_map.T @ slope

    def rolling_resistance(self, dq: ArrayLike) -> FloatArray:
        r"""Return the rolling resistance ``[F_r, F_l]`` of the wheels in [N].

        $$
        F_j = c_v v_j + C_{rr}\,\frac{m g \cos\alpha}{2}\tanh\frac{v_j}{v_\epsilon},
        \qquad v_j = R\dot\theta_j
        $$

        (viscous plus a smooth Coulomb part under the static load of one wheel). The
        ground applies the couple $-R F_j$ to wheel j about its axle.

        Args:
            dq: ``[φ̇, θ̇_r, θ̇_l]`` in [rad/s].
        """
        dq = as_vector(dq, 3, "dq")
        return np.array(rolling_forces(self._constants, float(dq[1]), float(dq[2])))

    def friction(self, dq: ArrayLike) -> FloatArray:
        """Return F(q̇) of eq. (2) in [N·m]: motor friction plus rolling resistance.

        The rolling resistance's part is ``[0, R F_r, R F_l]`` (see
        [`rolling_resistance`][twip.model.TWIPModel.rolling_resistance]); the motors' is ``−B b
        (θ̇_j − φ̇)``.
        """
        dq = as_vector(dq, 3, "dq")
        rel = dq[1:] - dq[0]
        rolling = np.concatenate([[0.0], self._R * self.rolling_resistance(dq)])
        return -INPUT_MATRIX @ (self._b * rel) + rolling

    def generalized_push_force(self, phi: float, force: ArrayLike, point: ArrayLike) -> FloatArray:
        """Return the generalized force (3,) on q of a push, in [N·m].

        Args:
            phi: Pitch in [rad].
            force: Force in [N], heading frame (forward, left, up), shape (3,) or (k, 3).
            point: Application point in [m], body coordinates relative to the axle
                midpoint, same shape as ``force``.
        """
        pushes = push_array(force, point, self._L)
        return self.speed_map.T @ self._push_u(float(phi), pushes)

    def _push_u(self, phi: float, pushes: FloatArray) -> FloatArray:
        return push_on_speeds(float(phi), pushes)

    def _accel_u(self, phi: float, dphi: float, dth_r: float, dth_l: float, tau_r: float,
                 tau_l: float, push_u: FloatArray | None,
                 psi: float = 0.0) -> tuple[float, float, float]:
        """Return (v̇, ω̇, φ̈) (see `speed_accelerations`), the incline included."""
        p = _ZERO3 if push_u is None else push_u
        if self._slope_gravity != 0.0:
            p = p + np.array(slope_on_speeds(self._constants, phi, psi))
        return speed_accelerations(self._constants, phi, dphi, dth_r, dth_l, tau_r, tau_l,
                                   p[0], p[1], p[2])

    def accelerations(
        self,
        q: ArrayLike,
        dq: ArrayLike,
        tau: ArrayLike,
        force: ArrayLike | None = None,
        point: ArrayLike | None = None,
        *,
        psi: float = 0.0,
    ) -> FloatArray:
        """Return q̈ = [φ̈, θ̈_r, θ̈_l] in [rad/s²] solving eq. (2).

        Args:
            q: ``[φ, θ_r, θ_l]`` in [rad].
            dq: Their rates in [rad/s].
            tau: Motor torques ``[τ_r, τ_l]`` on the body in [N·m].
            force: Optional push force in [N] (heading frame), (3,) or (k, 3).
            point: Its application point in [m] (body coordinates), default the CoM.
            psi: Heading ψ in [rad] in the plane's frame; matters only on an incline.
        """
        q = as_vector(q, 3, "q")
        dq = as_vector(dq, 3, "dq")
        tau = as_vector(tau, 2, "tau")
        pushes = push_array(force, point, self._L)
        push_u = self._push_u(q[0], pushes) if len(pushes) else None
        dv, dw, ddphi = self._accel_u(q[0], dq[0], dq[1], dq[2], tau[0], tau[1], push_u,
                                      float(psi))
        return self._qdd_from_u(dv, dw, ddphi)

    def _qdd_from_u(self, dv: float, dw: float, ddphi: float) -> FloatArray:
        half = 0.5 * self._W * dw
        return np.array([ddphi, (dv + half) / self._R, (dv - half) / self._R])

    def state_derivative(
        self,
        t: float,
        state: FloatArray,
        tau: FloatArray,
        pushes: FloatArray = _NO_PUSH,
    ) -> FloatArray:
        """Return the time derivative of the full state, for ``solve_ivp``.

        No validation is done here: this is the simulator's hot path.

        Args:
            t: Time in [s] (unused: the caller holds the inputs constant).
            state: Full state (9,) ordered as [`State`][twip.model.State].
            tau: Motor torques (2,) in [N·m].
            pushes: Active pushes as a (k, 6) array of rows ``[force, point]`` (see
                [`push_array`][twip.model.push_array]); force in [N], heading frame; point in [m],
                body
                coordinates.
        """
        del t
        return state_rate(self._constants, state, tau, pushes)

    # --- energy and ground forces ---------------------------------------------------------
    def energy(self, q: ArrayLike, dq: ArrayLike, *, x: float = 0.0, psi: float = 0.0) -> float:
        r"""Return kinetic plus potential energy in [J].

        Zero potential at the axle height over the plane's origin. On an incline the
        potential depends on the position along the slope ``x`` in [m] and the heading
        ``psi`` in [rad] (plane's frame):
        $m_b g L(\cos\phi\cos\alpha + \sin\phi\cos\psi\sin\alpha)
        + m g x \sin\alpha$.
        """
        q = as_vector(q, 3, "q")
        dq = as_vector(dq, 3, "dq")
        u = self.speed_map @ dq
        kinetic = 0.5 * float(u @ self._mass_matrix_u(q[0]) @ u)
        s, c = math.sin(q[0]), math.cos(q[0])
        potential = self._mbgL * c * self._cos_incline
        if self._slope_gravity != 0.0:
            p = self.params
            potential += self._slope_gravity * (
                self._mbL * s * math.cos(psi) + p.total_mass * float(x)
            )
        return kinetic + potential

    def power(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike,
              force: ArrayLike | None = None, point: ArrayLike | None = None) -> float:
        """Return the power in [W] of the motors, the friction and the push: dE/dt."""
        q = as_vector(q, 3, "q")
        dq = as_vector(dq, 3, "dq")
        tau = as_vector(tau, 2, "tau")
        pushes = push_array(force, point, self._L)
        generalized = INPUT_MATRIX @ tau - self.friction(dq)
        if len(pushes):
            generalized = generalized + self.speed_map.T @ self._push_u(q[0], pushes)
        return float(dq @ generalized)

    def ground_forces(
        self,
        q: ArrayLike,
        dq: ArrayLike,
        tau: ArrayLike,
        force: ArrayLike | None = None,
        point: ArrayLike | None = None,
        *,
        psi: float = 0.0,
    ) -> GroundForces:
        r"""Return the ground reaction forces on the wheels, in [N].

        The tangential force follows from each wheel's spin equation (14c) with the
        rolling-resistance couple, $f_j = -(I_w\ddot\theta_j + \bar\tau_j)/R - F_j$;
        the total normal force from the momentum of the robot along the ground's
        normal; the split of the normal force from the balance of moments about the
        forward axis through the axle midpoint (the centripetal load transfer, the
        body's roll inertia and the wheels' gyroscopic moment). On an incline the
        in-plane part of gravity enters as forces at the bodies' centres of mass.
        Arguments as in [`accelerations`][twip.model.TWIPModel.accelerations].
        """
        q = as_vector(q, 3, "q")
        dq = as_vector(dq, 3, "dq")
        tau = as_vector(tau, 2, "tau")
        return self.ground_forces_of_rows(q, dq, tau, push_array(force, point, self._L),
                                          float(psi))

    def slope_rows(self, psi: float) -> FloatArray:
        """Return the in-plane part of gravity as (3, 6) push rows ``[force, point]``.

        The body's weight component at its CoM and each wheel's at its centre, force
        in [N] in the heading frame, point in [m] in body coordinates; empty (0, 6) on
        flat ground. ``psi`` is the heading in [rad] in the plane's frame.
        """
        if self._slope_gravity == 0.0:
            return _NO_PUSH
        p = self.params
        forward = -self._slope_gravity * math.cos(psi)
        left = self._slope_gravity * math.sin(psi)
        half = 0.5 * self._W
        return np.array([
            [p.body_mass * forward, p.body_mass * left, 0.0, 0.0, 0.0, self._L],
            [p.wheel_mass * forward, p.wheel_mass * left, 0.0, 0.0, -half, 0.0],
            [p.wheel_mass * forward, p.wheel_mass * left, 0.0, 0.0, half, 0.0],
        ])

    def ground_forces_of_rows(self, q: FloatArray, dq: FloatArray, tau: FloatArray,
                              pushes: FloatArray, psi: float = 0.0) -> GroundForces:
        """`ground_forces` without validation, pushes as (k, 6) rows (the plant's path).

        Computed by the compiled [`ground_reaction`][twip.model.ground_reaction].
        """
        state = np.zeros(STATE_SIZE)
        state[State.PSI] = psi
        state[Q_SLICE] = q
        state[DQ_SLICE] = dq
        return ground_forces_of(ground_reaction(self._constants, state,
                                                np.asarray(tau, dtype=np.float64), pushes))

    # --- linearization ------------------------------------------------------------------
    def linearize(
        self,
        q: ArrayLike = (0.0, 0.0, 0.0),
        dq: ArrayLike = (0.0, 0.0, 0.0),
        tau: ArrayLike = (0.0, 0.0),
        step: float = 1e-6,
    ) -> tuple[FloatArray, FloatArray]:
        """Return (A, B) of the linearization of ``[q, dq]`` dynamics by central differences.

        The state is ``[φ, θ_r, θ_l, φ̇, θ̇_r, θ̇_l]``; A is (6, 6) and B is (6, 2).
        """
        q = as_vector(q, 3, "q")
        dq = as_vector(dq, 3, "dq")
        tau = as_vector(tau, 2, "tau")
        x0 = np.concatenate([q, dq])

        def f(x: FloatArray, u: FloatArray) -> FloatArray:
            return np.concatenate([x[3:], self.accelerations(x[:3], x[3:], u)])

        A = np.zeros((6, 6))
        B = np.zeros((6, 2))
        for i in range(6):
            e = np.zeros(6)
            e[i] = step
            A[:, i] = (f(x0 + e, tau) - f(x0 - e, tau)) / (2 * step)
        for i in range(2):
            e = np.zeros(2)
            e[i] = step
            B[:, i] = (f(x0, tau + e) - f(x0, tau - e)) / (2 * step)
        return A, B


# --- kernels of the simulator's hot path (compiled by twip._jit) ----------------------------

_ZERO3 = np.zeros(3)


@jit
def push_on_speeds(phi, pushes):
    """Generalized force (3,) on ``[v, ψ̇, φ̇]`` of pushes given as (k, 6) rows [force, point]."""
    s, c = np.sin(phi), np.cos(phi)
    out = np.zeros(3)
    for i in range(pushes.shape[0]):
        fx, fy, fz = pushes[i, 0], pushes[i, 1], pushes[i, 2]
        px, py, pz = pushes[i, 3], pushes[i, 4], pushes[i, 5]
        forward = c * px + s * pz  # the point's forward offset in the heading frame
        up = c * pz - s * px  # the point's height above the axle
        out[0] += fx
        out[1] += forward * fy - py * fx
        out[2] += up * fx - forward * fz
    return out


@jit
def rolling_forces(k, dth_r, dth_l):
    """Rolling resistance ``(F_r, F_l)`` in [N] of wheel speeds in [rad/s] (module doc)."""
    R, viscous, coulomb, speed = k[0], k[9], k[10], k[11]
    v_r = R * dth_r
    v_l = R * dth_l
    return (viscous * v_r + coulomb * np.tanh(v_r / speed),
            viscous * v_l + coulomb * np.tanh(v_l / speed))


@jit
def slope_on_speeds(k, phi, psi):
    """Generalized force (3,) on ``[v, ψ̇, φ̇]`` of the in-plane part of gravity (incline)."""
    mbL, gs, mass = k[3], k[12], k[13]
    s, c = np.sin(phi), np.cos(phi)
    forward = -gs * np.cos(psi)
    left = gs * np.sin(psi)
    return mass * forward, mbL * s * left, mbL * c * forward


@jit
def speed_accelerations(k, phi, dphi, dth_r, dth_l, tau_r, tau_l, push_v, push_w, push_p):
    """Return (v̇, ψ̈, φ̈) of the equations in the module docstring.

    ``k`` is [`TWIPModel.constants`][twip.model.TWIPModel] (indices ``K_*``): ``[R, W, b, m_b L,
    m_b g L cos α, I_xx − I_zz + m_b L², m_v, I_yy + m_b L², I_ω(0), c_v,
    C_rr m g cos α / 2, v_ε, g sin α, m]``; the push terms are the generalized forces
    on ``[v, ψ̇, φ̇]`` of pushes (and of the incline, added by the caller).
    """
    R, W, b, mbL, mbgL, kxz, mv, J, yaw0 = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
    s, c = np.sin(phi), np.cos(phi)
    v = 0.5 * R * (dth_r + dth_l)
    w = R / W * (dth_r - dth_l)
    tr = tau_r + b * (dth_r - dphi)
    tl = tau_l + b * (dth_l - dphi)
    roll_r, roll_l = rolling_forces(k, dth_r, dth_l)
    fv = -(tr + tl) / R - (roll_r + roll_l) + mbL * s * (dphi * dphi + w * w) + push_v
    fw = (-W / (2.0 * R) * (tr - tl) - 0.5 * W * (roll_r - roll_l)
          - 2.0 * kxz * s * c * dphi * w - mbL * s * v * w + push_w)
    fp = tr + tl + kxz * s * c * w * w + mbgL * s + push_p
    a = mbL * c
    det = mv * J - a * a
    dv = (J * fv - a * fp) / det
    ddphi = (mv * fp - a * fv) / det
    dw = fw / (yaw0 + kxz * s * s)
    return dv, dw, ddphi


@jit
def state_rate(k, state, tau, pushes):
    """Time derivative (9,) of the full state (see `TWIPModel.state_derivative`)."""
    out = np.empty(9)
    fill_state_rate(k, state, tau, pushes, out)
    return out


@jit
def fill_state_rate(k, state, tau, pushes, out):
    """Write the time derivative (9,) of the full state into ``out`` (`state_rate`)."""
    R, W = k[0], k[1]
    psi, phi = state[2], state[3]
    dphi, dth_r, dth_l = state[6], state[7], state[8]
    push = push_on_speeds(phi, pushes)
    slope_v, slope_w, slope_p = slope_on_speeds(k, phi, psi)
    dv, dw, ddphi = speed_accelerations(k, phi, dphi, dth_r, dth_l, tau[0], tau[1],
                                        push[0] + slope_v, push[1] + slope_w,
                                        push[2] + slope_p)
    v = 0.5 * R * (dth_r + dth_l)
    half = 0.5 * W * dw
    out[0] = v * np.cos(psi)
    out[1] = v * np.sin(psi)
    out[2] = R / W * (dth_r - dth_l)
    out[3] = dphi
    out[4] = dth_r
    out[5] = dth_l
    out[6] = ddphi
    out[7] = (dv + half) / R
    out[8] = (dv - half) / R


#: Order of the (5,) array of [`ground_reaction`][twip.model.ground_reaction]: ``[f_r, f_l, n_r,
#: n_l, lateral]``.
GROUND_SIZE: int = 5


def ground_forces_of(values: FloatArray) -> GroundForces:
    """Return the `GroundForces` of a (5,) array ``[f_r, f_l, n_r, n_l, lateral]`` in [N]."""
    return GroundForces(tangential=values[0:2].copy(), normal=values[2:4].copy(),
                        lateral=float(values[4]))


@jit
def ground_reaction(k, state, tau, pushes):
    """Ground reaction forces ``[f_r, f_l, n_r, n_l, lateral]`` in [N] (see `TWIPModel`).

    The compiled body of [`TWIPModel.ground_forces`][twip.model.TWIPModel.ground_forces]: ``k`` is
    [`TWIPModel.constants`][twip.model.TWIPModel], ``state`` the full state (9,), ``tau`` the
    torques (2,)
    in [N·m], ``pushes`` the active pushes as (k, 6) rows ``[force, point]``; on an
    incline the in-plane part of gravity enters as forces at the bodies' centres of mass
    ([`TWIPModel.slope_rows`][twip.model.TWIPModel.slope_rows], summed after the pushes).
    """
    R, W, b, gs = k[K_R], k[K_W], k[K_B], k[K_SLOPE_GRAVITY]
    L, mb, mw, iw = k[K_L], k[K_MB], k[K_MW], k[K_IW]
    ixx, iyy, izz = k[K_IXX], k[K_IYY], k[K_IZZ]
    psi, phi = state[2], state[3]
    dphi, dth_r, dth_l = state[6], state[7], state[8]
    s, c = np.sin(phi), np.cos(phi)
    push = push_on_speeds(phi, pushes)
    if gs != 0.0:
        slope_v, slope_w, slope_p = slope_on_speeds(k, phi, psi)
        push[0] += slope_v
        push[1] += slope_w
        push[2] += slope_p
    dv, dw, ddphi = speed_accelerations(k, phi, dphi, dth_r, dth_l, tau[0], tau[1],
                                        push[0], push[1], push[2])
    half = 0.5 * W * dw
    v = 0.5 * R * (dth_r + dth_l)
    w = R / W * (dth_r - dth_l)
    roll_r, roll_l = rolling_forces(k, dth_r, dth_l)
    out = np.empty(GROUND_SIZE)
    out[0] = -(iw * ((dv + half) / R) + (tau[0] + b * (dth_r - dphi))) / R - roll_r
    out[1] = -(iw * ((dv - half) / R) + (tau[1] + b * (dth_l - dphi))) / R - roll_l
    # body CoM acceleration in the heading frame
    a_y = L * s * dw + 2.0 * L * c * dphi * w + v * w
    a_z = -L * (s * ddphi + c * dphi * dphi)
    # body rotational inertia torque (I α + ω × I ω), body-frame x and z components
    t_x = ixx * (-c * dphi * w - s * dw) + (izz - iyy) * c * dphi * w
    t_z = izz * (-s * dphi * w + c * dw) + (ixx - iyy) * s * dphi * w
    roll_rate_of_momentum = c * t_x + s * t_z
    fy_tot = fz_tot = moment_x = 0.0
    for i in range(pushes.shape[0]):
        fy, fz = pushes[i, 1], pushes[i, 2]
        px, py, pz = pushes[i, 3], pushes[i, 4], pushes[i, 5]
        fy_tot += fy
        fz_tot += fz
        moment_x += py * fz - (c * pz - s * px) * fy
    if gs != 0.0:  # the slope rows: the body's weight at its CoM, the wheels' at their centres
        left = gs * np.sin(psi)
        fy_tot += mb * left
        moment_x += -(c * L) * (mb * left)
        fy_tot += mw * left  # the wheels' rows add no moment: their points are on the axle
        fy_tot += mw * left
    lateral = mb * a_y + 2.0 * mw * v * w - fy_tot
    total_normal = k[K_NORMAL_WEIGHT] + mb * a_z - fz_tot
    difference = (2.0 / W) * (
        R * lateral
        + moment_x
        - roll_rate_of_momentum
        + mb * L * c * a_y
        + iw * w * (dth_r + dth_l)
    )
    out[2] = 0.5 * (total_normal + difference)
    out[3] = 0.5 * (total_normal - difference)
    out[4] = lateral
    return out


# Dormand–Prince 5(4), the tableau of MATLAB's ode45 and scipy's RK45
_DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_DP_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
_DP_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_DP_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])


@jit
def integrate_dopri(k, y0, t0, t1, tau, pushes, rtol, atol, first_step):
    """Integrate `state_rate` from t0 to t1 by adaptive Dormand–Prince 5(4).

    The same tableau, error norm (RMS of the error over ``atol + rtol·max(|y|, |y_new|)``)
    and step-size control (safety 0.9, factors in [0.2, 10], no growth right after a
    rejection) as ``scipy.integrate.RK45``, compiled. Returns (y(t1), last accepted
    step, success).
    """
    n = y0.shape[0]
    y = y0.copy()
    # the stage and the candidate step in preallocated buffers, the rates written in
    # place (`fill_state_rate`): the arithmetic of one allocation per stage, without them
    stage = np.empty(n)
    y_new = np.empty(n)
    t = t0
    h = min(first_step, t1 - t0)
    K = np.empty((7, n))
    fill_state_rate(k, y, tau, pushes, K[0])
    last = h
    for _ in range(100000):
        if t >= t1:
            return y, last, True
        h = min(h, t1 - t)
        rejected = False
        while True:
            # element by element (array expressions compile numba's broadcasting machinery)
            for s in range(1, 6):
                for i in range(n):
                    stage[i] = y[i]
                for j in range(s):
                    weight = h * _DP_A[s, j]
                    for i in range(n):
                        stage[i] += weight * K[j, i]
                fill_state_rate(k, stage, tau, pushes, K[s])
            for i in range(n):
                y_new[i] = y[i]
            for s in range(6):
                weight = h * _DP_B[s]
                for i in range(n):
                    y_new[i] += weight * K[s, i]
            fill_state_rate(k, y_new, tau, pushes, K[6])
            total = 0.0
            for i in range(n):
                e = 0.0
                for s in range(7):
                    e += _DP_E[s] * K[s, i]
                scale = atol + rtol * max(abs(y[i]), abs(y_new[i]))
                total += (h * e / scale) ** 2
            norm = np.sqrt(total / n)
            if norm < 1.0:
                factor = 10.0 if norm == 0.0 else min(10.0, 0.9 * norm ** -0.2)
                if rejected:
                    factor = min(1.0, factor)
                t = t + h
                last = h
                y, y_new = y_new, y  # the accepted step; the old buffer is the next candidate
                for i in range(n):
                    K[0, i] = K[6, i]
                h = h * factor
                break
            h = h * max(0.2, 0.9 * norm ** -0.2)
            rejected = True
            if h < 1e-14 * max(abs(t), 1.0):
                return y, last, False
    return y, last, False


#: Columns of a push table (see [`advance_plant`][twip.model.advance_plant]): start, end in [s],
#: then the row
#: ``[force, point]`` of [`push_array`][twip.model.push_array] (force in [N], heading frame; point
#: in [m],
#: body coordinates).
PUSH_TABLE_WIDTH: int = 8


@jit
def active_push_rows(table, t):
    """The (k, 6) rows ``[force, point]`` of the pushes of ``table`` acting at ``t`` in [s].

    A push acts on ``[start, end)``; the rows keep the table's order.
    """
    count = 0
    for i in range(table.shape[0]):
        if table[i, 0] <= t < table[i, 1]:
            count += 1
    rows = np.empty((count, 6))
    j = 0
    for i in range(table.shape[0]):
        if table[i, 0] <= t < table[i, 1]:
            rows[j] = table[i, 2:8]
            j += 1
    return rows


@jit
def advance_plant(k, y0, t0, t1, tau, table, rtol, atol, step_size):
    """One step of the built-in plant: integrate over [t0, t1], then its ground forces.

    The interval is cut at every push start and end strictly inside it (with the
    tolerance of [`twip.disturbances.breakpoints`][twip.disturbances.breakpoints]), each piece
    integrated by
    [`integrate_dopri`][twip.model.integrate_dopri] under the pushes acting at its midpoint, from
    the last
    accepted step size (``step_size``; 0 for none yet: then min(1 ms, piece)). The
    ground forces are those at t1 under the pushes acting from t1 on.

    Args:
        k: [`TWIPModel.constants`][twip.model.TWIPModel].
        y0: Full state (9,) at t0.
        t0: Start time in [s].
        t1: End time in [s].
        tau: Torques (2,) in [N·m], held over the step.
        table: Pushes (n, 8): ``[start, end, force (3), point (3)]`` (see
            [`PUSH_TABLE_WIDTH`][twip.model.PUSH_TABLE_WIDTH]).
        rtol: Relative tolerance.
        atol: Absolute tolerance.
        step_size: Last accepted step size in [s], or 0.

    Returns:
        (state at t1, last accepted step size, success, start and end in [s] of the
        piece that failed (t1, t1 on success), ground forces (5,) as
        [`ground_reaction`][twip.model.ground_reaction]).
    """
    tol = 1e-12 * max(1.0, abs(t1))
    n = table.shape[0]
    inner = np.empty(2 * n)
    m = 0
    for i in range(n):
        for edge in (table[i, 0], table[i, 1]):
            if t0 + tol < edge < t1 - tol:
                inner[m] = edge
                m += 1
    for i in range(1, m):  # insertion sort of the few edges (np.sort costs seconds to compile)
        edge = inner[i]
        j = i - 1
        while j >= 0 and inner[j] > edge:
            inner[j + 1] = inner[j]
            j -= 1
        inner[j + 1] = edge
    y = y0
    a = t0
    for i in range(m + 1):
        b = t1 if i == m else inner[i]
        if b == a:  # a repeated edge
            continue
        first = step_size if step_size > 0.0 else min(1e-3, b - a)
        y, step, ok = integrate_dopri(k, y, a, b, tau, active_push_rows(table, 0.5 * (a + b)),
                                      rtol, atol, first)
        if not ok:
            return y, step_size, False, a, b, np.full(GROUND_SIZE, np.nan)
        step_size = step
        a = b
    return y, step_size, True, t1, t1, ground_reaction(k, y, tau, active_push_rows(table, t1))
