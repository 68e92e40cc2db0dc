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
        kin_cols = POSITION_INDEX if self.position_form else VELOCITY_INDEX

        def x(k: int) -> int:  # first column of X_k, k = 1..N
            return nx * (k - 1)

        def u(k: int) -> int:  # first column of U_k, k = 1..N-1
            return nx * N + nu * (k - 1)

        generic_B = model.input_matrix(0.3)
        self._B_mask = generic_B != 0.0
        generic_K = model.kinematics(-0.1, 0.4)
        self._K_mask = generic_K != 0.0
        m = generic_K.shape[0]
        trip = _Triplets()
        lower: list[FloatArray] = []
        upper: list[FloatArray] = []
        equality: list[NDArray[np.bool_]] = []
        row = 0
        # (20) initial condition
        eye = np.arange(nx)
        trip.add(row + eye, x(1) + eye, 1.0)
        self._initial_rows = slice(row, row + nx)
        lower.append(np.zeros(nx))
        upper.append(np.zeros(nx))
        equality.append(np.ones(nx, bool))
        row += nx
        # (21) dynamics
        self._B_slots = []
        self._dynamics_rows = slice(row, row + nx * (N - 1))
        A_mask = model.A_d != 0.0
        for k in range(1, N):
            trip.add(row + eye, x(k + 1) + eye, 1.0)
            trip.add_dense(row, x(k), -model.A_d, A_mask)
            self._B_slots.append(trip.add_dense(row, u(k), -generic_B, self._B_mask))
            lower.append(model.G_d.copy())
            upper.append(model.G_d.copy())
            equality.append(np.ones(nx, bool))
            row += nx
        # (22) kinematics, k = 2..N
        self._K_slots = []
        self._kin_rows = slice(row, row + m * (N - 1))
        wide = np.zeros((m, nx))
        wide_mask = np.zeros((m, nx), bool)
        wide_mask[:, kin_cols] = self._K_mask
        for k in range(2, N + 1):
            self._K_slots.append(trip.add_dense(row, x(k), wide, wide_mask))
            lower.append(np.zeros(m))
            upper.append(np.zeros(m))
            equality.append(np.ones(m, bool))
            row += m
        self._kin_cols = kin_cols
        # (23b) friction cone
        mu = params.friction_coefficient
        if config.friction_cone:
            for k in range(1, N):
                for r, (f, n) in enumerate(((StackedInput.F_R, StackedInput.N_R),
                                            (StackedInput.F_L, StackedInput.N_L))):
                    base = row + 2 * r
                    trip.add(np.array([base, base, base + 1, base + 1]),
                             u(k) + np.array([f, n, f, n]), np.array([1.0, -mu, -1.0, -mu]))
                lower.append(np.full(4, -np.inf))
                upper.append(np.zeros(4))
                equality.append(np.zeros(4, bool))
                row += 4
        # (23c) torque limits
        tmax = params.max_torque
        self._torque_cols = np.array(
            [u(k) + j for k in range(1, N) for j in (StackedInput.TAU_R, StackedInput.TAU_L)]
        )
        trip.add(row + np.arange(len(self._torque_cols)), self._torque_cols, 1.0)
        lower.append(np.full(len(self._torque_cols), -tmax))
        upper.append(np.full(len(self._torque_cols), tmax))
        equality.append(np.zeros(len(self._torque_cols), bool))
        row += len(self._torque_cols)
        # (23d) motor speed, k = 2..N
        if config.motor_speed_limit:
            wmax = params.max_motor_speed
            phi_rate = VELOCITY_INDEX[Coordinate.PHI]
            for k in range(2, N + 1):
                for r, theta in enumerate((Coordinate.THETA_R, Coordinate.THETA_L)):
                    trip.add(np.array([row + r, row + r]),
                             x(k) + np.array([VELOCITY_INDEX[theta], phi_rate]),
                             np.array([1.0, -1.0]))
                lower.append(np.full(2, -wmax))
                upper.append(np.full(2, wmax))
                equality.append(np.zeros(2, bool))
                row += 2
        # beyond the paper: v_r − v_l fixed each tick (twip.mpc.load_split), k = 1..N-1
        self._load_split_rows = slice(row, row)
        if getattr(config, "load_split", "free") != "free":
            for k in range(1, N):
                trip.add(np.array([row, row]), u(k) + np.array([StackedInput.V_R,
                                                                StackedInput.V_L]),
                         np.array([1.0, -1.0]))
                row += 1
            self._load_split_rows = slice(row - (N - 1), row)
            lower.append(np.zeros(N - 1))
            upper.append(np.zeros(N - 1))
            equality.append(np.ones(N - 1, bool))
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
