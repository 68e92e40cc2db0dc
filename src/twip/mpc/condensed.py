r"""The condensed form of QP (24): states and equality constraints eliminated.

The kinematics (22) hold for k = 2..N, so at every step the input must satisfy
:math:`E u_k = e_k` with :math:`E = K\,B_{acc}(\phi_c)` (K the kinematic relations on
the coordinates, :math:`B_{acc}` the map from the stacked input to the accelerations)
and :math:`e_k = -K g - \gamma_k K\dot p_1/\Delta t` (:func:`mismatch_schedule`). The
solutions are :math:`u_k = \bar u_k + N\xi_k` where the free variables ξ_k are the
two motor torques and the split of the vertical load :math:`v_r - v_l` (and, when
(22i–j) is dropped, the body's horizontal force). The accelerations are then affine in
ξ, and the states follow by double integration:

.. math::
    p_b[k] = p_b[1] + (k-1)\Delta t\,\dot p_b[1] + \sum_{i<k}(k-i-\tfrac12)\Delta t^2 a_i,
    \qquad \dot p_b[k] = \dot p_b[1] + \Delta t\sum_{i<k} a_i .

With diagonal Q the Hessian is a sum of Kronecker products of constant horizon
matrices with 3×3 blocks, so a tick costs a handful of small matrix products.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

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


class CondensedQP:
    """Condensed QP over ξ = (τ_r, τ_l, v_r − v_l[, H]) per step, built once, updated per tick.

    Args:
        model: The stacked body-and-wheels model.
        params: Robot parameters (limits, friction).
        config: MPC settings.
    """

    def __init__(self, model: StackedModel, params: RobotParams, config: MPCConfig) -> None:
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
        self.lb = np.tile(lb, steps)
        self.ub = np.tile(ub, steps)
        # friction cone (23b) rows on the stacked input
        mu = params.friction_coefficient
        G = np.zeros((4, STACKED_INPUT_SIZE))
        G[0, [StackedInput.F_R, StackedInput.N_R]] = [1.0, -mu]
        G[1, [StackedInput.F_R, StackedInput.N_R]] = [-1.0, -mu]
        G[2, [StackedInput.F_L, StackedInput.N_L]] = [1.0, -mu]
        G[3, [StackedInput.F_L, StackedInput.N_L]] = [-1.0, -mu]
        self.G_friction = G
        # motor speed (23d): rates of θ_j − φ
        Mm = np.zeros((2, COORDINATE_COUNT))
        Mm[0, [Coordinate.THETA_R, Coordinate.PHI]] = [1.0, -1.0]
        Mm[1, [Coordinate.THETA_L, Coordinate.PHI]] = [1.0, -1.0]
        self.M_motor = Mm
        self.max_motor_speed = params.max_motor_speed
        self.dt = dt
        # filled by update()
        self.H = np.zeros((self.size, self.size))
        self.g = np.zeros(self.size)
        self.C = np.zeros((0, self.size))
        self.cl = np.zeros(0)
        self.cu = np.zeros(0)
        self.N = np.zeros((STACKED_INPUT_SIZE, self.free_count))
        self.u_bar = np.zeros((steps, STACKED_INPUT_SIZE))

    def update(self, tick: TickData) -> None:
        """Rebuild H, g and the constraints for this tick's φ_c, measurement and reference."""
        acc, K = tick.acceleration, tick.kinematics
        steps, nf, dt = self.steps, self.free_count, self.dt
        x1 = tick.state
        model = self.model
        velocities = x1[VELOCITY_INDEX]
        E = K @ acc
        rhs = np.empty((K.shape[0], nf + 2))
        rhs[:, :nf] = E @ self.F_free
        rhs[:, nf] = -K @ model.gravity
        rhs[:, nf + 1] = -(K @ velocities) / dt
        X = np.linalg.solve(E @ self.F_rest, rhs)
        N = self.F_free - self.F_rest @ X[:, :nf]
        u_g = self.F_rest @ X[:, nf]
        u_v = self.F_rest @ X[:, nf + 1]
        self.N = N
        self.u_bar = u_g[None, :] + self.gamma[:, None] * u_v[None, :]
        a_N = acc @ N  # (10, nf)
        a_bar = self.u_bar @ acc.T + model.gravity[None, :]  # (steps, 10)

        # body cost, eq. (18), k = 2..N
        M_b = a_N[:4]
        ref = tick.reference[1:]
        p1, v1 = x1[0:4], x1[4:8]
        Cp = p1[None, :] + self.elapsed[:, None] * v1[None, :] + self.S_p @ a_bar[:, :4] - ref[:, :4]
        Cv = v1[None, :] + self.S_v @ a_bar[:, :4] - ref[:, 4:]
        Hp = M_b.T @ (self.q_pos[:, None] * M_b)
        Hv = M_b.T @ (self.q_vel[:, None] * M_b)
        self.H = 2.0 * (np.kron(self.SpTSp, Hp) + np.kron(self.SvTSv, Hv)) + self.H_input
        grad = (self.S_p.T @ (Cp * self.q_pos) + self.S_v.T @ (Cv * self.q_vel)) @ M_b
        self.g = 2.0 * grad.reshape(-1)

        rows, lows, highs = [], [], []
        if self.config.friction_cone:
            GN = self.G_friction @ N  # (4, nf)
            rows.append(np.kron(np.eye(steps), GN))
            highs.append((-(self.u_bar @ self.G_friction.T)).reshape(-1))
            lows.append(np.full(4 * steps, -np.inf))
        if self.config.motor_speed_limit:
            MA = self.M_motor @ a_N  # (2, nf)
            w1 = self.M_motor @ velocities
            offset = w1[None, :] + self.S_v @ (a_bar @ self.M_motor.T)  # (steps, 2)
            rows.append(np.kron(self.S_v, MA))
            wmax = self.max_motor_speed
            highs.append((wmax - offset).reshape(-1))
            lows.append((-wmax - offset).reshape(-1))
        if rows:
            self.C = np.vstack(rows)
            self.cl = np.concatenate(lows)
            self.cu = np.concatenate(highs)
        else:
            self.C = np.zeros((0, self.size))
            self.cl = self.cu = np.zeros(0)

    def inputs(self, xi: FloatArray) -> FloatArray:
        """Return the stacked inputs (N−1, 10) of a solution ξ."""
        return self.u_bar + xi.reshape(self.steps, self.free_count) @ self.N.T

    def torques(self, xi: FloatArray) -> FloatArray:
        """Return the planned torques (N−1, 2) in [N·m] of a solution ξ."""
        return xi.reshape(self.steps, self.free_count)[:, :2]

    def shift(self, xi: FloatArray) -> FloatArray:
        """Return ξ shifted one step ahead (the last step repeated), for warm starts."""
        blocks = xi.reshape(self.steps, self.free_count)
        return np.vstack([blocks[1:], blocks[-1:]]).reshape(-1)

