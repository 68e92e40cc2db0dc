r"""`twip bench peers`: twip's step beside TinyMPC and qpmpc + ProxQP, in one process.

The peers solve a linear MPC of the same robot on the same recorded states: the
full-order model linearized at upright (`twip.controllers.lqr.LQRController`'s
reduced model), discretized with a zero-order hold over the DMD-MPC's sampling period
Δt, over the same horizon (N states, N − 1 inputs), with the same torque limit ±τ_max
and motor-speed limit ±ω_max ($\omega_j = \dot\theta_j - \dot\phi$). Their state
is

$$
y = D\,[s, \psi, \phi, \omega_r, \omega_l, \dot\phi], \qquad
\omega_{r,l} = \dot s / R \pm \tfrac{W}{2R}\dot\psi - \dot\phi,
$$

with D the square roots of the LQR's weights (`twip.controllers.lqr.LQRConfig`,
the speed weight spread on the motor speeds), so that the motor-speed limits are
simple bounds on y and the state cost is $\sum_k \|y_k - y^{ref}_k\|^2$, one
problem in both peers' interfaces:

- **TinyMPC** (ADMM with a cached Riccati solution; state and input box bounds);
- **qpmpc + ProxQP**: `qpmpc.MPCQP` built once; per tick the initial state,
  the cost and constraint vectors are updated and ProxQP (proxsuite's dense solver,
  updated in place and warm-started) solves the condensed QP — the pattern of a
  public wheeled-biped balancer; also timed through ``qpsolvers.solve_problem``.

Neither peer has the DMD-MPC's friction cone on the ground forces or its wheel
kinematics: their QPs are smaller than twip's (2 inputs a step against 3 free
variables and the cone rows), which favours them. Beside them run twip's default
step (`twip.mpc.DMDMPC.step`) and the *compiled floor*: the one compiled call
that it makes (`twip.mpc.fused.tick_solve_condensed`: the kernel and DAQP's C
solve), without any Python around it. Each tick times every entry in turn, so the
ratios are of one run on the same load.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.bench import (
    RecordedLoop,
    importable,
    machine_description,
    record_closed_loop,
    single_thread_blas,
    write_report,
)
from twip.controllers.lqr import LQRConfig, LQRController, discretize_zoh
from twip.decomposition import VELOCITY_INDEX
from twip.exceptions import ParameterError, SolverError
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams

FloatArray = NDArray[np.float64]

#: The horizons N of the scaling study (states; N − 1 inputs).
HORIZONS: tuple[int, ...] = (6, 12, 24, 48)
#: Entries of the report, in order.
ENTRIES: tuple[str, ...] = ("floor", "twip", "tinympc", "qpmpc-proxqp",
                            "qpmpc-proxqp-qpsolvers")
#: What each entry is, for the table.
ENTRY_TITLES: dict[str, str] = {
    "floor": "compiled floor (kernel + DAQP C, one call)",
    "twip": "twip DMD-MPC step (default)",
    "tinympc": "TinyMPC",
    "qpmpc-proxqp": "qpmpc + ProxQP (dense, in place, warm)",
    "qpmpc-proxqp-qpsolvers": "qpmpc + ProxQP via qpsolvers.solve_problem",
}
#: ProxQP's limit on its outer iterations (``max_iter``; each runs up to
#: ``max_iter_in`` = 1500 inner ones, which ProxQP reports as its iterations): qpmpc's
#: condensed QP of the unstable pendulum is badly conditioned at long horizons (N = 24:
#: cond(P) = 2e7, a cold solve about 1000 iterations), so a solve stops here and is
#: counted as not solved.
PROXQP_MAX_ITER: int = 1000
#: Above this condition number of qpmpc's condensed Hessian the qpmpc + ProxQP entries
#: are not timed: the Hessian is singular in double precision (N = 48: eigenvalues from
#: 3e16 down to a computed −6), ProxQP's dual residual stalls at 1e2–1e4, and a solve
#: runs 80–140 s into its iteration limit (1000 outer × 1500 inner iterations), or is
#: declared infeasible with smaller limits.
PROXQP_CONDITION_LIMIT: float = 1.0e12
#: The extra's packages (tinympc optional: see the ``peers`` extra in pyproject.toml).
PEER_PACKAGES: tuple[str, ...] = ("qpmpc", "proxsuite", "qpsolvers")


def peer_model(params: RobotParams, sampling_period: float
               ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Return (A_d, B_d, T, bounds) of the peers' linear model (module docstring).

    ``T`` (6, 6) maps the LQR's reduced state z = [s, ψ, φ, ṡ, ψ̇, φ̇] to y; ``bounds``
    (6,) are the limits of |y| (inf where none).
    """
    lqr = LQRController(params, LQRConfig(control_period=sampling_period))
    R, W = params.wheel_radius, params.wheel_distance
    speeds = np.eye(6)
    speeds[3] = [0.0, 0.0, 0.0, 1.0 / R, 0.5 * W / R, -1.0]  # ω_r
    speeds[4] = [0.0, 0.0, 0.0, 1.0 / R, -0.5 * W / R, -1.0]  # ω_l
    c = lqr.config
    speed_weight = c.velocity_weight * R * R / 4.0  # ṡ = R/2 (ω_r + ω_l) + R φ̇
    weights = np.array([c.position_weight, c.yaw_weight, c.pitch_weight, speed_weight,
                        speed_weight, c.pitch_rate_weight])
    T = np.diag(np.sqrt(weights)) @ speeds
    Tinv = np.linalg.inv(T)
    A_d, B_d = discretize_zoh(T @ lqr.A @ Tinv, T @ lqr.B, sampling_period)
    bounds = np.full(6, np.inf)
    bounds[3:5] = np.sqrt(speed_weight) * params.max_motor_speed
    return A_d, B_d, T, bounds


class PeerProblem:
    """The peers' per-tick input: y from a measurement, the reference over the horizon."""

    def __init__(self, params: RobotParams, sampling_period: float, horizon: int) -> None:
        self.params = params
        self.horizon = horizon
        self.A, self.B, self.T, self.bounds = peer_model(params, sampling_period)
        lqr = LQRController(params)
        self._z_map = lqr._z_map
        self.input_weight = lqr.config.torque_weight

    def state(self, q: FloatArray, dq: FloatArray, yaw: float) -> FloatArray:
        """Y (6,) of a measurement ``q`` [rad], ``dq`` [rad/s], yaw [rad]."""
        z = self._z_map @ np.concatenate((q, dq))
        z[1] = yaw
        return self.T @ z

    def reference(self, x_ref: FloatArray) -> FloatArray:
        """y_ref (N, 6) from the body reference (N, 8) (pitch and its rate zero)."""
        z = np.zeros((len(x_ref), 6))
        z[:, 0], z[:, 1], z[:, 3], z[:, 4] = x_ref[:, 0], x_ref[:, 2], x_ref[:, 4], x_ref[:, 6]
        return z @ self.T.T


class TinyPeer:
    """TinyMPC on `PeerProblem`: per tick set x0 and the reference, solve, clip."""

    def __init__(self, problem: PeerProblem) -> None:
        import tinympc

        p = problem
        self.problem = p
        self.limit = p.params.max_torque
        self.solver = tinympc.TinyMPC()
        big = 1e17
        x_bound = np.where(np.isfinite(p.bounds), p.bounds, big)
        self.solver.setup(p.A, p.B, np.eye(6), p.input_weight * np.eye(2), p.horizon,
                          rho=1.0, x_min=-x_bound, x_max=x_bound,
                          u_min=np.full(2, -self.limit), u_max=np.full(2, self.limit),
                          max_iter=100, verbose=False)
        self.solver.update_settings(en_state_bound=True, en_input_bound=True)

    def step(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float
             ) -> FloatArray:
        """Return the clipped first torques [N·m]."""
        p = self.problem
        self.solver.set_x0(p.state(q, dq, yaw))
        self.solver.set_x_ref(p.reference(x_ref).T)
        solution = self.solver.solve()
        u = np.asarray(solution["controls"], dtype=np.float64).reshape(-1)[:2]
        return np.clip(u, -self.limit, self.limit)


class QpmpcPeer:
    """qpmpc's condensed QP updated each tick and solved by ProxQP.

    Args:
        problem: The peers' problem.
        through_qpsolvers: Solve by ``qpsolvers.solve_problem`` (warm-started from the
            last solution) instead of proxsuite's dense solver updated in place.
    """

    def __init__(self, problem: PeerProblem, through_qpsolvers: bool = False) -> None:
        import qpmpc

        p = problem
        self.problem = p
        self.limit = p.params.max_torque
        steps = p.horizon - 1
        speed_rows = np.zeros((4, 6))
        speed_rows[0, 3], speed_rows[1, 4], speed_rows[2, 3], speed_rows[3, 4] = 1, 1, -1, -1
        torque_rows = np.vstack([np.eye(2), -np.eye(2)])
        C = np.vstack([speed_rows, np.zeros((4, 6))])
        D = np.vstack([np.zeros((4, 2)), torque_rows])
        e = np.concatenate([np.full(4, p.bounds[3]), np.full(4, self.limit)])
        self.mpc = qpmpc.MPCProblem(
            transition_state_matrix=p.A, transition_input_matrix=p.B,
            ineq_state_matrix=C, ineq_input_matrix=D, ineq_vector=e, nb_timesteps=steps,
            terminal_cost_weight=1.0, stage_state_cost_weight=1.0,
            stage_input_cost_weight=p.input_weight, initial_state=np.zeros(6),
            goal_state=np.zeros(6), target_states=np.zeros(6 * steps))
        self.qp = qpmpc.MPCQP(self.mpc)
        self.through_qpsolvers = through_qpsolvers
        self._x: FloatArray | None = None
        #: Solves that ended without ProxQP's "solved" (within `PROXQP_MAX_ITER`).
        self.failures = 0
        if not through_qpsolvers:
            import proxsuite

            self._solved = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED

            n, m = self.qp.P.shape[0], self.qp.G.shape[0]
            self.solver = proxsuite.proxqp.dense.QP(n, 0, m)
            self.solver.settings.eps_abs = 1e-9
            self.solver.settings.max_iter = PROXQP_MAX_ITER
            self.solver.settings.verbose = False
            self.solver.settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT)
            self.solver.init(self.qp.P, self.qp.q, None, None, self.qp.G,
                             np.full(m, -np.inf), self.qp.h)

    def step(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float
             ) -> FloatArray:
        """Return the clipped first torques [N·m]."""
        p = self.problem
        y_ref = p.reference(x_ref)
        self.mpc.update_initial_state(p.state(q, dq, yaw))
        self.mpc.update_goal_state(y_ref[-1])
        self.mpc.update_target_states(y_ref[1:].ravel())
        self.qp.update_cost_vector(self.mpc)
        self.qp.update_constraint_vector(self.mpc)
        if self.through_qpsolvers:
            import qpsolvers

            solution = qpsolvers.solve_problem(self.qp.problem, solver="proxqp",
                                               initvals=self._x, eps_abs=1e-9,
                                               max_iter=PROXQP_MAX_ITER)
            self.failures += not solution.found
            x = solution.x if solution.x is not None else np.zeros(len(self.qp.q))
            self._x = x
        else:
            self.solver.update(None, self.qp.q, None, None, self.qp.G, None, self.qp.h)
            self.solver.solve()
            self.failures += self.solver.results.info.status != self._solved
            x = self.solver.results.x
        return np.clip(np.asarray(x[:2], dtype=np.float64), -self.limit, self.limit)


class TwipEntries:
    """twip's default step and the compiled floor of the same tick, at a horizon N."""

    def __init__(self, horizon: int) -> None:
        self.controller = DMDMPC(config=MPCConfig(horizon=horizon))
        c = self.controller
        call = c._daqp_call
        if call is None:
            raise SolverError("the compiled tick needs numba and the daqp wheel's C API")
        self._call = call
        self._snapshot = np.empty(c._snapshot_size)
        self._floor = c._tick_solve

    def step(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float
             ) -> FloatArray:
        """Twip's `DMDMPC.step`."""
        return self.controller.step(q, dq, x_ref, yaw)

    def floor(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float
              ) -> FloatArray:
        """The one compiled call of the step, on arrays already in its layout."""
        c, call = self.controller, self._call
        W = c._workspace
        out = self._floor(q, dq, yaw, True, x_ref, W.data, W.layout, VELOCITY_INDEX,
                          c._sense, call.function, call.structs, call.result, call.x,
                          self._snapshot, c.params.max_torque, c._reduced_data,
                          c._reduced_plan)
        return np.array(out[4:6])


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Send the process's standard output (file descriptor 1) to the null device.

    TinyMPC's C++ core prints a line on every solve; the benchmark's own output comes
    after the timing.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def horizon_references(recording: RecordedLoop, horizon: int, sampling_period: float
                       ) -> FloatArray:
    """The recording's body references (T, N, 8) sampled over a horizon of N states."""
    elapsed = sampling_period * np.arange(horizon)
    return np.array([recording.reference.body_reference(t + elapsed, recording.states[i])
                     for i, t in enumerate(recording.time)])


def hessian_condition(P: FloatArray) -> float:
    """Condition number of a symmetric Hessian (inf when not numerically positive definite)."""
    eigenvalues = np.linalg.eigvalsh(P)
    if not eigenvalues[0] > 0.0:
        return float("inf")
    return float(eigenvalues[-1] / eigenvalues[0])


def bench_horizon(recording: RecordedLoop, horizon: int, repeats: int,
                  peers: bool = True) -> dict[str, Any]:
    """Time every entry of `ENTRIES` at one horizon on the recorded states.

    Each tick runs the entries in turn (interleaved; the order rotates from tick to
    tick), after one untimed replay.
    Returns ``{entry: {median_us, p99_us, samples}}`` plus the ratios of medians; the
    peers' entries also give ``max_torque_difference`` in [N·m] from ProxQP's torques on
    the same problem (the floor's: from twip's step), over the untimed replay.
    """
    dt = MPCConfig().sampling_period
    x_ref = horizon_references(recording, horizon, dt)
    q = [np.ascontiguousarray(v) for v in recording.q]
    dq = [np.ascontiguousarray(v) for v in recording.dq]
    yaw = [float(v) for v in recording.yaw]
    twip = TwipEntries(horizon)
    steps: dict[str, Any] = {"floor": twip.floor, "twip": twip.step}
    if peers:
        problem = PeerProblem(RobotParams(), dt, horizon)
        if importable("tinympc"):  # else the report's row has no TinyMPC entry
            steps["tinympc"] = TinyPeer(problem).step
        proxqp = {"qpmpc-proxqp": QpmpcPeer(problem),
                  "qpmpc-proxqp-qpsolvers": QpmpcPeer(problem, through_qpsolvers=True)}
        condition = hessian_condition(proxqp["qpmpc-proxqp"].qp.P)
        if condition > PROXQP_CONDITION_LIMIT:
            proxqp = {}  # not timed: see PROXQP_CONDITION_LIMIT
        for name, peer in proxqp.items():
            steps[name] = peer.step
    times: dict[str, list[float]] = {name: [] for name in steps}
    torques: dict[str, list[FloatArray]] = {name: [] for name in steps}
    clock = time.perf_counter
    names = list(steps)
    with quiet_stdout():
        for repeat in range(repeats + 1):
            for i in range(len(q)):
                # the order rotates from tick to tick: an entry that always ran right
                # after another would find (or miss) its data in the caches every time
                turn = i % len(names)
                for name in names[turn:] + names[:turn]:
                    step = steps[name]
                    start = clock()
                    tau = step(q[i], dq[i], x_ref[i], yaw[i])
                    elapsed = clock() - start
                    if repeat:  # the first replay warms up
                        times[name].append(elapsed)
                    else:
                        torques[name].append(tau)
    out: dict[str, Any] = {"horizon": horizon}
    if peers:
        out["qpmpc_hessian_condition"] = condition
    for name, values in times.items():
        us = 1e6 * np.array(values)
        out[name] = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
                     "samples": len(us)}
    for name, peer in (proxqp.items() if peers else ()):
        out[name]["not_solved"] = peer.failures  # over every replay, the untimed one too
    # how far each peer's torques are from ProxQP's solution of the same problem
    if "qpmpc-proxqp" in torques:
        reference = np.array(torques["qpmpc-proxqp"])
        for name in ("tinympc", "qpmpc-proxqp-qpsolvers"):
            if name not in torques:
                continue
            out[name]["max_torque_difference"] = float(
                np.max(np.abs(np.array(torques[name]) - reference)))
    out["floor"]["max_torque_difference"] = float(
        np.max(np.abs(np.array(torques["floor"]) - np.array(torques["twip"]))))
    base = out["twip"]["median_us"]
    out["ratios"] = {name: out[name]["median_us"] / base for name in steps}
    return out


def bench_peers(horizons: tuple[int, ...] = HORIZONS, repeats: int = 3,
                duration: float = 10.0, peers: bool = True) -> dict[str, Any]:
    """Run `bench_horizon` at every horizon on one recorded closed loop.

    Raises:
        SolverError: If a peer's package is missing (``pip install "twip-mpc[peers]"``).
    """
    if peers:
        missing = [name for name in PEER_PACKAGES if not importable(name)]
        if missing:
            raise SolverError(f"twip bench peers needs {', '.join(missing)}: "
                              "pip install \"twip-mpc[peers]\"")
    if peers and not importable("tinympc"):
        print("twip bench peers: tinympc is not installed (pip install --no-deps tinympc); "
              "timing without it", file=sys.stderr)
    recording = record_closed_loop(duration)
    rows = []
    with single_thread_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for horizon in horizons:
            rows.append(bench_horizon(recording, horizon, repeats, peers))
    return {"benchmark": "peers", "machine": machine_description(), "ticks": len(recording),
            "repeats": repeats, "rows": rows}


def peers_table(report: dict[str, Any]) -> str:
    """Markdown table of a `bench_peers` report.

    Median and p99, × twip's median, the largest torque difference (a peer's from
    ProxQP's in place; the floor's from twip's step) and ProxQP's unsolved count; a
    qpmpc entry not timed (`PROXQP_CONDITION_LIMIT`) says so with its cond(P).
    """
    lines = ["| N | entry | median [µs] | p99 [µs] | × twip step | max Δτ [N·m] | not solved |",
             "|---|---|---|---|---|---|---|"]
    for row in report["rows"]:
        for name in ENTRIES:
            if name not in row:
                condition = row.get("qpmpc_hessian_condition", 0.0)
                if name.startswith("qpmpc") and condition > PROXQP_CONDITION_LIMIT:
                    lines.append(f"| {row['horizon']} | {ENTRY_TITLES[name]} | not timed: "
                                 f"cond(P) = {condition:.2g} (singular in double "
                                 "precision) | | | | |")
                continue
            entry = row[name]
            difference = entry.get("max_torque_difference")
            lines.append(f"| {row['horizon']} | {ENTRY_TITLES[name]} | "
                         f"{entry['median_us']:.1f} | {entry['p99_us']:.1f} | "
                         f"{row['ratios'][name]:.2f} | "
                         f"{'' if difference is None else f'{difference:.2g}'} | "
                         f"{entry.get('not_solved', '')} |")
    return "\n".join(lines)


def plot_peers(report: dict[str, Any], path: str | Path) -> Path:
    """Plot the median step time against N for every entry (log–log); return the path."""
    from twip.plots_bench import plot_step_scaling

    horizons = [row["horizon"] for row in report["rows"]]
    medians = {ENTRY_TITLES[name]: [row[name]["median_us"] if name in row else np.nan
                                    for row in report["rows"]]
               for name in ENTRIES if any(name in row for row in report["rows"])}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plot_step_scaling(horizons, medians, path,
                      title="Per-tick cost: same robot, limits and states, one process")
    return path


def add_peers_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``twip bench peers`` to the ``twip bench`` parser (a group).

    ``--out`` is the bench parser's own (default here: runs/bench/peers).
    """
    group = parser.add_argument_group("peers benchmark (twip bench peers)")
    group.add_argument("--horizons", metavar="N", type=int, nargs="+", default=list(HORIZONS),
                       help="horizons N (states) to time (default: 6 12 24 48)")
    group.add_argument("--repeats", metavar="N", type=int, default=3,
                       help="timed replays of the recorded states (default 3)")
    group.add_argument("--duration", metavar="SECONDS", type=float, default=None,
                       help="peers: length of the recorded closed loop in [s] (default 10); "
                            "zoo: the simulated time of each robot's run (default 2 s past "
                            "the last push's recovery window: 22 s)")
    group.add_argument("--no-plots", action="store_true", help="write no PNG")


def command_bench_peers(args: argparse.Namespace) -> int:
    """Run ``twip bench peers``: print the table, write JSON, markdown and the plot.

    Raises:
        ParameterError: On a horizon below 2, repeats below 1 or a duration not > 0.
    """
    for horizon in args.horizons:
        if horizon < 2:
            raise ParameterError("--horizons", horizon, "horizons N >= 2 (states)")
    if args.repeats < 1:
        raise ParameterError("--repeats", args.repeats, "at least 1 replay")
    duration = 10.0 if args.duration is None else args.duration
    if not duration > 0.0:
        raise ParameterError("--duration", duration, "a duration > 0 s")
    out = Path(args.out) if getattr(args, "out", None) is not None else Path("runs/bench/peers")
    report = bench_peers(tuple(args.horizons), repeats=args.repeats, duration=duration)
    write_report(report, out, "peers", peers_table)
    print(peers_table(report))
    if not getattr(args, "no_plots", False):
        print(f"plot: {plot_peers(report, out / 'peers.png')}")
    return 0
