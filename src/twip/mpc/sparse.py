r"""The paper's sparse form of QP (24): every variable of (17).

Variables, in order: the stacked states ``X_1..X_N`` (body (3) and both wheels (11),
20 each) then the stacked inputs ``U_1..U_{N-1}`` (body input (5) and ground forces,
10 each). Rows: initial condition (20), dynamics (21), kinematics (22) for k = 2..N in
the configured form, friction cone (23b), torque limits (23c) and motor-speed limits
(23d) for k = 2..N. The sparsity pattern is fixed when the QP is built: each tick
writes only the φ_c-dependent entries of $B_d$ and the OLQP gains into the
constraint matrix's data array, and the measurement and reference into the vectors.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from twip.decomposition import (
    POSITION_INDEX,
    STACKED_INPUT_SIZE,
    STACKED_STATE_SIZE,
    VELOCITY_INDEX,
    Coordinate,
    StackedInput,
    StackedModel,
)
from twip.exceptions import ParameterError
from twip.mpc.config import MPCConfig
from twip.mpc.horizon import TickData
from twip.params import RobotParams
from twip.references import BODY_STATE_SIZE, Body

FloatArray = NDArray[np.float64]


class _Triplets:
    """COO triplets collected block by block, remembering where dynamic blocks sit."""

    def __init__(self) -> None:
        self.rows: list[NDArray[np.intp]] = []
        self.cols: list[NDArray[np.intp]] = []
        self.vals: list[FloatArray] = []
        self.count = 0

    def add(self, rows: NDArray[np.intp], cols: NDArray[np.intp], vals: FloatArray | float
            ) -> slice:
        rows, cols = np.asarray(rows).ravel(), np.asarray(cols).ravel()
        vals = np.broadcast_to(np.asarray(vals, dtype=np.float64), rows.shape).ravel()
        self.rows.append(rows)
        self.cols.append(cols)
        self.vals.append(vals.copy())
        start = self.count
        self.count += len(rows)
        return slice(start, self.count)

    def add_dense(self, row0: int, col0: int, block: FloatArray, mask: NDArray[np.bool_]) -> slice:
        r, c = np.nonzero(mask)
        return self.add(row0 + r, col0 + c, block[r, c])


class _Rows:
    """The constraint rows of the sparse QP while they are built: triplets and bounds."""

    def __init__(self) -> None:
        self.trip = _Triplets()
        self.lower: list[FloatArray] = []
        self.upper: list[FloatArray] = []
        self.equality: list[NDArray[np.bool_]] = []
        self.row = 0

    def close(self, lower: FloatArray, upper: FloatArray, equality: bool) -> None:
        """End a block of ``len(lower)`` rows with these bounds (equal: an equality)."""
        self.lower.append(lower)
        self.upper.append(upper)
        self.equality.append(np.full(len(lower), equality, bool))
        self.row += len(lower)


class SparseQP:
    """The sparse QP (24), built once with a fixed pattern and updated each tick.

    Args:
        model: The stacked body-and-wheels model.
        params: Robot parameters (limits, friction).
        config: MPC settings.
    """

    def __init__(self, model: StackedModel, params: RobotParams, config: MPCConfig) -> None:
        self.model = model
        self.config = config
        N = config.horizon
        nx, nu = STACKED_STATE_SIZE, STACKED_INPUT_SIZE
        self.horizon = N
        self.state_count = nx * N
        self.size = nx * N + nu * (N - 1)
        self.position_form = config.kinematics_form == "position"
        self._kin_cols = POSITION_INDEX if self.position_form else VELOCITY_INDEX
        rows = _Rows()
        self._add_initial_and_dynamics(rows)  # (20), (21)
        self._add_kinematics(rows)  # (22)
        self._add_limits(rows, params)  # (23b)-(23d)
        self._add_load_split(rows)  # beyond the paper
        trip, lower, upper, equality, row = (rows.trip, rows.lower, rows.upper, rows.equality,
                                             rows.row)
        x, u = self._x, self._u
        self.rows = row
        self.l = np.concatenate(lower)
        self.u = np.concatenate(upper)
        self.equality = np.concatenate(equality)
        rows_, cols_ = np.concatenate(trip.rows), np.concatenate(trip.cols)
        self._vals = np.concatenate(trip.vals)
        # permutation from triplet order to CSC data order
        marker = sp.csc_matrix(
            (np.arange(1, trip.count + 1, dtype=np.float64), (rows_, cols_)),
            shape=(row, self.size),
        )
        marker.sort_indices()
        self._perm = marker.data.astype(np.intp) - 1
        self.A = marker.copy()
        self.A.data = self._vals[self._perm]
        # cost (18): body states k = 1..N, torques, load split
        w = np.asarray(config.state_weights)
        diag = np.zeros(self.size)
        for k in range(1, N + 1):
            diag[x(k) : x(k) + BODY_STATE_SIZE] = 2.0 * w
        diag[self._torque_cols] = 2.0 * config.torque_weight
        P = sp.diags(diag).tolil()
        eps = 2.0 * config.load_split_weight
        for k in range(1, N):
            a, b = u(k) + StackedInput.V_R, u(k) + StackedInput.V_L
            P[a, a] += eps
            P[b, b] += eps
            P[a, b] -= eps
            P[b, a] -= eps
        self.P = P.tocsc()
        self._weights = w
        self._body_cols = np.concatenate(
            [np.arange(x(k), x(k) + BODY_STATE_SIZE) for k in range(1, N + 1)]
        )
        self.q = np.zeros(self.size)


    def _x(self, k: int) -> int:
        """First column of X_k, k = 1..N."""
        return STACKED_STATE_SIZE * (k - 1)

    def _u(self, k: int) -> int:
        """First column of U_k, k = 1..N-1."""
        return STACKED_STATE_SIZE * self.horizon + STACKED_INPUT_SIZE * (k - 1)

    def _add_initial_and_dynamics(self, rows: _Rows) -> None:
        """Add the initial condition (20) and the dynamics (21), k = 1..N-1."""
        model, nx, N, x, u = self.model, STACKED_STATE_SIZE, self.horizon, self._x, self._u
        generic_B = model.input_matrix(0.3)
        self._B_mask = generic_B != 0.0
        eye = np.arange(nx)
        rows.trip.add(rows.row + eye, x(1) + eye, 1.0)
        self._initial_rows = slice(rows.row, rows.row + nx)
        rows.close(np.zeros(nx), np.zeros(nx), True)
        self._B_slots = []
        self._dynamics_rows = slice(rows.row, rows.row + nx * (N - 1))
        A_mask = model.A_d != 0.0
        for k in range(1, N):
            rows.trip.add(rows.row + eye, x(k + 1) + eye, 1.0)
            rows.trip.add_dense(rows.row, x(k), -model.A_d, A_mask)
            self._B_slots.append(rows.trip.add_dense(rows.row, u(k), -generic_B, self._B_mask))
            rows.close(model.G_d.copy(), model.G_d.copy(), True)

    def _add_kinematics(self, rows: _Rows) -> None:
        """Add the kinematics (22), k = 2..N, on the position or the velocity columns."""
        generic_K = self.model.kinematics(-0.1, 0.4)
        self._K_mask = generic_K != 0.0
        m, N = generic_K.shape[0], self.horizon
        self._K_slots = []
        self._kin_rows = slice(rows.row, rows.row + m * (N - 1))
        wide = np.zeros((m, STACKED_STATE_SIZE))
        wide_mask = np.zeros((m, STACKED_STATE_SIZE), bool)
        wide_mask[:, self._kin_cols] = self._K_mask
        for k in range(2, N + 1):
            self._K_slots.append(rows.trip.add_dense(rows.row, self._x(k), wide, wide_mask))
            rows.close(np.zeros(m), np.zeros(m), True)

    def _add_limits(self, rows: _Rows, params: RobotParams) -> None:
        """Add the friction cone (23b), the torque (23c) and the motor-speed (23d) limits."""
        config, N, x, u = self.config, self.horizon, self._x, self._u
        mu = params.friction_coefficient
        if config.friction_cone and config.friction_load != "plan":
            raise ParameterError("friction_load", config.friction_load,
                                 "plan in the sparse form (a measured load: the condensed form)")
        if config.friction_cone:
            for k in range(1, N):
                for r, (f, n) in enumerate(((StackedInput.F_R, StackedInput.N_R),
                                            (StackedInput.F_L, StackedInput.N_L))):
                    base = rows.row + 2 * r
                    rows.trip.add(np.array([base, base, base + 1, base + 1]),
                                  u(k) + np.array([f, n, f, n]), np.array([1.0, -mu, -1.0, -mu]))
                rows.close(np.full(4, -np.inf), np.zeros(4), False)
        tmax = params.max_torque
        self._torque_cols = np.array(
            [u(k) + j for k in range(1, N) for j in (StackedInput.TAU_R, StackedInput.TAU_L)]
        )
        count = len(self._torque_cols)
        rows.trip.add(rows.row + np.arange(count), self._torque_cols, 1.0)
        rows.close(np.full(count, -tmax), np.full(count, tmax), False)
        if config.motor_speed_limit:
            wmax = params.max_motor_speed
            phi_rate = VELOCITY_INDEX[Coordinate.PHI]
            for k in range(2, N + 1):
                for r, theta in enumerate((Coordinate.THETA_R, Coordinate.THETA_L)):
                    rows.trip.add(np.array([rows.row + r, rows.row + r]),
                                  x(k) + np.array([VELOCITY_INDEX[theta], phi_rate]),
                                  np.array([1.0, -1.0]))
                rows.close(np.full(2, -wmax), np.full(2, wmax), False)

    def _add_load_split(self, rows: _Rows) -> None:
        """Beyond the paper: v_r − v_l fixed each tick (`twip.mpc.load_split`), k = 1..N-1."""
        N = self.horizon
        self._load_split_rows = slice(rows.row, rows.row)
        if getattr(self.config, "load_split", "free") == "free":
            return
        first = rows.row
        for k in range(1, N):
            rows.trip.add(np.array([first + k - 1, first + k - 1]),
                          self._u(k) + np.array([StackedInput.V_R, StackedInput.V_L]),
                          np.array([1.0, -1.0]))
        self._load_split_rows = slice(first, first + N - 1)
        rows.close(np.zeros(N - 1), np.zeros(N - 1), True)

    def set_disturbance(self, body_acceleration: float, pitch_acceleration: float) -> None:
        r"""Set the constant s̈_b [m/s²] and φ̈ [rad/s²] that an external wrench adds.

        The dynamics' constant term G_d of (21) becomes that of
        $G_b + (\ddot s_b, \ddot\phi)$ on the body's velocity rows, discretized
        like G_b (10).
        """
        body = self.model.body
        G = body.G.copy()
        G[Body.DS] += body_acceleration
        G[Body.DPHI] += pitch_acceleration
        G_d = np.concatenate([body.gamma @ G, self.model.G_d[BODY_STATE_SIZE:]])
        rhs = np.tile(G_d, self.horizon - 1)
        self.l[self._dynamics_rows] = rhs
        self.u[self._dynamics_rows] = rhs

    def update(self, tick: TickData) -> None:
        """Write this tick's φ_c-dependent values, measurement and reference."""
        B = self.model.input_matrix(tick.phi_c)
        values_B = -B[self._B_mask]
        for slot in self._B_slots:
            self._vals[slot] = values_B
        K = tick.kinematics
        values_K = K[self._K_mask]
        for slot in self._K_slots:
            self._vals[slot] = values_K
        self.A.data = self._vals[self._perm]
        self.l[self._initial_rows] = tick.state
        self.u[self._initial_rows] = tick.state
        if self.position_form:
            rhs = np.tile(K @ tick.state[POSITION_INDEX], self.horizon - 1)
            self.l[self._kin_rows] = rhs
            self.u[self._kin_rows] = rhs
        self.q[:] = 0.0
        self.q[self._body_cols] = (-2.0 * tick.reference * self._weights).reshape(-1)

    def fix_load_split(self, split: float) -> None:
        """Set the rows v_r − v_l = ``split`` in [N] (only with ``config.load_split``)."""
        self.l[self._load_split_rows] = split
        self.u[self._load_split_rows] = split

    def states(self, z: FloatArray) -> FloatArray:
        """Return the stacked states (N, 20) of a solution z."""
        return z[: self.state_count].reshape(self.horizon, STACKED_STATE_SIZE)

    def inputs(self, z: FloatArray) -> FloatArray:
        """Return the stacked inputs (N−1, 10) of a solution z."""
        return z[self.state_count :].reshape(self.horizon - 1, STACKED_INPUT_SIZE)
