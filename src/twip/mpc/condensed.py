r"""The condensed form of QP (24): states and equality constraints eliminated.

The kinematics (22) hold for k = 2..N, so at every step the input must satisfy
$E u_k = e_k$ with $E = K\,B_{acc}(\phi_c)$ (K the kinematic relations on
the coordinates, $B_{acc}$ the map from the stacked input to the accelerations)
and $e_k = -K g - \gamma_k K\dot p_1/\Delta t$
([`mismatch_schedule`][twip.mpc.horizon.mismatch_schedule]). The
solutions are $u_k = \bar u_k + N\xi_k$ where the free variables ξ_k are the
two motor torques and the split of the vertical load $v_r - v_l$ (and, when
(22i–j) is dropped, the body's horizontal force). The accelerations are then affine in
ξ, and the states follow by double integration:

$$
p_b[k] = p_b[1] + (k-1)\Delta t\,\dot p_b[1] + \sum_{i<k}(k-i-\tfrac12)\Delta t^2 a_i,
\qquad \dot p_b[k] = \dot p_b[1] + \Delta t\sum_{i<k} a_i .
$$

With diagonal Q the Hessian is a sum of Kronecker products of constant horizon
matrices with 3×3 blocks, so a tick costs a handful of small matrix products.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from twip._jit import jit, matmul, matvec, solve
from twip.decomposition import (
    COORDINATE_COUNT,
    STACKED_INPUT_SIZE,
    VELOCITY_INDEX,
    Coordinate,
    StackedInput,
    StackedModel,
)
from twip.exceptions import ParameterError
from twip.mpc.config import MPCConfig
from twip.mpc.horizon import TickData, mismatch_schedule
from twip.params import RobotParams

FloatArray = NDArray[np.float64]
_S_B, _PHI = int(Coordinate.S_B), int(Coordinate.PHI)


class CondensedQP:
    """Condensed QP over ξ = (τ_r, τ_l, v_r − v_l[, H]) per step, built once, updated per tick.

    Args:
        model: The stacked body-and-wheels model.
        params: Robot parameters (limits, friction).
        config: MPC settings.
        compiled: Run the per-tick update compiled by numba (False: plain numpy, the
            same source; used to check the compiled one).
    """

    def __init__(self, model: StackedModel, params: RobotParams, config: MPCConfig,
                 compiled: bool = True) -> None:
        self.model = model
        self.config = config
        steps = config.horizon - 1
        self.steps = steps
        dt = config.sampling_period
        # free and remaining input directions
        e = np.eye(STACKED_INPUT_SIZE)
        free = [e[StackedInput.TAU_R], e[StackedInput.TAU_L],
                e[StackedInput.V_R] - e[StackedInput.V_L]]
        rest = [e[StackedInput.H_R], e[StackedInput.H_L],
                e[StackedInput.V_R] + e[StackedInput.V_L],
                e[StackedInput.F_R], e[StackedInput.F_L], e[StackedInput.N_R], e[StackedInput.N_L]]
        if not model.couple_body_wheels:
            # without (22i-j) the body's horizontal force is free too
            free.append(e[StackedInput.H_R] + e[StackedInput.H_L])
            rest = [e[StackedInput.H_R] - e[StackedInput.H_L], *rest[2:]]
        self.F_free = np.array(free).T * np.array([1.0, 1.0, 0.5] + [0.5] * (len(free) - 3))
        self.F_rest = np.array(rest).T
        self.free_count = self.F_free.shape[1]
        self.F_all = np.hstack([self.F_free, self.F_rest])
        # columns of K·Z that form the right-hand sides: E F_free, −K g, −K ṗ_1/Δt
        self._rhs_columns = np.r_[np.arange(self.free_count), STACKED_INPUT_SIZE,
                                  STACKED_INPUT_SIZE + 1]
        if self.F_rest.shape[1] != model.relation_count:
            raise ParameterError("couple_body_wheels", model.couple_body_wheels,
                                 "a kinematic set that fixes all but the free inputs")
        self.size = steps * self.free_count
        # horizon integration matrices (k = 2..N by rows, steps i = 1..N-1 by columns)
        j = np.arange(steps)[:, None]
        i = np.arange(steps)[None, :]
        self.S_p = np.where(i <= j, (j - i + 0.5) * dt * dt, 0.0)
        self.S_v = np.where(i <= j, dt, 0.0)
        self.elapsed = (np.arange(steps) + 1.0) * dt
        self.gamma = mismatch_schedule(config.kinematics_form, steps)
        w = np.asarray(config.state_weights)
        self.q_pos, self.q_vel = w[:4], w[4:]
        self.SpTSp = self.S_p.T @ self.S_p
        self.SvTSv = self.S_v.T @ self.S_v
        # constant part of the Hessian: torques and load split
        diag = np.zeros(self.free_count)
        diag[:2] = 2.0 * config.torque_weight
        diag[2] = 2.0 * config.load_split_weight
        self.H_input = np.diag(np.tile(diag, steps))
        # simple bounds: torques
        tmax = params.max_torque
        lb = np.full(self.free_count, -np.inf)
        ub = np.full(self.free_count, np.inf)
        lb[:2], ub[:2] = -tmax, tmax
        simple_lb = np.tile(lb, steps)
        simple_ub = np.tile(ub, steps)
        # friction cone (23b) rows on the stacked input; on a measured load
        # (config.friction_load) the rows bound f_j alone, and a last column holds
        # μ_s n̂_j, the rows' constant bound (set_cone_load)
        mu = params.friction_coefficient
        self.friction_coefficient = mu
        self.measured_load = getattr(config, "friction_load", "plan") == "measured"
        G = np.zeros((4, STACKED_INPUT_SIZE + (1 if self.measured_load else 0)))
        G[0, [StackedInput.F_R, StackedInput.N_R]] = [1.0, -mu]
        G[1, [StackedInput.F_R, StackedInput.N_R]] = [-1.0, -mu]
        G[2, [StackedInput.F_L, StackedInput.N_L]] = [1.0, -mu]
        G[3, [StackedInput.F_L, StackedInput.N_L]] = [-1.0, -mu]
        self.G_friction = G
        if self.measured_load:
            G[:, [StackedInput.N_R, StackedInput.N_L]] = 0.0
            self.set_cone_load(np.full(2, 0.5 * params.total_mass * params.gravity))
        # motor speed (23d): rates of θ_j − φ
        Mm = np.zeros((2, COORDINATE_COUNT))
        Mm[0, [Coordinate.THETA_R, Coordinate.PHI]] = [1.0, -1.0]
        Mm[1, [Coordinate.THETA_L, Coordinate.PHI]] = [1.0, -1.0]
        self.M_motor = Mm
        self.max_motor_speed = params.max_motor_speed
        self.dt = dt
        row_count = steps * ((4 if config.friction_cone else 0)
                             + (2 if config.motor_speed_limit else 0))
        self.C = np.zeros((row_count, self.size))
        # all bounds in one array each, simple bounds first: lb ≤ ξ ≤ ub, cl ≤ Cξ ≤ cu.
        # They are read at every solve: write into them in place (e.g. lower[2::nf] =
        # upper[2::nf] = value fixes the load split v_r − v_l, index 2 of each step's
        # block); update() rewrites only cl and cu
        self.lower = np.concatenate([simple_lb, np.full(row_count, -np.inf)])
        self.upper = np.concatenate([simple_ub, np.full(row_count, np.inf)])
        self.lb, self.cl = self.lower[: self.size], self.lower[self.size :]
        self.ub, self.cu = self.upper[: self.size], self.upper[self.size :]
        # filled by update()
        self.H = np.zeros((self.size, self.size))
        self.g = np.zeros(self.size)
        self.N = np.zeros((STACKED_INPUT_SIZE, self.free_count))
        self.u_bar = np.zeros((steps, STACKED_INPUT_SIZE))
        self._kernel = condense_compiled if compiled else condense
        #: The coordinates' constant accelerations (10,): gravity, plus an assumed
        #: external wrench on the body
        #: ([`set_disturbance`][twip.mpc.condensed.CondensedQP.set_disturbance]).
        self.constant_acceleration = model.gravity.copy()

    def bind(self, views: dict[str, FloatArray]) -> None:
        """Use the given arrays (views into a workspace, same shapes) instead of its own."""
        for name in ("F_free", "F_rest", "F_all", "constant_acceleration", "gamma", "elapsed",
                     "S_p", "S_v", "q_pos", "q_vel", "SpTSp", "SvTSv", "H_input",
                     "G_friction", "M_motor", "H", "g", "C", "N", "u_bar", "lower", "upper"):
            source = views["elapsed_steps" if name == "elapsed" else name]
            if source.shape != getattr(self, name).shape:
                raise ValueError(f"{name}: shape {source.shape}, expected "
                                 f"{getattr(self, name).shape}")
            setattr(self, name, source)
        self.lb, self.cl = self.lower[: self.size], self.lower[self.size :]
        self.ub, self.cu = self.upper[: self.size], self.upper[self.size :]

    def set_disturbance(self, body_acceleration: float, pitch_acceleration: float) -> None:
        """Set the constant s̈_b [m/s²] and φ̈ [rad/s²] that an external wrench adds."""
        acc = self.constant_acceleration
        acc[:] = self.model.gravity
        acc[_S_B] += body_acceleration  # plain ints: an IntEnum index costs microseconds
        acc[_PHI] += pitch_acceleration

    def set_cone_load(self, load: FloatArray) -> None:
        r"""Bound each wheel's ground force by μ_s times ``load`` from the next solve on.

        The friction rows (23b) become $|f_j| \le \mu_s \hat n_j$ at every step of the
        horizon, $\hat n_j$ the given normal force (not the plan's); the torque then
        carries the wheel's own inertia on top ($\tau_j = f_j R + I_w \ddot\theta_j$).

        Args:
            load: The normal forces ``[n_r, n_l]`` in [N] on the wheels (negative is
                read as 0: a wheel off the ground carries no tangential force).

        Raises:
            ParameterError: If the QP was not built with ``friction_load="measured"``, or
                ``load`` is not two finite numbers.
        """
        if not self.measured_load:
            raise ParameterError("friction_load", "plan",
                                 "measured, to set the cone's load from outside")
        n = np.asarray(load, dtype=np.float64)
        if n.shape != (2,) or not np.all(np.isfinite(n)):
            raise ParameterError("load", load, "two finite normal forces [n_r, n_l] in N")
        n = np.maximum(n, 0.0)
        column = self.G_friction[:, -1]
        column[:2] = self.friction_coefficient * n[0]
        column[2:] = self.friction_coefficient * n[1]

    def update(self, tick: TickData) -> None:
        """Rebuild H, g and the constraints for this tick's φ_c, measurement and reference."""
        status = self._kernel(
            tick.acceleration, tick.kinematics, tick.state, tick.reference,
            self.F_free, self.F_rest, self.F_all, self.constant_acceleration, VELOCITY_INDEX,
            self.gamma, self.elapsed, self.S_p, self.S_v, self.q_pos, self.q_vel,
            self.SpTSp, self.SvTSv, self.H_input, self.G_friction, self.M_motor,
            self.config.friction_cone, self.config.motor_speed_limit,
            self.max_motor_speed, self.dt,
            self.H, self.g, self.C, self.cl, self.cu, self.N, self.u_bar,
        )
        if status != 0:
            raise ParameterError("phi_c", tick.phi_c, "a pitch where the kinematics can be solved")

    def inputs(self, xi: FloatArray) -> FloatArray:
        """Return the stacked inputs (N−1, 10) of a solution ξ."""
        return self.u_bar + xi.reshape(self.steps, self.free_count) @ self.N.T



@jit
def fill_constraint_rows(a_N, a_bar, N, u_bar, velocities, S_v, G_friction, M_motor,
                         friction_cone, motor_speed_limit, max_motor_speed, C, cl, cu):
    """Fill the rows of C and their bounds: friction cone (23b), then motor speed (23d).

    Part of [`condense`][twip.mpc.condensed.condense] (its arguments of the same names;
    ``a_N`` (10, n_f) and ``a_bar`` (N−1, 10) are the accelerations' free and constant
    parts, ``velocities`` the measured coordinates' rates).
    """
    nf = N.shape[1]
    nu = N.shape[0]
    steps = u_bar.shape[0]
    # the rows of C: block-diagonal friction rows, lower block-triangular speed rows
    rows_f = 0
    if friction_cone:
        nr = G_friction.shape[0]
        # a column beyond the stacked input: the rows' constant bound μ_s n̂_j (a
        # measured load, CondensedQP.set_cone_load); else the plan's n_j is in G
        measured = G_friction.shape[1] > nu
        if measured:
            GN = np.zeros((nr, nf))
            for r in range(nr):
                for p in range(nu):
                    if G_friction[r, p] != 0.0:
                        for c in range(nf):
                            GN[r, c] += G_friction[r, p] * N[p, c]
        else:
            GN = matmul(G_friction, N)
        for k in range(steps):
            for r in range(nr):
                for c in range(nf):
                    C[k * nr + r, k * nf + c] = GN[r, c]
                total = 0.0  # (ū_k Gᵀ)_r
                for p in range(nu):
                    if u_bar[k, p] != 0.0:
                        total += u_bar[k, p] * G_friction[r, p]
                if measured:
                    cu[k * nr + r] = G_friction[r, nu] - total
                else:
                    cu[k * nr + r] = -total
        rows_f = nr * steps
    if motor_speed_limit:
        MA = matmul(M_motor, a_N)
        nr = M_motor.shape[0]
        for j in range(steps):
            for i in range(j + 1):
                for r in range(nr):
                    for c in range(nf):
                        C[rows_f + j * nr + r, i * nf + c] = S_v[j, i] * MA[r, c]
        w1 = matvec(M_motor, velocities)
        motor = np.empty((steps, nr))  # ā M_motorᵀ
        for k in range(steps):
            for r in range(nr):
                total = 0.0
                for p in range(a_bar.shape[1]):
                    if a_bar[k, p] != 0.0:
                        total += a_bar[k, p] * M_motor[r, p]
                motor[k, r] = total
        for k in range(steps):
            for r in range(nr):
                total = 0.0
                for i in range(steps):
                    if S_v[k, i] != 0.0:
                        total += S_v[k, i] * motor[i, r]
                offset = total + w1[r]
                cu[rows_f + k * nr + r] = max_motor_speed - offset
                cl[rows_f + k * nr + r] = -max_motor_speed - offset
    return 0


def condense(acc, K, x1, reference, F_free, F_rest, F_all, gravity, velocity_index, gamma,
             elapsed, S_p, S_v, q_pos, q_vel, SpTSp, SvTSv, H_input, G_friction, M_motor,
             friction_cone, motor_speed_limit, max_motor_speed, dt,
             H, g, C, cl, cu, N, u_bar):
    """Fill H, g, C, cl, cu, N and ū of the condensed QP in place; return 0 on success.

    Written in the subset of numpy that numba compiles (see `twip._jit`): the
    same source runs compiled ([`condense_compiled`][twip.mpc.condensed.condense_compiled], the
    default) or as plain numpy.
    """
    nf = F_free.shape[1]
    nu = F_all.shape[0]
    steps = gamma.shape[0]
    velocities = x1[velocity_index]
    # E u_k = e_k (kinematics at k+1): E = K·acc; solve for the remaining inputs
    Z = np.empty((acc.shape[0], nu + 2))
    Z[:, :nu] = matmul(acc, F_all)
    Z[:, nu] = -gravity
    Z[:, nu + 1] = velocities * (-1.0 / dt)
    KZ = matmul(K, Z)
    E_rest = np.ascontiguousarray(KZ[:, nf:nu])
    rhs = np.empty((K.shape[0], nf + 2))
    rhs[:, :nf] = KZ[:, :nf]
    rhs[:, nf:] = KZ[:, nu:]
    X = solve(E_rest, rhs)
    if not np.isfinite(X[0, 0]):
        return 1
    Y = matmul(F_rest, X)  # (10, nf + 2)
    NN = np.empty_like(Y)
    NN[:, :nf] = F_free - Y[:, :nf]
    NN[:, nf:] = Y[:, nf:]
    N[:, :] = NN[:, :nf]
    for k in range(steps):
        u_bar[k, :] = Y[:, nf] + gamma[k] * Y[:, nf + 1]
    AN = matmul(acc, NN)
    a_N = np.ascontiguousarray(AN[:, :nf])
    a_bar = np.empty((steps, acc.shape[0]))
    for k in range(steps):
        a_bar[k, :] = AN[:, nf] + gravity + gamma[k] * AN[:, nf + 1]
    # body cost, eq. (18), k = 2..N. The products below are written as loops, in the
    # order of `matmul` (terms with a zero left factor skipped), without temporaries:
    # a tick then allocates only N-independent arrays
    M_b = np.ascontiguousarray(a_N[:4])
    Cp = np.empty((steps, 4))
    Cv = np.empty((steps, 4))
    for k in range(steps):
        for r in range(4):
            position = 0.0
            velocity = 0.0
            for i in range(steps):
                a = a_bar[i, r]
                weight = S_p[k, i]
                if weight != 0.0:
                    position += weight * a
                weight = S_v[k, i]
                if weight != 0.0:
                    velocity += weight * a
            Cp[k, r] = (position - reference[k + 1, r]) + (x1[r] + elapsed[k] * x1[4 + r])
            Cv[k, r] = (velocity - reference[k + 1, 4 + r]) + x1[4 + r]
    Wp = np.empty_like(M_b)
    Wv = np.empty_like(M_b)
    for r in range(4):
        Wp[r, :] = q_pos[r] * M_b[r, :]
        Wv[r, :] = q_vel[r] * M_b[r, :]
    Hp = matmul(M_b.T, Wp)
    Hv = matmul(M_b.T, Wv)
    # H = 2 (S_pᵀS_p ⊗ H_p + S_vᵀS_v ⊗ H_v) + H_input, filled block by block: the
    # blocks on and above the diagonal, each mirrored below it (S_pᵀS_p, S_vᵀS_v symmetric)
    for i in range(steps):
        for j in range(i, steps):
            sp, sv = SpTSp[i, j], SvTSv[i, j]
            for a in range(nf):
                for b in range(nf):
                    value = 2.0 * (sp * Hp[a, b] + sv * Hv[a, b])
                    H[i * nf + a, j * nf + b] = value + H_input[i * nf + a, j * nf + b]
                    if j > i:
                        H[j * nf + b, i * nf + a] = value + H_input[j * nf + b, i * nf + a]
    # g = 2 (S_pᵀ (C_p Q_p) + S_vᵀ (C_v Q_v)) M_b, step by step
    grad = np.empty(4)
    for i in range(steps):
        for r in range(4):
            position = 0.0
            velocity = 0.0
            for p in range(steps):
                weight = S_p[p, i]
                if weight != 0.0:
                    position += weight * (Cp[p, r] * q_pos[r])
                weight = S_v[p, i]
                if weight != 0.0:
                    velocity += weight * (Cv[p, r] * q_vel[r])
            grad[r] = position + velocity
        for c in range(nf):
            total = 0.0
            for r in range(4):
                if grad[r] != 0.0:
                    total += grad[r] * M_b[r, c]
            g[i * nf + c] = 2.0 * total
    fill_constraint_rows(a_N, a_bar, N, u_bar, velocities, S_v, G_friction, M_motor,
                         friction_cone, motor_speed_limit, max_motor_speed, C, cl, cu)
    return 0


#: The compiled kernel (the same source as [`condense`][twip.mpc.condensed.condense]).
condense_compiled = jit(condense)
