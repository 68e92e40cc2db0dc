r"""Which catches the floor can hold: the least friction any catch of a study push needs.

A diagnostic for issue 21's sensed row on PyBullet. For one trial of the robustness study
(`sensed-combined`, `dmd-mpc-ground`) and one of its 120 N pushes it asks: over all torque
profiles of the rigid planar robot, what is the smallest peak friction ratio
$\max_t |f|/n$ of a catch that ends at rest upright? If that exceeds the floor's
$\mu_s = 0.8$ no controller can catch the push without sliding.

The model is the planar part of eq. (2) (pitch and forward motion, both wheels alike,
rolling without slipping, the motors' viscous friction and the rolling resistance of
[`twip.model`][twip.model] included), with the push as the plant applies it
(`twip.model.push_on_speeds`: the push's forward and vertical parts at its point). The
ground force per wheel is the wheel's spin equation, $f = -(I_w\dot v/R + \bar\tau)/R - F$,
and the normal load of both wheels together is the vertical balance of
`twip.ground_aware.normal_load` (the vertical part of the push included). The optimal
control problem, over a horizon $H$ from the push's start, in multiple shooting (RK4, a
torque held over each interval of $\Delta t$):

$$
\min_{\tau, r}\ r \quad\text{s.t.}\quad |f_k| \le r\,n_k/2,\ n_k \ge 0,\
|\tau_k| \le \tau_{\max},\ |v_k/R - \dot\phi_k| \le \omega_{\max},\
|\phi_K|, |\dot\phi_K|, |v_K| \le \epsilon,
$$

$f$ and $n$ checked at both ends of every interval. $\tau_{\max}$ and $\omega_{\max}$ are
the spread robot's (the study does not spread them); the motor-speed bound is the MPC's
(23d), $|\dot\theta_j - \dot\phi| \le \omega_{\max}$. The optimum is the friction the best
catch needs: the smallest $\mu$ at which the push can be caught at all.

Stages (one process, nothing in parallel):

1. ``executed``: each trial run on the built-in plant with the package's ground design
   (the study's trial exactly); per 120 N push, the state just before it, the executed
   catch's peak friction ratio (0.6 s after the push's start, and over the horizon), peak
   lean and its time, peak motor speed and speed, and the trajectory over the horizon (the
   optimiser's first guess).
2. ``optimal``: the optimal control problem above for each push, from the executed state
   before the push (or from rest upright with ``--from-rest``).

Run (CasADi with IPOPT: `pip install 'twip-mpc[catch]'`):

```bash
nice -n 5 python benchmarks/catch_feasibility.py --failures --control 30 \
    --out catch.jsonl --cache executed.jsonl
python benchmarks/catch_feasibility.py --out catch.jsonl --cache executed.jsonl --table
```

`--trials 629,632` names trials; `--failures` takes PyBullet's failing trials of the
study's JSON lines (`--results`, `--range`), `--control N` as many passing ones (half with
body × ≤ 0.93, half above, in trial order). `--horizon`, `--max-travel`, `--from-rest`
and `--no-speed-limit` change the problem; `--failing-push-only` solves only the push a
failing trial did not recover; `--cache` keeps stage 1 for the next run; `--table` prints
the per-trial Markdown table and `--strip` writes the lines without the trajectories.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twip.params import RobotParams

#: Defaults of the optimal control problem.
HORIZON: float = 2.0  # [s]
STEP: float = 0.01  # [s], the study's control period
REST_PITCH: float = 0.01  # [rad]
REST_RATE: float = 0.05  # [rad/s]
REST_SPEED: float = 0.05  # [m/s]
#: Window after a push's start in which the executed catch's ratio is read (as the study's
#: friction diagnostic did), in [s].
RATIO_WINDOW: float = 0.6
#: Body-mass factor splitting the control group into light and heavy robots.
LIGHT_BODY: float = 0.93
#: The study's design and row.
CONTROLLER: str = "dmd-mpc-ground"
CONDITION: str = "sensed-combined"


@dataclass(frozen=True)
class PlanarPush:
    """A push as the planar model sees it.

    Attributes:
        forward: Forward force in [N] (heading frame).
        up: Vertical force in [N] (+ up).
        point_forward: Forward coordinate of the point in [m], body coordinates.
        point_up: Coordinate along the body's long axis in [m] (the top of the body is 2L).
        start: Start time in [s].
        duration: Duration in [s].
    """

    forward: float
    up: float
    point_forward: float
    point_up: float
    start: float
    duration: float


def planar_push(push: Any) -> PlanarPush:
    """Return the planar part of a [`Push`][twip.disturbances.Push] (lateral parts dropped)."""
    fx, _, fz = push.force
    px, _, pz = push.point
    return PlanarPush(float(fx), float(fz), float(px), float(pz), float(push.start),
                      float(push.duration))


def planar_dynamics(params: RobotParams, phi: Any, dphi: Any, v: Any, tau: Any,
                    push: tuple[Any, Any, Any, Any] = (0.0, 0.0, 0.0, 0.0),
                    ops: Any = np) -> tuple[Any, Any, Any, Any]:
    r"""Return $(\dot v, \ddot\phi, f, n)$ of the planar robot (both wheels alike).

    Eq. (2) at $\omega = 0$, $\dot\theta_r = \dot\theta_l = v/R$ and
    $\tau_r = \tau_l = \tau$, the motors' viscous friction and the rolling resistance of
    [`twip.model`][twip.model] included, on flat ground.

    Args:
        params: Robot parameters.
        phi: Pitch φ in [rad].
        dphi: Pitch rate in [rad/s].
        v: Forward speed of the axle midpoint in [m/s].
        tau: Motor torque of each wheel on the body in [N·m].
        push: ``(forward force [N], up force [N], point forward [m], point along the long
            axis [m])``, heading frame and body coordinates as in
            [`Push`][twip.disturbances.Push].
        ops: The module whose ``sin``, ``cos`` and ``tanh`` the expressions use (numpy, or
            casadi for symbols).

    Returns:
        ``(dv [m/s²], ddphi [rad/s²], f [N], n [N])``: f the forward ground force on each
        wheel, n the normal load of both wheels together (+ pushes up).
    """
    p = params
    R, b, L, mb = p.wheel_radius, p.motor_viscous_friction, p.axle_to_com, p.body_mass
    mv = mb + 2.0 * p.wheel_mass + 2.0 * p.wheel_inertia / R**2
    J = p.body_inertia_yy + mb * L**2
    fx, fz, px, pz = push
    s, c = ops.sin(phi), ops.cos(phi)
    torque = tau + b * (v / R - dphi)
    rolling = (p.rolling_resistance_viscous * v
               + p.rolling_resistance_coefficient * p.total_mass * p.gravity / 2.0
               * ops.tanh(v / p.rolling_resistance_speed))
    arm_forward = c * px + s * pz
    arm_up = c * pz - s * px
    fv = -2.0 * torque / R - 2.0 * rolling + mb * L * s * dphi * dphi + fx
    fp = 2.0 * torque + mb * p.gravity * L * s + arm_up * fx - arm_forward * fz
    a = mb * L * c
    det = mv * J - a * a
    dv = (J * fv - a * fp) / det
    ddphi = (mv * fp - a * fv) / det
    f = -(p.wheel_inertia * dv / R + torque) / R - rolling
    n = p.total_mass * p.gravity - mb * L * (s * ddphi + c * dphi * dphi) - fz
    return dv, ddphi, f, n


# --- stage 1: the executed catch on the built-in plant --------------------------------------
def executed_catches(trial: int, horizon: float = HORIZON) -> dict[str, Any]:
    """Run one study trial on the built-in plant; return its pushes' executed catches.

    Returns:
        ``{"trial", "body", "fell", "pushes": [...]}``, one entry per push of under 1 s:
        its ``push`` (forward, up, point forward, point up, start, duration), the planar
        ``state`` ``[φ, φ̇, v]`` just before it, the executed ``ratio`` (largest
        max_j |f_j|/n_j in `RATIO_WINDOW`), ``ratio_horizon`` (over the horizon), ``lean``
        (largest |φ| in [rad]) and ``lean_time`` (its time after the push's start, [s]),
        ``motor`` (largest |θ̇_j − φ̇| in [rad/s]), ``speed`` (largest |v| in [m/s]), and
        the ``guess`` trajectory ``[φ, φ̇, v, τ]`` on the optimiser's grid.
    """
    import twip.robustness as rb
    from twip.closed_loop import run_closed_loop

    setup = rb.build_trial(CONTROLLER, CONDITION, trial, "builtin")
    log = run_closed_loop(setup.plant, setup.controller, setup.reference, rb.STUDY_TASK.duration,
                          pushes=setup.pushes, initial_state=rb.STUDY_TASK.initial_state(),
                          **setup.options)
    params = setup.plant_params

    def col(name: str) -> np.ndarray:
        return np.asarray(log[name], dtype=float)

    t = col("t")
    ratio = np.maximum(np.abs(col("f_r")) / np.maximum(col("n_r"), 1e-9),
                       np.abs(col("f_l")) / np.maximum(col("n_l"), 1e-9))
    motor = np.maximum(np.abs(col("dtheta_r") - col("dphi")), np.abs(col("dtheta_l") - col("dphi")))
    speed = 0.5 * params.wheel_radius * (col("dtheta_r") + col("dtheta_l"))
    torque = 0.5 * (col("applied_tau_r") + col("applied_tau_l"))
    phi, dphi = col("phi"), col("dphi")
    rows = []
    for push in setup.pushes:
        if push.duration >= 1.0:
            continue
        pp = planar_push(push)
        before = np.flatnonzero(t <= push.start + 1e-9)
        if not len(before):
            continue
        i = int(before[-1])
        window = (t >= push.start - 1e-9) & (t < push.start + RATIO_WINDOW)
        span = (t >= push.start - 1e-9) & (t < push.start + horizon)
        if not window.any():
            continue
        lean_at = int(np.argmax(np.where(span, np.abs(phi), -1.0)))
        grid = push.start + STEP * np.arange(round(horizon / STEP) + 1)
        guess = [np.interp(grid, t, series).tolist() for series in (phi, dphi, speed, torque)]
        rows.append(dict(
            push=[pp.forward, pp.up, pp.point_forward, pp.point_up, pp.start, pp.duration],
            state=[float(phi[i]), float(dphi[i]), float(speed[i])],
            ratio=float(ratio[window].max()), ratio_horizon=float(ratio[span].max()),
            lean=float(abs(phi[lean_at])), lean_time=float(t[lean_at] - push.start),
            motor=float(motor[span].max()), speed=float(np.abs(speed[span]).max()),
            guess=guess))
    nominal = rb.STUDY_TASK.build_params()
    return dict(trial=trial, body=params.body_mass / nominal.body_mass, fell=bool(log.fell),
                pushes=rows)


# --- stage 2: the least friction of any catch -------------------------------------------------
@dataclass(frozen=True)
class Catch:
    """The best catch of one push (the optimum of the module's problem).

    Attributes:
        ratio: The least peak friction ratio max |f|/(n/2) of any catch, or None if the
            solver found none.
        status: IPOPT's return status.
        lean: Peak |φ| of the best catch in [rad].
        lean_time: Its time after the push's start in [s].
        motor: Peak motor speed |v/R − φ̇| in [rad/s].
        speed: Peak |v| in [m/s].
        torque: Peak |τ| per wheel in [N·m].
        seconds: Solver wall time in [s].
        torques: The best catch's torque per wheel on each interval in [N·m].
        states: Its ``[φ, φ̇, v]`` at each grid point, shape (3, K + 1).
    """

    ratio: float | None
    status: str
    lean: float
    lean_time: float
    motor: float
    speed: float
    torque: float
    seconds: float
    torques: list[float]
    states: list[list[float]]


def _rk4(rate: Callable[[Any, Any], Any], x: Any, u: Any, h: float) -> Any:
    k1 = rate(x, u)
    k2 = rate(x + 0.5 * h * k1, u)
    k3 = rate(x + 0.5 * h * k2, u)
    k4 = rate(x + h * k3, u)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def least_friction_catch(params: RobotParams, push: PlanarPush, state: Sequence[float], *,
                         horizon: float = HORIZON, step: float = STEP,
                         speed_limit: bool = True, max_travel: float | None = None,
                         guess: Sequence[Sequence[float]] | None = None) -> Catch:
    """Solve the module's problem for one push: the least peak friction ratio of a catch.

    Args:
        params: The robot (the trial's spread robot).
        push: The push; it starts at the horizon's start.
        state: ``[φ [rad], φ̇ [rad/s], v [m/s]]`` at the push's start.
        horizon: Length of the catch in [s]; it ends at rest upright.
        step: Interval of the torque grid in [s] (the push must span whole intervals).
        speed_limit: Impose the motor-speed bound ω_max.
        max_travel: If given, the axle stays within this distance in [m] of where it was
            at the push's start (the position, trapezoidal in v).
        guess: ``[φ, φ̇, v, τ]`` on the grid (K + 1 points each), or None for rest.
    """
    import casadi as ca

    K = round(horizon / step)
    active = round(push.duration / step)
    opti = ca.Opti()
    X = opti.variable(3, K + 1)
    U = opti.variable(1, K)
    r = opti.variable()
    tau_max, w_max, R = params.max_torque, params.max_motor_speed, params.wheel_radius

    def terms(x: Any, u: Any, on: bool) -> tuple[Any, Any, Any, Any]:
        load = ((push.forward, push.up, push.point_forward, push.point_up) if on
                else (0.0, 0.0, 0.0, 0.0))
        return planar_dynamics(params, x[0], x[1], x[2], u, load, ops=ca)

    def rate_of(on: bool) -> Callable[[Any, Any], Any]:
        def rate(x: Any, u: Any) -> Any:
            dv, ddphi, _, _ = terms(x, u, on)
            return ca.vertcat(x[1], ddphi, dv)
        return rate

    rates = (rate_of(False), rate_of(True))
    opti.subject_to(X[:, 0] == ca.DM(list(state)))
    for k in range(K):
        on = k < active
        opti.subject_to(X[:, k + 1] == _rk4(rates[on], X[:, k], U[k], step))
        for x in (X[:, k], X[:, k + 1]):
            _, _, f, n = terms(x, U[k], on)
            opti.subject_to(n >= 0.0)
            opti.subject_to(opti.bounded(-r * n / 2.0, f, r * n / 2.0))
    opti.subject_to(opti.bounded(-tau_max, U, tau_max))
    if speed_limit:
        opti.subject_to(opti.bounded(-w_max, X[2, :] / R - X[1, :], w_max))
    if max_travel is not None:
        travel = opti.variable(1, K + 1)
        opti.subject_to(travel[0] == 0.0)
        for k in range(K):
            opti.subject_to(travel[k + 1] == travel[k] + 0.5 * step * (X[2, k] + X[2, k + 1]))
        opti.subject_to(opti.bounded(-max_travel, travel, max_travel))
    opti.subject_to(opti.bounded(-REST_PITCH, X[0, K], REST_PITCH))
    opti.subject_to(opti.bounded(-REST_RATE, X[1, K], REST_RATE))
    opti.subject_to(opti.bounded(-REST_SPEED, X[2, K], REST_SPEED))
    opti.subject_to(r >= 0.0)
    # the peak ratio, and a vanishing torque cost that makes the optimum unique
    opti.minimize(r + 1e-6 * ca.sumsqr(U) * step)
    if guess is not None:
        g = np.asarray(guess, dtype=float)
        opti.set_initial(X, g[:3, :K + 1])
        opti.set_initial(U, np.clip(g[3, :K], -tau_max, tau_max))
    opti.set_initial(r, 1.5)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "max_iter": 3000, "tol": 1e-8, "sb": "yes"})
    start = time.perf_counter()
    try:
        sol = opti.solve()
        status = str(sol.stats()["return_status"])
        xs, us = np.asarray(sol.value(X)), np.atleast_1d(sol.value(U))
        ratio: float | None = float(sol.value(r))
    except RuntimeError:
        status = str(opti.stats()["return_status"])
        xs, us = np.asarray(opti.debug.value(X)), np.atleast_1d(opti.debug.value(U))
        ratio = None
    seconds = time.perf_counter() - start
    at = int(np.argmax(np.abs(xs[0])))
    return Catch(ratio=ratio, status=status, lean=float(abs(xs[0, at])), lean_time=at * step,
                 motor=float(np.max(np.abs(xs[2] / R - xs[1]))),
                 speed=float(np.max(np.abs(xs[2]))), torque=float(np.max(np.abs(us))),
                 seconds=seconds, torques=us.tolist(), states=xs.tolist())


def replay(params: RobotParams, push: PlanarPush, state: Sequence[float],
           torques: Sequence[float], step: float = STEP) -> tuple[float, list[float]]:
    """Replay a torque profile on [`TWIPModel`][twip.model.TWIPModel] (the full model).

    An independent check of the transcription: the torques held over each interval, the
    full 9-state integrated by ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-10), the
    ground forces from `TWIPModel.ground_forces` at both ends of every interval.

    Returns:
        (the peak of max_j |f_j|/n_j, ``[φ, φ̇, v]`` at the end).
    """
    from scipy.integrate import solve_ivp

    from twip.model import DQ_SLICE, Q_SLICE, State, TWIPModel, push_array

    model = TWIPModel(params)
    R = params.wheel_radius
    y = np.zeros(9)
    y[State.PHI], y[State.DPHI] = state[0], state[1]
    y[State.DTHETA_R] = y[State.DTHETA_L] = state[2] / R
    rows = push_array([push.forward, 0.0, push.up], [push.point_forward, 0.0, push.point_up],
                      params.axle_to_com)
    active = round(push.duration / step)
    peak = 0.0
    for k, tau in enumerate(torques):
        load = rows if k < active else np.empty((0, 6))
        u = np.array([tau, tau])
        for y_at in (y, None):
            if y_at is None:
                y = solve_ivp(model.state_derivative, (0.0, step), y, args=(u, load),
                              rtol=1e-10, atol=1e-12).y[:, -1]
                y_at = y
            forces = model.ground_forces_of_rows(y_at[Q_SLICE], y_at[DQ_SLICE], u, load)
            peak = max(peak, float(np.max(forces.friction_ratio())))
    return peak, [float(y[State.PHI]), float(y[State.DPHI]),
                  0.5 * R * float(y[State.DTHETA_R] + y[State.DTHETA_L])]


# --- the trials -------------------------------------------------------------------------------
def study_trials(path: Path, first: int, last: int, control: int
                 ) -> tuple[list[int], list[int], dict[int, dict[str, Any]]]:
    """Return PyBullet's failing trials, a control group of passing ones, and the records.

    The control group: the first ``control // 2`` passing trials (in trial order) whose
    spread body × is ≤ `LIGHT_BODY`, then as many above it.
    """
    records = {}
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            if rec["plant"] == "pybullet" and first <= rec["trial"] <= last:
                records[int(rec["trial"])] = rec
    failing = sorted(t for t, rec in records.items() if not rec["success"])
    passing = sorted(t for t, rec in records.items() if rec["success"])
    light = [t for t in passing if records[t]["factors"]["body_mass"] <= LIGHT_BODY]
    heavy = [t for t in passing if records[t]["factors"]["body_mass"] > LIGHT_BODY]
    half = control // 2
    return failing, light[:half] + heavy[:control - half], records


def failing_push(record: dict[str, Any] | None) -> int | None:
    """Index of the first 120 N push the study's run did not recover (None if it passed)."""
    if record is None or record["success"]:
        return None
    recovered = record.get("recovered") or []
    for i, ok in enumerate(recovered):
        if not ok:
            return i
    return len(recovered) - 1 if recovered else None


def _cached_executed(trial: int, args: argparse.Namespace) -> dict[str, Any]:
    """Stage 1 of one trial, read from ``--cache`` if there, else run and appended."""
    cache: Path | None = args.cache
    if cache is not None and cache.exists():
        for text in cache.read_text().splitlines():
            if text.strip():
                old = json.loads(text)
                if old["trial"] == trial and old["horizon"] >= args.horizon:
                    return old
    executed = executed_catches(trial, max(args.horizon, HORIZON))
    executed["horizon"] = max(args.horizon, HORIZON)
    if cache is not None:
        with cache.open("a") as out:
            out.write(json.dumps(executed) + "\n")
    return executed


def analyse_trial(trial: int, record: dict[str, Any] | None, args: argparse.Namespace
                  ) -> dict[str, Any]:
    """Run both stages on one trial; return its JSON line (the guesses dropped)."""
    import twip.robustness as rb

    executed = _cached_executed(trial, args)
    params = rb.build_trial(CONTROLLER, CONDITION, trial, "builtin").plant_params
    pushes = []
    only = failing_push(record) if args.failing_push_only else None
    for index, row in enumerate(executed["pushes"]):
        if only is not None and index != only:
            continue
        push = PlanarPush(*row["push"])
        state = [0.0, 0.0, 0.0] if args.from_rest else row["state"]
        best = least_friction_catch(params, push, state, horizon=args.horizon, step=STEP,
                                    speed_limit=not args.no_speed_limit,
                                    max_travel=args.max_travel,
                                    guess=None if args.from_rest else row["guess"])
        entry = {k: v for k, v in row.items() if k != "guess"}
        entry["index"] = index
        entry["profile"] = profile(row["guess"][0], row["guess"][2])
        entry["best"] = dict(best.__dict__)
        entry["best"]["profile"] = profile(best.states[0], best.states[2])
        if best.ratio is not None:
            entry["best"]["replay_ratio"], entry["best"]["replay_end"] = replay(
                params, push, state, best.torques)
        pushes.append(entry)
    return dict(trial=trial, body=executed["body"], radius=params.wheel_radius,
                builtin_fell=executed["fell"],
                pybullet_success=None if record is None else bool(record["success"]),
                pybullet_failing_push=failing_push(record), horizon=args.horizon,
                from_rest=bool(args.from_rest), speed_limit=not args.no_speed_limit,
                max_travel=args.max_travel, pushes=pushes)


def summary_line(line: dict[str, Any]) -> str:
    """One printed row: trial, body ×, PyBullet, best and executed peak ratios per push."""
    best = ["-" if p["best"]["ratio"] is None else f"{p['best']['ratio']:.2f}"
            for p in line["pushes"]]
    executed = [f"{p['ratio']:.2f}" for p in line["pushes"]]
    verdict = {None: "?", True: "pass", False: "FAIL"}[line["pybullet_success"]]
    return (f"{line['trial']:4d} body {line['body']:.2f} pybullet {verdict:4s} "
            f"(push {line['pybullet_failing_push']}) best {' '.join(best)} "
            f"executed {' '.join(executed)}")


def profile(phi: Sequence[float], v: Sequence[float], step: float = STEP
            ) -> tuple[float, float, float, float, float]:
    """Return a catch's lean, speed and travel, from φ and v on the grid.

    Returns:
        (largest |φ| in `RATIO_WINDOW` [rad], largest |φ| [rad], its time [s], largest |v|
        [m/s], the largest distance from where the push began [m], trapezoidal in v).
    """
    phi_a, v_a = np.abs(np.asarray(phi, dtype=float)), np.asarray(v, dtype=float)
    early = phi_a[:round(RATIO_WINDOW / step) + 1]
    at = int(np.argmax(phi_a))
    travel = float(np.max(np.abs(np.cumsum(0.5 * (v_a[1:] + v_a[:-1])) * step)))
    return float(early.max()), float(phi_a[at]), at * step, float(np.abs(v_a).max()), travel


def table(lines: Sequence[dict[str, Any]], records: dict[int, dict[str, Any]],
          executed: dict[int, dict[str, Any]]) -> str:
    """Return the per-trial Markdown table of the JSON lines (failures first).

    Per trial: the push PyBullet did not recover (for a passing trial, the push whose
    best catch needs most friction); its best catch's ratio and the largest over the
    trial's pushes; the executed catch's ratio (`RATIO_WINDOW`) at that push and the
    largest; both catches' `profile` at that push. ``records`` are the study's lines by
    trial (the spread's wheel radius), ``executed`` stage 1's lines by trial.
    """
    nominal = RobotParams()
    head = ("| trial | body × | R ω_max [m/s] | PyBullet | push | least ratio (push / max) "
            "| executed ratio (push / max) | least: lean ≤ 0.6 s, peak lean at [s], peak speed, "
            "farthest | executed: the same |\n|---|---:|---:|---|---:|---:|---:|---|---|\n")
    rows = []
    for line in sorted(lines, key=lambda d: (bool(d["pybullet_success"]), d["trial"])):
        pushes = line["pushes"]
        best = [p["best"]["ratio"] if p["best"]["ratio"] is not None else math.inf
                for p in pushes]
        index = line["pybullet_failing_push"]
        at = next((i for i, p in enumerate(pushes) if p.get("index", i) == index), None)
        if at is None:
            at = int(np.argmax(best))
        p, b = pushes[at], pushes[at]["best"]
        factor = records.get(line["trial"], {}).get("factors", {}).get("wheel_radius", math.nan)
        bound = factor * nominal.wheel_radius * nominal.max_motor_speed
        ours, theirs = b.get("profile"), p.get("profile")
        if ours is None:
            ours = profile(b["states"][0], b["states"][2])
        if theirs is None:
            guess = executed[line["trial"]]["pushes"][p.get("index", at)]["guess"]
            theirs = profile(guess[0], guess[2])

        def text(q: Sequence[float]) -> str:
            return f"{q[0]:.2f}, {q[1]:.2f} at {q[2]:.2f}, {q[3]:.2f}, {q[4]:.2f}"

        verdict = "pass" if line["pybullet_success"] else "**fail**"
        rows.append(
            f"| {line['trial']} | {line['body']:.2f} | {bound:.2f} | {verdict} "
            f"| {p.get('index', at) + 1} | {best[at]:.2f} / {max(best):.2f} "
            f"| {p['ratio']:.2f} / {max(q['ratio'] for q in pushes):.2f} "
            f"| {text(ours)} | {text(theirs)} |")
    return head + "\n".join(rows) + "\n"


def strip(line: dict[str, Any], executed: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Return a JSON line without the best catch's trajectory, its `profile`s kept.

    ``executed`` is stage 1's lines by trial (the executed catch's profile, where the
    line lacks it).
    """
    pushes = []
    for i, p in enumerate(line["pushes"]):
        best = {k: v for k, v in p["best"].items() if k not in ("states", "torques")}
        if "profile" not in best:
            best["profile"] = profile(p["best"]["states"][0], p["best"]["states"][2])
        entry = {**p, "best": best}
        if "profile" not in entry:
            guess = executed[line["trial"]]["pushes"][p.get("index", i)]["guess"]
            entry["profile"] = profile(guess[0], guess[2])
        pushes.append(entry)
    return {**line, "pushes": pushes}


def _settings(line: dict[str, Any] | argparse.Namespace) -> tuple[Any, ...]:
    """The settings a line was solved with: (horizon, from rest, speed limit, max travel)."""
    if isinstance(line, argparse.Namespace):
        return (line.horizon, bool(line.from_rest), not line.no_speed_limit, line.max_travel)
    return (line["horizon"], line["from_rest"], line["speed_limit"], line.get("max_travel"))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the diagnostic; JSON lines to ``--out``, one row per trial to stdout."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", default="", help="comma-separated trial indices")
    parser.add_argument("--results", type=Path, default=Path(
        "docs/robustness-results/dmd-mpc-ground-heading-sensed-three-engines-600.jsonl"),
        help="the study's JSON lines (PyBullet's outcome per trial)")
    parser.add_argument("--failures", action="store_true",
                        help="add PyBullet's failing trials of --range")
    parser.add_argument("--control", type=int, default=0,
                        help="add this many passing trials of --range")
    parser.add_argument("--range", default="600-799", help="first-last trial")
    parser.add_argument("--horizon", type=float, default=HORIZON, help="catch length [s]")
    parser.add_argument("--from-rest", action="store_true",
                        help="start each catch at rest upright, not at the executed state")
    parser.add_argument("--no-speed-limit", action="store_true",
                        help="drop the motor-speed bound")
    parser.add_argument("--max-travel", type=float, default=None,
                        help="keep the axle within this distance [m] of its start")
    parser.add_argument("--failing-push-only", action="store_true",
                        help="on a failing trial, solve only the push PyBullet did not recover")
    parser.add_argument("--out", type=Path, required=True, help="JSON lines, appended")
    parser.add_argument("--table", action="store_true",
                        help="print the Markdown table of --out's lines and stop")
    parser.add_argument("--strip", type=Path, default=None,
                        help="write --out's lines here without the trajectories and stop")
    parser.add_argument("--cache", type=Path, default=None,
                        help="JSON lines of stage 1 (the executed catches), reused and appended")
    args = parser.parse_args(argv)
    first, last = (int(v) for v in args.range.split("-"))
    failing, control, records = study_trials(args.results, first, last, args.control)
    if args.table or args.strip is not None:
        lines = [json.loads(text) for text in args.out.read_text().splitlines() if text.strip()]
        cached = ({} if args.cache is None else
                  {d["trial"]: d for d in map(json.loads, args.cache.read_text().splitlines())})
        if args.strip is not None:
            args.strip.write_text("".join(json.dumps(strip(d, cached)) + "\n" for d in lines))
            return 0
        print(table([d for d in lines if _settings(d) == _settings(args)], records, cached),
              end="")
        return 0
    trials = [int(v) for v in args.trials.split(",") if v.strip()]
    if args.failures:
        trials += failing
    trials += control
    done = set()
    if args.out.exists():
        for text in args.out.read_text().splitlines():
            if text.strip():
                old = json.loads(text)
                if _settings(old) == _settings(args):  # kept, not solved again
                    done.add(old["trial"])
    with args.out.open("a") as out:
        for trial in dict.fromkeys(trials):
            if trial in done:
                continue
            line = analyse_trial(trial, records.get(trial), args)
            out.write(json.dumps(line) + "\n")
            out.flush()
            print(summary_line(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
