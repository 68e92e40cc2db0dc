"""Tests of twip.mpc: the DMD-MPC QP (24) in its condensed and sparse forms, and the controller."""

from __future__ import annotations

import importlib
import math
import re
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import twip.solvers as solvers
from twip import (
    ConfigError,
    ParameterError,
    Push,
    RobotParams,
    ShapeError,
    SolverError,
    TwipError,
    TWIPPlant,
    make_state,
)
from twip.mpc import DMDMPC, CondensedQP, MPCConfig, SparseQP
from twip.references import Body, CommandReference, command_reference_horizon

PARAMS = RobotParams()
CONFIG = MPCConfig()
HORIZON: int = CONFIG.horizon  # N = 6
DT: float = CONFIG.sampling_period  # Δt = 0.1 s
L: float = PARAMS.axle_to_com

#: The switches of the formulation that the agreement and constraint tests vary.
SWITCHES: dict[str, dict] = {
    "default": {},
    "uncoupled": {"couple_body_wheels": False},
    "position": {"kinematics_form": "position"},
    "jacobian": {"linearization": "jacobian"},
    "no-limits": {"friction_cone": False, "motor_speed_limit": False},
}
#: Number of seeded random states of the agreement test.
AGREEMENT_CASES: int = 100
#: The paper's agreement requirement between formulations, in [N·m].
TORQUE_AGREEMENT: float = 1e-6
#: OSQP is ADMM stopped at residuals ε_abs + ε_rel·‖·‖∞ with ε = 1e-7. The cost's linear
#: term reaches ‖q‖∞ ≈ 1e4 (pitch weight 1e4 times pitch references of tenths of a
#: radian), so the dual residual may be ~1e-3 when polishing fails. The torques respond
#: to a gradient error through the torque rows of the condensed H⁻¹, whose ∞-norms are
#: ≈ 0.8 with (22i–j) and ≈ 17 without (the body's horizontal force is then a free
#: input that trades off against the torques): ≈ 2e-2 N·m. We allow 5e-2 N·m
#: (0.4 % of τ_max), a factor ~2 for the active constraints.
OSQP_TORQUE_AGREEMENT: float = 5e-2
#: Feasibility tolerance of a plan, per solver, relative to max(1, |bound|): active-set
#: solvers end on an exact KKT solve; the interior-point ones at 1e-10 relative
#: residuals; OSQP, when polishing fails, at ε_abs + ε_rel·‖Az‖∞ ≈ 1e-7 + 1e-7·1e2 (the
#: normal forces are ~1e2 N) on its Ruiz-scaled problem, a few times that unscaled.
FEASIBILITY: dict[str, float] = {
    "daqp": 1e-9,
    "quadprog": 1e-9,
    "clarabel": 1e-8,
    "piqp": 1e-8,
    "osqp": 1e-4,
}


# --- helpers: the paper's equations, written out independently of twip.mpc ----------------


def config_for(solver: str, **changes) -> MPCConfig:
    """Return the default settings with ``solver`` and ``changes``."""
    return CONFIG.replace(solver=solver, **changes)


def rest_reference(forward_velocity: float = 0.0, yaw_rate: float = 0.0) -> np.ndarray:
    """Return the (N, 8) reference for constant commands from s_b = 0, ψ = 0."""
    return command_reference_horizon(forward_velocity, yaw_rate, HORIZON, DT, com_height=L)


def random_cases(seed: int, count: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Return seeded random (q, dq, x_ref): tilted, moving, turning, with random commands.

    The position reference starts at the measured s_b (4c), as the default relative
    reference generator makes it.
    """
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(count):
        q = np.array([rng.uniform(-0.3, 0.3), *rng.uniform(-5.0, 5.0, 2)])
        dq = np.array([rng.uniform(-1.0, 1.0), *rng.uniform(-10.0, 10.0, 2)])
        velocity, yaw_rate = rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)
        rng.uniform(-1.0, 1.0)  # the former random start position: keeps the draws
        s_b = PARAMS.wheel_radius / 2 * (q[1] + q[2]) + L * math.sin(q[0])
        x_ref = command_reference_horizon(
            velocity, yaw_rate, HORIZON, DT, position=s_b, yaw=rng.uniform(-1.0, 1.0),
            com_height=L,
        )
        cases.append((q, dq, x_ref))
    return cases


#: States where limits are active at the optimum (each is asserted active below):
#: name -> (q, dq, forward-velocity command, which limits are active).
LIMIT_CASES: dict[str, tuple[list[float], list[float], float, tuple[str, ...]]] = {
    "falling-forward": ([0.25, 0.0, 0.0], [1.5, 0.0, 0.0], 0.0, ("torque",)),
    "falling-back-fast": ([-0.3, 0.0, 0.0], [-1.0, -10.0, -10.0], 0.0, ("torque",)),
    "fast-3-m/s": ([0.0, 0.0, 0.0], [0.0, 30.0, 30.0], 0.0, ("motor",)),
    "pushed-2-m/s": ([0.1, 0.0, 0.0], [2.0, 20.0, 20.0], 0.0, ("motor",)),
    "pitch-rate-3-rad/s": ([0.0, 0.0, 0.0], [3.0, 0.0, 0.0], 0.0, ("friction", "motor")),
    "spinning": ([0.0, 0.0, 0.0], [0.0, 33.0, -33.0], 0.0, ("friction",)),
    "commanded-2-m/s": ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 2.0, ("friction",)),
    "leaning-turning-pitching-back": ([0.36, 0.0, 0.0], [-2.8, 13.8, -19.5], 0.0,
                                      ("friction", "torque", "motor")),
}

#: An infeasible state: 12 m/s forward, motor speed 120 rad/s > ω_max = 35 rad/s. The
#: friction cone bounds the deceleration, so the motor speed cannot fall below ω_max
#: within one step (infeasible from 60.1 rad/s on at Δt = 0.1 s, 85.3 rad/s at 0.2 s).
INFEASIBLE_Q = np.zeros(3)
INFEASIBLE_DQ = np.array([0.0, 120.0, 120.0])


def olqp_gains(phi_c: float, radius: float = 0.2, samples: int = 41) -> tuple[float, float]:
    """Return (a*, b*) of (22g), (22i): least-squares slopes of L cos, L sin pinned at φ_c."""
    delta = np.linspace(-radius, radius, samples)

    def slope(f) -> float:
        return float(np.sum((f(phi_c + delta) - f(phi_c)) * delta) / np.sum(delta**2))

    return slope(lambda x: L * np.cos(x)), slope(lambda x: L * np.sin(x))


def linear_gains(linearization: str, phi_c: float) -> tuple[float, float]:
    """Return (a*, b*) of the configured linearization at φ_c."""
    if linearization == "jacobian":
        return -L * math.sin(phi_c), L * math.cos(phi_c)
    return olqp_gains(phi_c)


def measured_stacked_state(p: RobotParams, q, dq) -> np.ndarray:
    """Return the stacked [x_b of (3), x_r, x_l of (11)] by (4a–c), (12) and their rates."""
    phi, th_r, th_l = q
    dphi, dth_r, dth_l = dq
    R, W = p.wheel_radius, p.wheel_distance
    s, c = math.sin(phi), math.cos(phi)
    body = [R / 2 * (th_r + th_l) + L * s, L * c, R / W * (th_r - th_l), phi,
            R / 2 * (dth_r + dth_l) + L * c * dphi, -L * s * dphi, R / W * (dth_r - dth_l), dphi]
    right = [R * th_r, 0.0, th_r, R * dth_r, 0.0, dth_r]
    left = [R * th_l, 0.0, th_l, R * dth_l, 0.0, dth_l]
    return np.array(body + right + left)


def accelerations(p: RobotParams, phi_c: float, u: np.ndarray) -> np.ndarray:
    """Return the accelerations of [s_b, z_b, ψ, φ], [s_r, z_r, θ_r], [s_l, z_l, θ_l] by (6), (14).

    ``u`` is [h_r, h_l, v_r, v_l, τ_r, τ_l, f_r, f_l, n_r, n_l].
    """
    h_r, h_l, v_r, v_l, tau_r, tau_l, f_r, f_l, n_r, n_l = u
    m_b, m_w, g, R, W = p.body_mass, p.wheel_mass, p.gravity, p.wheel_radius, p.wheel_distance
    H, V, T = h_r + h_l, v_r + v_l, tau_r + tau_l
    i_psi = p.body_inertia_xx * math.sin(phi_c) ** 2 + p.body_inertia_zz * math.cos(phi_c) ** 2
    body = [H / m_b, V / m_b - g, W / 2 * (h_r - h_l) / i_psi,
            (V * L * math.sin(phi_c) - H * L * math.cos(phi_c) + T) / p.body_inertia_yy]
    wheels = []
    for h, v, tau, f, n in ((h_r, v_r, tau_r, f_r, n_r), (h_l, v_l, tau_l, f_l, n_l)):
        wheels += [(f - h) / m_w, (n - v) / m_w - g, (-f * R - tau) / p.wheel_inertia]
    return np.array(body + wheels)


#: Positions and rates of the 10 coordinates in the stacked state.
POSITIONS = np.array([0, 1, 2, 3, 8, 9, 10, 14, 15, 16])
RATES = np.array([4, 5, 6, 7, 11, 12, 13, 17, 18, 19])


def zoh_step(p: RobotParams, phi_c: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Return x[k+1] of (9), (16): the exact ZOH of a double integrator under constant a."""
    a = accelerations(p, phi_c, u)
    out = x.copy()
    out[POSITIONS] += DT * x[RATES] + 0.5 * DT**2 * a
    out[RATES] += DT * a
    return out


def kinematic_residuals(p: RobotParams, x: np.ndarray, phi_c: float, gains, form: str,
                        coupled: bool) -> np.ndarray:
    """Return the residuals of (22) at the stacked state x, position or velocity form."""
    R, W = p.wheel_radius, p.wheel_distance
    a_star, b_star = gains
    s_b, z_b, psi, phi = x[0:4]
    s_r, z_r, th_r = x[8:11]
    s_l, z_l, th_l = x[14:17]
    ds_b, dz_b, dpsi, dphi = x[4:8]
    ds_r, dz_r, dth_r = x[11:14]
    ds_l, dz_l, dth_l = x[17:20]
    if form == "position":
        residuals = [
            z_r, z_l,  # (22a)
            s_r - R * th_r, s_l - R * th_l,  # (22c)
            psi - R / W * (th_r - th_l),  # (22e)
            z_b - (L * math.cos(phi_c) + a_star * (phi - phi_c)),  # (22g)
            s_b - (R / 2 * (th_r + th_l) + L * math.sin(phi_c) + b_star * (phi - phi_c)),  # (22i)
        ]
    else:
        residuals = [
            dz_r, dz_l,  # (22b)
            ds_r - R * dth_r, ds_l - R * dth_l,  # (22d)
            dpsi - R / W * (dth_r - dth_l),  # (22f)
            dz_b - a_star * dphi,  # (22h)
            ds_b - (R / 2 * (dth_r + dth_l) + b_star * dphi),  # (22j)
        ]
    return np.array(residuals if coupled else residuals[:-1])


def plan_residuals(ctrl: DMDMPC, q, dq) -> dict[str, float]:
    """Return the largest violation of each constraint of (24) by the last plan, scaled.

    Each violation is divided by max(1, |bound|) of its constraint. Keys: initial (20),
    dynamics (21), kinematics (22) for k = 2..N, friction (23b), torque (23c), motor (23d)
    for k = 2..N.
    """
    p, cfg = ctrl.params, ctrl.config
    states, inputs = ctrl.last.states, ctrl.last.inputs
    assert states.shape == (HORIZON, 20) and inputs.shape == (HORIZON - 1, 10)
    phi_c = float(q[0])
    x1 = measured_stacked_state(p, q, dq)
    gains = linear_gains(cfg.linearization, phi_c)
    out = {"initial": np.max(np.abs(states[0] - x1) / np.maximum(1.0, np.abs(x1)))}
    out["dynamics"] = max(
        np.max(np.abs(states[k + 1] - zoh_step(p, phi_c, states[k], inputs[k]))
               / np.maximum(1.0, np.abs(states[k + 1])))
        for k in range(HORIZON - 1)
    )
    out["kinematics"] = max(
        np.max(np.abs(kinematic_residuals(p, states[k], phi_c, gains, cfg.kinematics_form,
                                          cfg.couple_body_wheels)))
        for k in range(1, HORIZON)
    )
    f, n = inputs[:, 6:8], inputs[:, 8:10]
    mu = p.friction_coefficient
    out["friction"] = (np.max((np.abs(f) - mu * n) / np.maximum(1.0, mu * n))
                       if cfg.friction_cone else -np.inf)
    out["torque"] = np.max(np.abs(inputs[:, 4:6]) - p.max_torque) / p.max_torque
    motor = states[1:, [13, 19]] - states[1:, [7]]  # θ̇_j − φ̇ for k = 2..N
    out["motor"] = ((np.max(np.abs(motor)) - p.max_motor_speed) / p.max_motor_speed
                    if cfg.motor_speed_limit else -np.inf)
    return out


def sparse_cost(qp: SparseQP, z: np.ndarray) -> float:
    """Return ½zᵀPz + qᵀz of the sparse QP."""
    return float(0.5 * z @ (qp.P @ z) + qp.q @ z)


def stacked_plan(ctrl: DMDMPC) -> np.ndarray:
    """Return the last plan as the sparse QP's variable z = [X_1..X_N, U_1..U_{N-1}]."""
    return np.concatenate([ctrl.last.states.ravel(), ctrl.last.inputs.ravel()])


def quiet_step(ctrl: DMDMPC, q, dq, x_ref) -> np.ndarray:
    """Step the controller with the fallback warning silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return ctrl.step(q, dq, x_ref)


# --- (a) the formulations agree ------------------------------------------------------------

_CLARABEL_GAP = ("LIMITATION: ClarabelSolver's tol = 1e-10 on the gap of an objective of "
                 "~1e4 leaves torques off by up to 3e-6 N·m here (3e-5 at other seeds) "
                 "where the torque is weakly determined (active friction cones, small load-split "
                 "weight)")
_OSQP_POSITION = ("LIMITATION: OsqpSolver's defaults (eps 1e-7, max_iter 20000) do not "
                  "converge on the position form: 'maximum iterations reached' at most "
                  "random states")
#: (switch, solver) pairs that miss their agreement tolerance at the seeded cases, with the
#: diagnosis (in every case the condensed optimum is feasible for the sparse QP and no
#: worse: see test_condensed_optimum_solves_the_sparse_qp).
KNOWN_DISAGREEMENTS: dict[tuple[str, str], str] = {
    ("uncoupled", "clarabel"): _CLARABEL_GAP,
    ("jacobian", "clarabel"): _CLARABEL_GAP,
    ("position", "osqp"): _OSQP_POSITION,
}


def agreement_params():
    """Yield (switch, solver) parameters, the known disagreements marked xfail(strict)."""
    for switch in SWITCHES:
        for solver in ("quadprog", "clarabel", "piqp", "osqp"):
            reason = KNOWN_DISAGREEMENTS.get((switch, solver))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(switch, solver, marks=marks, id=f"{switch}-{solver}")


def max_torque_difference(switch: str, solver: str) -> float:
    """Return the largest torque difference to condensed DAQP over the seeded random cases."""
    reference = DMDMPC(PARAMS, config_for("daqp", **SWITCHES[switch]))
    other = DMDMPC(PARAMS, config_for(solver, **SWITCHES[switch]))
    worst = 0.0
    for q, dq, x_ref in random_cases(11, AGREEMENT_CASES):
        tau_reference = reference.step(q, dq, x_ref)
        assert reference.last.success, reference.last.status
        tau = quiet_step(other, q, dq, x_ref)
        assert other.last.success, f"{solver}: {other.last.status}"
        worst = max(worst, float(np.max(np.abs(tau - tau_reference))))
    return worst


@pytest.mark.parametrize(("switch", "solver"), list(agreement_params()))
def test_formulations_give_the_same_torques(switch: str, solver: str) -> None:
    """Condensed (DAQP) and the other solvers give the same torques at 100 random states."""
    tolerance = OSQP_TORQUE_AGREEMENT if solver == "osqp" else TORQUE_AGREEMENT
    assert max_torque_difference(switch, solver) <= tolerance


@pytest.mark.parametrize("switch", SWITCHES)
def test_condensed_optimum_solves_the_sparse_qp(switch: str) -> None:
    """The condensed optimum is feasible for the sparse QP (24) and no worse than its optimum.

    And the sparse optimum lies on the condensed parametrization u = ū + Nξ: the two forms
    are the same QP, whatever the sparse solver's accuracy.
    """
    condensed = DMDMPC(PARAMS, config_for("daqp", **SWITCHES[switch]))
    sparse = DMDMPC(PARAMS, config_for("clarabel", **SWITCHES[switch]))
    assert isinstance(condensed.qp, CondensedQP) and isinstance(sparse.qp, SparseQP)
    nf = condensed.qp.free_count
    for q, dq, x_ref in random_cases(12, 20):
        condensed.step(q, dq, x_ref)
        sparse.step(q, dq, x_ref)
        assert condensed.last.success and sparse.last.success
        qp = sparse.qp
        z_condensed, z_sparse = stacked_plan(condensed), stacked_plan(sparse)
        Az = qp.A @ z_condensed
        scale = np.maximum(1.0, np.abs(np.where(np.isfinite(qp.u), qp.u, 0.0)))
        assert np.all(Az <= qp.u + 1e-9 * scale)
        assert np.all(Az >= qp.l - 1e-9 * scale)
        J_condensed, J_sparse = sparse_cost(qp, z_condensed), sparse_cost(qp, z_sparse)
        # the interior-point solution may violate its constraints by ~1e-11 (measured), which
        # the multipliers turn into cost: allow 1e-10 of |J| (J ~ 1e3..1e4)
        assert J_condensed <= J_sparse + 1e-10 * abs(J_sparse)
        # the sparse optimum's free inputs ξ = (τ_r, τ_l, v_r − v_l[, h_r + h_l]) rebuild it
        u = sparse.last.inputs
        free = [u[:, 4], u[:, 5], u[:, 2] - u[:, 3]]
        if nf == 4:
            free.append(u[:, 0] + u[:, 1])
        xi = np.column_stack(free).ravel()
        np.testing.assert_allclose(condensed.qp.inputs(xi), u, rtol=0, atol=1e-6)


# --- (b) the constraints hold at the solution ------------------------------------------------


CONSTRAINT_SWITCHES = ("default", "uncoupled", "position", "jacobian")
_OSQP_LIMITS = ("LIMITATION: OsqpSolver's defaults (eps 1e-7, max_iter 20000) reach 'maximum "
                "iterations' at the spinning state (friction cone active), velocity form")


@pytest.mark.parametrize(
    ("solver", "switch"),
    # OSQP on the position form hardly converges (test_osqp_converges_on_the_position_form)
    [(solver, switch) for solver in solvers.SOLVERS for switch in CONSTRAINT_SWITCHES
     if (solver, switch) != ("osqp", "position")],
)
def test_plan_satisfies_every_constraint(solver: str, switch: str) -> None:
    """The plan meets (20), (21), (22) in its form, (23b–d), also where limits are active.

    OSQP's non-convergence is the subject of test_osqp_converges_at_every_limit_case: the
    plans it does find are checked here.
    """
    ctrl = DMDMPC(PARAMS, config_for(solver, **SWITCHES[switch]))
    tolerance = FEASIBILITY[solver]
    cases = [(np.array(q), np.array(dq), rest_reference(v)) for q, dq, v, _ in
             LIMIT_CASES.values()]
    cases += random_cases(13, 10)
    checked, active = 0, set()
    for q, dq, x_ref in cases:
        quiet_step(ctrl, q, dq, x_ref)
        if solver == "osqp" and not ctrl.last.success:
            continue
        assert ctrl.last.success, f"{solver}: {ctrl.last.status} at q={q}, dq={dq}"
        checked += 1
        residuals = plan_residuals(ctrl, q, dq)
        for name, value in residuals.items():
            assert value <= tolerance, f"{name} violated by {value:.2e} at q={q}, dq={dq}"
        active |= {name for name in ("friction", "torque", "motor") if residuals[name] > -1e-6}
    assert checked >= 1
    if solver != "osqp":
        # the limit cases make every limit active somewhere: the bounds are exercised
        assert active == {"friction", "torque", "motor"}


def test_limit_cases_make_their_limits_active() -> None:
    """In the paper's form each limit case's plan reaches the limits it is listed with."""
    ctrl = DMDMPC(PARAMS, config_for("daqp"))
    for name, (q, dq, v, limits) in LIMIT_CASES.items():
        ctrl.step(np.array(q), np.array(dq), rest_reference(v))
        residuals = plan_residuals(ctrl, q, dq)
        for limit in limits:
            assert residuals[limit] > -1e-6, f"{limit} not active in {name}"


@pytest.mark.xfail(strict=True, reason=_OSQP_LIMITS)
def test_osqp_converges_at_every_limit_case() -> None:
    """OSQP with the registry's settings solves every limit case (velocity form)."""
    for name, (q, dq, v, _) in LIMIT_CASES.items():
        ctrl = DMDMPC(PARAMS, config_for("osqp"))
        quiet_step(ctrl, np.array(q), np.array(dq), rest_reference(v))
        assert ctrl.last.success, f"{name}: {ctrl.last.status}"


@pytest.mark.xfail(strict=True, reason=_OSQP_POSITION)
def test_osqp_converges_on_the_position_form() -> None:
    """OSQP solves the position form at rest and at a feasible fast state (DAQP solves both)."""
    for q, dq in ((np.zeros(3), np.zeros(3)), (np.zeros(3), np.array([0.0, 30.0, 30.0]))):
        reference = DMDMPC(PARAMS, config_for("daqp", kinematics_form="position"))
        reference.step(q, dq, rest_reference())
        assert reference.last.success
        ctrl = DMDMPC(PARAMS, config_for("osqp", kinematics_form="position"))
        quiet_step(ctrl, q, dq, rest_reference())
        assert ctrl.last.success, ctrl.last.status  # 'primal infeasible' at 3 m/s


def test_limit_cases_leave_limits_inactive_without_the_constraints() -> None:
    """Without (23b) and (23d) the limit cases' plans break the friction and speed limits."""
    ctrl = DMDMPC(PARAMS, config_for("daqp", friction_cone=False, motor_speed_limit=False))
    broken = set()
    for q, dq, v, _ in LIMIT_CASES.values():
        ctrl.step(q, dq, rest_reference(v))
        states, inputs = ctrl.last.states, ctrl.last.inputs
        if np.any(np.abs(inputs[:, 6:8]) > PARAMS.friction_coefficient * inputs[:, 8:10] + 1e-3):
            broken.add("friction")
        if np.any(np.abs(states[1:, [13, 19]] - states[1:, [7]]) > PARAMS.max_motor_speed + 1e-3):
            broken.add("motor")
    assert broken == {"friction", "motor"}


@pytest.mark.parametrize("solver", list(solvers.SOLVERS))
def test_a_ticks_record_is_not_changed_by_later_ticks(solver: str) -> None:
    """The MPCStep of a tick keeps its plan, torque and pitch reference after later ticks."""
    ctrl = DMDMPC(PARAMS, config_for(solver))
    first, second = random_cases(14, 2)
    ctrl.step(*first)
    record = ctrl.last
    kept = {name: np.copy(getattr(record, name))
            for name in ("states", "inputs", "torque", "pitch_reference")}
    ctrl.step(*second)
    assert ctrl.last is not record
    for name, value in kept.items():
        np.testing.assert_array_equal(getattr(record, name), value, err_msg=name)


# --- (c) an equilibrium stays put -------------------------------------------------------------


def equilibrium_params():
    """Yield (solver, switch); OSQP does not converge on the position form."""
    for solver in solvers.SOLVERS:
        for switch in SWITCHES:
            marks = []
            if (solver, switch) == ("osqp", "position"):
                marks = [pytest.mark.xfail(strict=True, reason=_OSQP_POSITION)]
            yield pytest.param(solver, switch, marks=marks, id=f"{solver}-{switch}")


@pytest.mark.parametrize(("solver", "switch"), list(equilibrium_params()))
def test_upright_at_rest_stays_at_rest(solver: str, switch: str) -> None:
    """Upright at rest with a zero command: τ ≈ 0, the plan stays at rest on static loads."""
    ctrl = DMDMPC(PARAMS, config_for(solver, **SWITCHES[switch]))
    tau = quiet_step(ctrl, np.zeros(3), np.zeros(3), rest_reference())
    assert ctrl.last.success, ctrl.last.status
    atol = 1e-6 if solver == "osqp" else 1e-9
    np.testing.assert_allclose(tau, 0.0, atol=atol)
    states, inputs = ctrl.last.states, ctrl.last.inputs
    np.testing.assert_allclose(states, np.tile(states[0], (HORIZON, 1)), rtol=0, atol=atol)
    np.testing.assert_allclose(states[0, Body.Z], L, rtol=0, atol=atol)
    m_b, m_w, g = PARAMS.body_mass, PARAMS.wheel_mass, PARAMS.gravity
    static = np.array([0, 0, m_b * g / 2, m_b * g / 2, 0, 0, 0, 0,
                       m_b * g / 2 + m_w * g, m_b * g / 2 + m_w * g])
    np.testing.assert_allclose(inputs, np.tile(static, (HORIZON - 1, 1)), rtol=0, atol=1e3 * atol)
    np.testing.assert_allclose(ctrl.last.pitch_reference, 0.0, atol=1e-15)


def test_rest_anywhere_stays_put_with_relative_positions() -> None:
    """At rest upright at any wheel angles and yaw, with a zero relative command, τ = 0."""
    ctrl = DMDMPC(PARAMS)
    generator = CommandReference(com_height=L, wheel_radius=PARAMS.wheel_radius)
    for theta_r, theta_l in ((3.0, 3.0), (-7.0, 2.0)):
        state = make_state(0.0, theta=(theta_r, theta_l))
        ref = generator.body_reference(DT * np.arange(HORIZON), state)
        tau = ctrl.step([0.0, theta_r, theta_l], np.zeros(3), ref)
        assert ctrl.last.success
        # ψ measured = R/W (θ_r − θ_l) differs from the reference ψ = 0 when turned: only
        # a yaw torque difference may appear, the common torque stays 0
        assert abs(tau[0] + tau[1]) < 1e-9
        if theta_r == theta_l:
            np.testing.assert_allclose(tau, 0.0, atol=1e-9)


# --- (d) updating the QP equals rebuilding it --------------------------------------------------


def run_history(ctrl: DMDMPC, seed: int) -> None:
    """Step ``ctrl`` at 30 random states and one infeasible one."""
    for q, dq, x_ref in random_cases(seed, 30):
        quiet_step(ctrl, q, dq, x_ref)
    quiet_step(ctrl, INFEASIBLE_Q, INFEASIBLE_DQ, rest_reference())


def assert_same(a: np.ndarray, b: np.ndarray, name: str) -> None:
    """Assert equal arrays: same shape, the same infinities, values to 1e-12 relative."""
    assert a.shape == b.shape, name
    np.testing.assert_array_equal(np.isinf(a), np.isinf(b), err_msg=name)
    finite = np.isfinite(a)
    scale = max(1.0, float(np.max(np.abs(a[finite]), initial=0.0)))
    np.testing.assert_allclose(a[finite], b[finite], rtol=1e-12, atol=1e-12 * scale,
                               err_msg=name)


@pytest.mark.parametrize(
    ("solver", "switch"),
    # the sparse QP does not depend on the solver: OSQP's slow position form is left out
    [(solver, switch) for solver in ("daqp", "clarabel", "osqp")
     for switch in ("default", "uncoupled", "position", "no-limits")
     if (solver, switch) != ("osqp", "position")],
)
def test_updated_qp_equals_a_freshly_built_one(solver: str, switch: str) -> None:
    """After many ticks elsewhere, the QP at a state equals a new controller's QP there."""
    cfg = config_for(solver, **SWITCHES[switch])
    used = DMDMPC(PARAMS, cfg)
    run_history(used, seed=21)
    q, dq, x_ref = random_cases(22, 1)[0]
    tau_used = quiet_step(used, q, dq, x_ref)
    fresh = DMDMPC(PARAMS, cfg)
    tau_fresh = quiet_step(fresh, q, dq, x_ref)
    if isinstance(used.qp, CondensedQP):
        for name in ("H", "g", "C", "cl", "cu", "lb", "ub", "lower", "upper", "N", "u_bar"):
            assert_same(getattr(used.qp, name), getattr(fresh.qp, name), name)
    else:
        for name in ("q", "l", "u"):
            assert_same(getattr(used.qp, name), getattr(fresh.qp, name), name)
        for name in ("P", "A"):
            a, b = getattr(used.qp, name), getattr(fresh.qp, name)
            np.testing.assert_array_equal(a.indptr, b.indptr, err_msg=name)
            np.testing.assert_array_equal(a.indices, b.indices, err_msg=name)
            assert_same(a.data, b.data, name)
    if solver != "osqp":  # OSQP is warm-started from its history (and may not converge)
        assert used.last.success and fresh.last.success
        np.testing.assert_allclose(tau_used, tau_fresh, rtol=0, atol=1e-9)


def test_sparse_pattern_is_fixed_across_ticks() -> None:
    """The sparse constraint matrix keeps its sparsity pattern at every φ_c (upright too)."""
    ctrl = DMDMPC(PARAMS, config_for("clarabel"))
    indptr, indices = ctrl.qp.A.indptr.copy(), ctrl.qp.A.indices.copy()
    for q, dq, x_ref in [*random_cases(23, 5), (np.zeros(3), np.zeros(3), rest_reference())]:
        ctrl.step(q, dq, x_ref)
        np.testing.assert_array_equal(ctrl.qp.A.indptr, indptr)
        np.testing.assert_array_equal(ctrl.qp.A.indices, indices)


# --- (e) the fallback policy ---------------------------------------------------------------------


def test_infeasible_state_is_infeasible_by_linear_programming() -> None:
    """The infeasible state has no feasible point (scipy's HiGHS), but without (23d) it has."""
    for motor_speed_limit, feasible in ((True, False), (False, True)):
        ctrl = DMDMPC(PARAMS, config_for("clarabel", motor_speed_limit=motor_speed_limit))
        quiet_step(ctrl, INFEASIBLE_Q, INFEASIBLE_DQ, rest_reference())
        qp = ctrl.qp
        A = sp.csr_matrix(qp.A)
        eq = qp.equality
        upper_rows = ~eq & np.isfinite(qp.u)
        lower_rows = ~eq & np.isfinite(qp.l)
        result = linprog(
            np.zeros(qp.size),
            A_ub=sp.vstack([A[upper_rows], -A[lower_rows]]),
            b_ub=np.concatenate([qp.u[upper_rows], -qp.l[lower_rows]]),
            A_eq=A[eq], b_eq=qp.u[eq], bounds=(None, None), method="highs",
        )
        assert result.status == (0 if feasible else 2), result.message
        assert ctrl.last.success is feasible


@pytest.mark.parametrize("solver", list(solvers.SOLVERS))
def test_infeasible_qp_falls_back_with_a_warning(solver: str) -> None:
    """An infeasible QP gives finite torques within limits, fallback, a count and a warning."""
    ctrl = DMDMPC(PARAMS, config_for(solver, fallback="shifted-plan"))
    for count in (1, 2):
        with pytest.warns(RuntimeWarning, match=r"QP failed .*fallback"):
            tau = ctrl.step(INFEASIBLE_Q, INFEASIBLE_DQ, rest_reference())
        assert ctrl.failure_count == count
        assert ctrl.last.fallback is True and ctrl.last.success is False
        assert ctrl.last.status and "solved" not in ctrl.last.status
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= PARAMS.max_torque)
        np.testing.assert_array_equal(tau, 0.0)  # no previous plan: zero torque
        np.testing.assert_array_equal(ctrl.last.torque, tau)
        assert np.all(np.isnan(ctrl.last.inputs)) and np.all(np.isnan(ctrl.last.states))
    assert ctrl.step_count == 2
    # a feasible tick afterwards is solved again
    ctrl.step([0.05, 0.0, 0.0], [0.1, 1.0, 1.0], rest_reference())
    assert ctrl.last.success and not ctrl.last.fallback
    assert ctrl.failure_count == 2


def fallback_params():
    """Yield (sampling period, control period); 0.07/0.01 hits a float off-by-one."""
    yield pytest.param(0.1, 0.01, id="0.1/0.01")
    yield pytest.param(0.2, 0.05, id="0.2/0.05")
    yield pytest.param(0.07, 0.01, id="0.07/0.01")


@pytest.mark.parametrize(("sampling_period", "control_period"), list(fallback_params()))
@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
def test_fallback_replays_the_previous_plan_shifted(solver: str, sampling_period: float,
                                                   control_period: float) -> None:
    """After a good solve, failed tick j applies the plan's step ⌊jT/Δt⌋ torque, then the last."""
    cfg = config_for(solver, sampling_period=sampling_period, control_period=control_period,
                     fallback="shifted-plan")
    ctrl = DMDMPC(PARAMS, cfg)
    x_ref = command_reference_horizon(0.5, 0.2, HORIZON, sampling_period, com_height=L)
    ctrl.step([0.1, 0.0, 0.0], [0.5, 2.0, 1.0], x_ref)
    assert ctrl.last.success
    plan = ctrl.last.inputs[:, 4:6].copy()
    assert np.min(np.abs(np.diff(plan, axis=0))) > 1e-6  # the steps are distinguishable
    ticks_per_step = round(sampling_period / control_period)
    for j in range(1, ticks_per_step * (HORIZON + 1) + 1):
        tau = quiet_step(ctrl, INFEASIBLE_Q, INFEASIBLE_DQ, x_ref)
        assert ctrl.last.fallback
        expected = np.clip(plan[min(j // ticks_per_step, HORIZON - 2)], -PARAMS.max_torque,
                           PARAMS.max_torque)
        np.testing.assert_array_equal(tau, expected, err_msg=f"failed tick {j}")


@pytest.mark.parametrize("solver", list(solvers.SOLVERS))
def test_strict_mode_raises_solver_error(solver: str) -> None:
    """With strict=True an infeasible QP raises SolverError naming the status and solver."""
    ctrl = DMDMPC(PARAMS, config_for(solver, strict=True))
    with pytest.raises(SolverError, match=rf"QP failed with status .*\({solver}, "):
        ctrl.step(INFEASIBLE_Q, INFEASIBLE_DQ, rest_reference())
    assert ctrl.failure_count == 1
    assert isinstance(SolverError("x"), TwipError)


# --- (f) bad inputs -


BAD_STEP_INPUTS = [
    ("q-short", dict(q=[0.0, 0.0]), r"q = \[phi, theta_r, theta_l\] of shape \(2,\)"),
    ("q-column", dict(q=[[0.0], [0.0], [0.0]]), r"q = .* of shape \(3, 1\)"),
    ("dq-long", dict(dq=[0.0] * 4), r"dq = .* of shape \(4,\) does not match expected shape"),
    ("q-nan", dict(q=[math.nan, 0.0, 0.0]), r"^q\b.*holds NaN or inf"),
    ("dq-inf", dict(dq=[0.0, math.inf, 0.0]), r"^dq\b.*holds NaN or inf"),
    ("x_ref-rows", dict(x_ref=np.zeros((HORIZON - 1, 8))), r"body reference of shape \(5, 8\)"),
    ("x_ref-columns", dict(x_ref=np.zeros((HORIZON, 7))), r"body reference of shape \(6, 7\)"),
    ("x_ref-nan", dict(x_ref=np.full((HORIZON, 8), math.nan)),
     r"^(x_ref|body reference) holds NaN or inf"),
    ("x_ref-list-inf", dict(x_ref=[[math.inf] * 8] * HORIZON),
     r"^(x_ref|body reference) holds NaN or inf"),
    ("yaw-nan", dict(yaw=math.nan), r"^yaw\b.*(NaN or inf|not finite)"),
]


@pytest.mark.parametrize(("changes", "message"), [pytest.param(c, m, id=i)
                                                  for i, c, m in BAD_STEP_INPUTS])
@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
def test_bad_step_input_raises_shape_error(solver: str, changes: dict, message: str) -> None:
    """A wrong shape, or in strict mode a NaN/inf in q, dq, x_ref or yaw, raises ShapeError."""
    ctrl = DMDMPC(PARAMS, config_for(solver, strict=True))
    arguments = dict(q=np.zeros(3), dq=np.zeros(3), x_ref=rest_reference(), yaw=None)
    arguments.update(changes)
    with pytest.raises(ShapeError, match=message) as info:
        ctrl.step(**arguments)
    assert isinstance(info.value, TwipError) and isinstance(info.value, ValueError)
    assert ctrl.step_count == 0 and ctrl.failure_count == 0


BAD_CONFIG_FIELDS = [
    ("horizon", 1), ("horizon", 2.5), ("horizon", True),
    ("sampling_period", 0.0), ("sampling_period", -0.1), ("sampling_period", math.nan),
    ("sampling_period", 0.005),  # shorter than the control period
    ("control_period", 0.0), ("control_period", math.inf), ("control_period", "fast"),
    ("state_weights", (1.0,) * 7), ("state_weights", (1.0,) * 7 + (-1.0,)),
    ("state_weights", (math.nan,) * 8), ("state_weights", "heavy"), ("state_weights", 3.0),
    ("torque_weight", 0.0), ("torque_weight", -1.0),
    ("load_split_weight", 0.0), ("load_split_weight", math.inf),
    ("pitch_gain_p", -0.1), ("pitch_gain_d", -0.1), ("pitch_gain_d", math.nan),
    ("pitch_reference", 1), ("pitch_reference_limit", 0.0), ("pitch_reference_limit", -0.2),
    ("pitch_reference_limit", "grip"),
    ("fallback", "pray"), ("linearization", "taylor"),
    ("linearization_radius", 0.0), ("linearization_samples", 1), ("linearization_samples", 4.0),
    ("couple_body_wheels", "yes"), ("kinematics_form", "both"), ("friction_cone", 1),
    ("motor_speed_limit", None), ("solver", 3), ("formulation", "dense"), ("strict", "no"),
]


@pytest.mark.parametrize(("field", "value"), BAD_CONFIG_FIELDS)
def test_invalid_config_field_raises_parameter_error_naming_it(field: str, value) -> None:
    """Each invalid MPCConfig field raises ParameterError that names the field."""
    with pytest.raises(ParameterError, match=rf"^{field} = ") as info:
        MPCConfig(**{field: value})
    assert info.value.field == field


@settings(max_examples=50, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not (x > 0.0)))
def test_any_non_positive_sampling_period_is_rejected(value: float) -> None:
    """Property: every Δt that is not a finite number > 0 raises ParameterError."""
    with pytest.raises(ParameterError, match=r"^sampling_period = "):
        MPCConfig(sampling_period=value)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(1, 4), min_size=1, max_size=3).filter(lambda s: s != [3]))
def test_any_wrong_shape_of_q_is_rejected(shape: list[int]) -> None:
    """Property: q of any shape other than (3,) raises ShapeError naming the shape."""
    ctrl = DMDMPC(PARAMS)
    with pytest.raises(ShapeError, match=re.escape(f"of shape {tuple(shape)}")):
        ctrl.step(np.zeros(shape), np.zeros(3), rest_reference())


def test_unknown_solver_raises_config_error_naming_the_choices() -> None:
    """An unknown solver name raises ConfigError listing the valid solvers."""
    with pytest.raises(ConfigError, match=r"unknown QP solver 'gurobi'; valid choices: "
                                          r"daqp, quadprog, osqp, piqp, clarabel"):
        DMDMPC(PARAMS, MPCConfig(solver="gurobi"))


@pytest.mark.parametrize(("solver", "formulation"), [("daqp", "sparse"), ("quadprog", "sparse"),
                                                     ("osqp", "condensed"),
                                                     ("clarabel", "condensed")])
def test_formulation_solver_mismatch_raises_config_error(solver: str, formulation: str) -> None:
    """A solver asked for the other formulation raises ConfigError naming both."""
    with pytest.raises(ConfigError, match=rf"solver '{solver}' solves the .* formulation, but "
                                          rf"formulation = '{formulation}'"):
        DMDMPC(PARAMS, MPCConfig(solver=solver, formulation=formulation))


def test_matching_formulation_is_accepted() -> None:
    """Setting formulation to the solver's own form builds that form."""
    assert isinstance(DMDMPC(PARAMS, MPCConfig(solver="piqp", formulation="sparse")).qp, SparseQP)
    assert isinstance(DMDMPC(PARAMS, MPCConfig(formulation="condensed")).qp, CondensedQP)


# --- (g) the pitch reference (19) ----------------------------------------------------------------


def pitch_reference_19(cfg: MPCConfig, q, dq, x_ref: np.ndarray) -> np.ndarray:
    """Return φ^ref[k] of (19) for k = 1..N, with the position reference as given."""
    R = PARAMS.wheel_radius
    s_b = R / 2 * (q[1] + q[2]) + L * math.sin(q[0])  # (4c)
    ds_b = R / 2 * (dq[1] + dq[2]) + L * math.cos(q[0]) * dq[0]
    s_ref = x_ref[:, Body.S].copy()
    elapsed = np.arange(HORIZON) * cfg.sampling_period  # (k − 1)Δt
    return (cfg.pitch_gain_p * (s_ref - s_b - ds_b * elapsed)
            + cfg.pitch_gain_d * (x_ref[:, Body.DS] - ds_b))


@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
def test_pitch_reference_is_eq_19(solver: str) -> None:
    """last.pitch_reference is (19) on the given positions, the φ reference (18) tracks."""
    cfg = config_for(solver, pitch_gain_p=0.4, pitch_gain_d=0.25)
    ctrl = DMDMPC(PARAMS, cfg)
    for q, dq, x_ref in random_cases(31, 8):
        ctrl.step(q, dq, x_ref)
        expected = pitch_reference_19(cfg, q, dq, x_ref)
        np.testing.assert_allclose(ctrl.last.pitch_reference, expected, rtol=1e-13, atol=1e-14)
        assert ctrl.last_pitch_reference == pytest.approx(expected[0], rel=1e-13, abs=1e-14)
        if isinstance(ctrl.qp, SparseQP):
            # q of the sparse cost at the body φ of X_k: −2 Q_φ φ^ref[k]
            phi_columns = 20 * np.arange(HORIZON) + Body.PHI
            np.testing.assert_allclose(ctrl.qp.q[phi_columns],
                                       -2.0 * cfg.state_weights[Body.PHI] * expected,
                                       rtol=1e-13, atol=1e-12)


def test_pitch_reference_limit_clips_eq_19() -> None:
    """pitch_reference_limit clips (19) to ±limit and leaves smaller values alone."""
    limit = 0.05
    cfg = config_for("daqp", pitch_reference_limit=limit)
    ctrl = DMDMPC(PARAMS, cfg)
    clipped_any = unclipped_any = False
    for q, dq, x_ref in random_cases(32, 10):
        ctrl.step(q, dq, x_ref)
        raw = pitch_reference_19(cfg, q, dq, x_ref)
        np.testing.assert_allclose(ctrl.last.pitch_reference, np.clip(raw, -limit, limit),
                                   rtol=1e-13, atol=1e-14)
        clipped_any |= bool(np.any(np.abs(raw) > limit))
        unclipped_any |= bool(np.any(np.abs(raw) < limit))
    assert clipped_any and unclipped_any


def test_friction_pitch_limit_is_atan_mu() -> None:
    """pitch_reference_limit = "friction" clips the pitch reference (19) at atan(μ_s)."""
    ctrl = DMDMPC(PARAMS, config_for("daqp", pitch_reference_limit="friction"))
    x_ref = command_reference_horizon(5.0, 0.0, ctrl.config.horizon, 0.1)
    ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], x_ref)
    assert np.max(np.abs(ctrl.last.pitch_reference)) == pytest.approx(
        math.atan(PARAMS.friction_coefficient), abs=1e-12)


def test_pitch_reference_off_keeps_the_given_pitch_column() -> None:
    """With pitch_reference off the reference's own φ column is tracked unchanged."""
    ctrl = DMDMPC(PARAMS, config_for("daqp", pitch_reference=False))
    x_ref = rest_reference(0.5)
    x_ref[:, Body.PHI] = np.linspace(0.01, 0.06, HORIZON)
    ctrl.step([0.0, 1.0, 1.0], [0.0, 2.0, 2.0], x_ref)
    np.testing.assert_array_equal(ctrl.last.pitch_reference, x_ref[:, Body.PHI])


def test_the_given_position_column_is_used() -> None:
    """The controller uses the x_ref positions it is given: shifting them changes the plan."""
    ctrl = DMDMPC(PARAMS, config_for("daqp"))
    for q, dq, x_ref in random_cases(33, 5):
        ctrl.step(q, dq, x_ref)
        plan = ctrl.last.inputs.copy()
        shifted = x_ref.copy()
        shifted[:, Body.S] += 0.5
        ctrl.step(q, dq, shifted)
        assert np.max(np.abs(ctrl.last.inputs - plan)) > 1e-3


def test_absolute_positions_are_translation_invariant_but_not_shift_invariant() -> None:
    """Moving robot and reference together changes nothing; moving one alone does."""
    ctrl = DMDMPC(PARAMS, config_for("daqp"))
    R = PARAMS.wheel_radius
    for q, dq, x_ref in random_cases(34, 5):
        tau = ctrl.step(q, dq, x_ref)
        shift = 0.8  # [m]: the wheels roll shift/R further, the reference moves along
        moved_q = q + np.array([0.0, shift / R, shift / R])
        moved_ref = x_ref.copy()
        moved_ref[:, Body.S] += shift
        np.testing.assert_allclose(ctrl.step(moved_q, dq, moved_ref), tau, rtol=0, atol=1e-8)
        plan = ctrl.last.inputs.copy()
        ctrl.step(q, dq, moved_ref)
        assert np.max(np.abs(ctrl.last.inputs - plan)) > 1e-3


# --- (h) the closed loop with the full-order plant -


def closed_loop(initial_state: np.ndarray, duration: float, pushes=(),
                solver: str = "daqp") -> dict[str, np.ndarray]:
    """Run DMDMPC on TWIPPlant at 100 Hz; return t, φ, v, τ per tick and QP successes."""
    plant = TWIPPlant(PARAMS)
    ctrl = DMDMPC(PARAMS, config_for(solver))
    reference = CommandReference.for_robot(PARAMS)
    observation = plant.reset(initial_state)
    ticks = round(duration / ctrl.control_period)
    log = {name: np.empty(ticks + 1) for name in ("t", "phi", "v")}
    log["tau"] = np.empty((ticks, 2))
    log["success"] = np.empty(ticks, bool)
    R = PARAMS.wheel_radius
    for k in range(ticks + 1):
        log["t"][k], log["phi"][k] = observation.time, observation.phi
        log["v"][k] = R / 2 * (observation.dq[1] + observation.dq[2])
        if k == ticks:
            break
        tau = ctrl.control(observation, reference)
        log["tau"][k], log["success"][k] = tau, ctrl.last.success
        observation = plant.step(tau, ctrl.control_period, pushes)
    return log


def settling_time(log, start: float, phi_tol: float, v_tol: float) -> float:
    """Return the first time ≥ start after which |φ| < phi_tol and |v| < v_tol to the end."""
    inside = (np.abs(log["phi"]) < phi_tol) & (np.abs(log["v"]) < v_tol)
    outside = np.flatnonzero(~inside & (log["t"] >= start - 1e-9))
    if len(outside) == 0:
        return start
    if outside[-1] == len(inside) - 1:
        return math.inf
    return float(log["t"][outside[-1] + 1])


def test_released_tilted_settles_within_one_second() -> None:
    """Released from φ = 0.1 rad, |φ| < 0.02 rad and |v| < 0.1 m/s within 1 s, |τ| ≤ 12 N·m."""
    log = closed_loop(make_state(0.1), 1.5)
    assert settling_time(log, 0.0, 0.02, 0.1) <= 1.0
    assert np.all(log["success"])
    assert np.max(np.abs(log["tau"])) <= PARAMS.max_torque


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_120_newton_push_is_recovered_within_two_seconds(sign: float) -> None:
    """A 120 N, 100 ms push at the top is recovered (|φ| < 0.05, |v| < 0.15) within 2 s."""
    push = Push((sign * 120.0, 0.0, 0.0), (0.0, 0.02, 2 * L), 0.3, 0.1)
    log = closed_loop(make_state(), push.end + 2.3, [push])
    assert np.max(np.abs(log["v"])) > 1.0  # the push is strong: over 1 m/s, as in the paper
    assert settling_time(log, push.end, 0.05, 0.15) <= push.end + 2.0
    assert np.max(np.abs(log["tau"])) <= PARAMS.max_torque
    # the body first moves with the push
    during = (log["t"] >= push.start) & (log["t"] <= push.end + 0.2)
    assert np.max(sign * log["v"][during]) > 1.0


def test_constant_25_newton_push_is_held_for_four_seconds() -> None:
    """A 25 N push at the top for 4 s is held: |φ| < 0.6 rad, leaning into the push."""
    push = Push((25.0, 0.0, 0.0), (0.0, 0.0, 2 * L), 0.2, 4.0)
    log = closed_loop(make_state(), push.end + 0.05, [push])
    assert np.max(np.abs(log["phi"])) < 0.6
    assert np.all(log["success"])
    assert np.max(np.abs(log["tau"])) <= PARAMS.max_torque
    late = (log["t"] > push.end - 1.0) & (log["t"] <= push.end)
    assert np.all(log["phi"][late] < 0.0)  # leaning back against a forward push


def test_sparse_closed_loop_matches_condensed() -> None:
    """The sparse form (Clarabel) steers the plant like the condensed one (τ within 1e-4)."""
    condensed = closed_loop(make_state(0.1), 0.5)
    sparse = closed_loop(make_state(0.1), 0.5, solver="clarabel")
    np.testing.assert_allclose(sparse["tau"], condensed["tau"], rtol=0, atol=1e-4)
    np.testing.assert_allclose(sparse["phi"], condensed["phi"], rtol=0, atol=1e-5)


# --- (i) the solver registry -


def test_solver_formulation_of_each_solver() -> None:
    """Dense solvers take the condensed form, sparse ones the sparse form."""
    expected = {"daqp": "condensed", "quadprog": "condensed", "osqp": "sparse",
                "piqp": "sparse", "clarabel": "sparse"}
    assert {name: solvers.solver_formulation(name) for name in solvers.SOLVERS} == expected
    assert {name: DMDMPC(PARAMS, config_for(name)).formulation for name in expected} == expected


def test_build_solver_unknown_raises_config_error() -> None:
    """build_solver and solver_formulation reject unknown names, listing the valid ones."""
    for call in (solvers.build_solver, solvers.solver_formulation):
        with pytest.raises(ConfigError, match=r"unknown QP solver 'cplex'; valid choices: daqp"):
            call("cplex")


@pytest.mark.parametrize("name", list(solvers.SOLVERS))
def test_missing_solver_package_raises_solver_error_naming_the_extra(monkeypatch,
                                                                    name: str) -> None:
    """A missing solver package raises SolverError naming pip install "twip-mpc[solvers]"."""
    real_import = importlib.import_module

    def import_module(module: str, *args, **kwargs):
        if module == name:
            raise ImportError(f"No module named {module!r}")
        return real_import(module, *args, **kwargs)

    monkeypatch.setattr(solvers.importlib, "import_module", import_module)
    message = rf"the QP solver '{name}' is not installed: pip install \"twip-mpc\[solvers\]\""
    with pytest.raises(SolverError, match=message):
        solvers.build_solver(name)
    with pytest.raises(SolverError, match=message):
        DMDMPC(PARAMS, config_for(name))
    assert name not in solvers.available_solvers()
    assert set(solvers.available_solvers()) == set(solvers.SOLVERS) - {name}
