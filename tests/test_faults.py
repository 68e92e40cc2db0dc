"""Faults survived: failed solvers, non-finite inputs, bad sensors, a weak actuator.

Issue 21's list, each run asserting that it survives and recovers: an encoder stuck for
0.3 s during a push, one stuck or dropped for good (flagged), a +0.2 rad/s gyro bias
step (with the opt-in ``bias_step_gate``), a motor at 50 % of its torque (estimated and
compensated, [`twip.actuator_health`][twip.actuator_health]), a plant that saturates
below the command (the applied torque logged beside it), a NaN pitch (bridged).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from twip.controllers.lqr import LQRController
from twip.controllers.wholebody_mpc import WholeBodyMPC, WholeBodyMPCConfig
from twip.disturbances import Push
from twip.exceptions import SolverError
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import CommandReference, command_reference_horizon
from twip.simulation import Observation, TWIPPlant, make_state
from twip.solvers import QPResult

PARAMS = RobotParams()
L = PARAMS.axle_to_com
REST = command_reference_horizon(0.0, 0.0, 6, 0.1, com_height=L)
TILT_Q, TILT_DQ = np.array([0.05, 0.0, 0.0]), np.array([0.1, 0.5, 0.5])


class BrokenSolver:
    """Wraps a dense solver; fails in one of several ways while ``failing`` is true."""

    name = "broken"

    def __init__(self, inner, mode: str) -> None:
        self.inner, self.mode, self.failing = inner, mode, True

    def solve(self, H, g, C, lower, upper):
        """Solve, then break the result as configured while failing."""
        result = self.inner.solve(H, g, C, lower, upper)
        if not self.failing:
            return result
        if self.mode == "raise":
            raise RuntimeError("solver crashed")
        if self.mode == "nan":
            return QPResult(np.full(len(g), np.nan), True, "solved")
        if self.mode == "short":
            return QPResult(result.x[:-1], True, "solved")
        return QPResult(np.full(len(g), np.nan), False, "infeasible")


def quiet(ctrl, q, dq, x_ref, yaw=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return ctrl.step(q, dq, x_ref, yaw)


@pytest.mark.parametrize("mode", ["raise", "nan", "short", "fail"])
@pytest.mark.parametrize("kind", ["dmd-mpc", "wholebody-mpc"])
def test_a_broken_solver_is_a_failed_qp_with_the_lqr_fallback(kind: str, mode: str) -> None:
    """A solver that raises or returns a NaN/short 'solution' is counted and replaced by the LQR."""
    ctrl = DMDMPC(PARAMS) if kind == "dmd-mpc" else WholeBodyMPC(PARAMS)
    ctrl.solver = BrokenSolver(ctrl.solver, mode)
    with pytest.warns(RuntimeWarning, match="QP failed .*lqr fallback"):
        tau = ctrl.step(TILT_Q, TILT_DQ, REST)
    assert ctrl.failure_count == 1 and ctrl.last.fallback and not ctrl.last.success
    lqr = LQRController(PARAMS)
    np.testing.assert_allclose(tau, lqr.compute_torque(TILT_Q, TILT_DQ, REST[0]), rtol=1e-12)
    assert np.all(np.isfinite(tau))
    assert np.all(np.isnan(ctrl.last.inputs))
    ctrl.solver.failing = False
    ctrl.step(TILT_Q, TILT_DQ, REST)
    assert ctrl.last.success and not ctrl.last.fallback and ctrl.failure_count == 1


@pytest.mark.parametrize("kind", ["dmd-mpc", "wholebody-mpc"])
def test_strict_mode_raises_solver_error_on_a_crash(kind: str) -> None:
    """In strict mode a solver exception becomes SolverError naming it."""
    ctrl = (DMDMPC(PARAMS, MPCConfig(strict=True)) if kind == "dmd-mpc"
            else WholeBodyMPC(PARAMS, WholeBodyMPCConfig(strict=True)))
    ctrl.solver = BrokenSolver(ctrl.solver, "raise")
    with pytest.raises(SolverError, match="solver raised RuntimeError: solver crashed"):
        ctrl.step(TILT_Q, TILT_DQ, REST)
    assert ctrl.failure_count == 1


@pytest.mark.parametrize("where", ["q", "dq", "x_ref", "yaw"])
@pytest.mark.parametrize("kind", ["dmd-mpc", "wholebody-mpc"])
def test_non_finite_input_holds_the_last_torque(kind: str, where: str) -> None:
    """A NaN input falls back: the LQR where it can use the input, else the last torque."""
    ctrl = DMDMPC(PARAMS) if kind == "dmd-mpc" else WholeBodyMPC(PARAMS)
    good = ctrl.step(TILT_Q, TILT_DQ, REST)
    args = {"q": TILT_Q.copy(), "dq": TILT_DQ.copy(), "x_ref": REST.copy(), "yaw": 0.0}
    if where == "x_ref":
        args["x_ref"][2, 4] = math.nan
    elif where == "yaw":
        args["yaw"] = math.inf
    else:
        args[where][1] = math.nan
    tau = quiet(ctrl, **args)
    lqr = LQRController(PARAMS).compute_torque(args["q"], args["dq"], args["x_ref"][0],
                                               args["yaw"])
    np.testing.assert_array_equal(tau, lqr if np.all(np.isfinite(lqr)) else good)
    assert np.all(np.isfinite(tau))
    assert ctrl.last.fallback and ctrl.last.status == "non-finite input"
    assert ctrl.failure_count == 1


def test_wholebody_recovers_after_an_absurd_state() -> None:
    """After one absurd state the whole-body MPC solves the next sane tick (no NaN 'solved')."""
    ctrl = WholeBodyMPC(PARAMS)
    tau = quiet(ctrl, np.array([3.0, 0.0, 0.0]), np.array([1e6, -1e6, 1e6]), REST)
    assert np.all(np.isfinite(tau))
    for _ in range(3):
        tau = ctrl.step(TILT_Q, TILT_DQ, REST)
        assert ctrl.last.success and np.all(np.isfinite(tau)), ctrl.last.status
        assert np.all(np.isfinite(ctrl.last.inputs))


def test_lqr_refuses_a_non_finite_observation() -> None:
    """The LQR holds its last torque for a NaN observation and flags the step."""
    lqr = LQRController(PARAMS)
    reference = CommandReference.for_robot(PARAMS)
    good = lqr.control(Observation(0.0, make_state(0.05)), reference)
    bad = make_state(0.05)
    bad[7] = math.nan
    tau = lqr.control(Observation(0.01, bad), reference)
    np.testing.assert_array_equal(tau, good)
    assert lqr.info.fallback and not lqr.info.success


def push_recovery_with_outage(fallback: str, outage: int = 50) -> tuple[float, float, float]:
    """Run a 120 N push at the top with ``outage`` failed QPs in the recovery.

    Returns (max |φ| [rad], final |φ| [rad], final |v| [m/s]).
    """
    ctrl = DMDMPC(PARAMS, MPCConfig(fallback=fallback))
    ctrl.solver = BrokenSolver(ctrl.solver, "fail")
    ctrl.solver.failing = False
    plant = TWIPPlant(PARAMS, method="RK45-compiled")
    reference = CommandReference.for_robot(PARAMS)
    pushes = [Push((120.0, 0.0, 0.0), (0.0, 0.0, 2.0 * L), 1.0, 0.1)]
    obs = plant.reset(make_state(0.0))
    start = round(1.15 / ctrl.control_period)  # mid-recovery: just after the push ends
    worst = 0.0
    for k in range(round(5.0 / ctrl.control_period)):
        ctrl.solver.failing = start <= k < start + outage
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            tau = ctrl.control(obs, reference)
        obs = plant.step(tau, ctrl.control_period, pushes)
        worst = max(worst, abs(obs.phi))
        if worst > 1.2:
            break
    speed = 0.5 * PARAMS.wheel_radius * abs(obs.dq[1] + obs.dq[2])
    return worst, abs(obs.phi), speed


def test_a_50_tick_outage_during_a_push_recovery_is_survived_with_the_lqr_fallback() -> None:
    """50 failed QPs in a row (0.5 s) after a 120 N push: the LQR fallback recovers."""
    worst, phi, speed = push_recovery_with_outage("lqr")
    assert worst < 0.5 and phi < 0.05 and speed < 0.15, (worst, phi, speed)


def test_the_open_loop_fallback_falls_in_the_same_outage() -> None:
    """The same outage with the open-loop shifted plan makes the robot fall."""
    worst, _, _ = push_recovery_with_outage("shifted-plan")
    assert worst > 1.2


# --- faults on the plant and sensor side, in the closed loop ---------------------------------


class FaultyPlant:
    """Wraps a plant; ``corrupt(observation, k)`` may change the k-th observation it returns."""

    def __init__(self, inner, corrupt) -> None:
        self.inner, self.corrupt, self.params, self.steps = inner, corrupt, inner.params, 0

    @property
    def time(self) -> float:
        """The inner plant's time in [s]."""
        return self.inner.time

    def reset(self, state, time=0.0):
        """Reset the inner plant."""
        self.steps = 0
        return self.inner.reset(state, time)

    def step(self, tau, duration, pushes=()):
        """Step the inner plant, then corrupt what it reports."""
        self.steps += 1
        return self.corrupt(self.inner.step(tau, duration, pushes), self.steps)

    def observe(self):
        """Observe the inner plant."""
        return self.inner.observe()


def _push_run(plant, sensing=None, duration=4.0):
    from twip.closed_loop import run_closed_loop
    from twip.controllers import build_controller

    push = Push((120.0, 0.0, 0.0), (0.0, 0.0, 2.0 * L), 1.0, 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return run_closed_loop(plant, build_controller("lqr", PARAMS),
                               CommandReference.for_robot(PARAMS), duration, pushes=(push,),
                               initial_state=make_state(0.0), sensing=sensing)


def test_applied_torque_is_logged_beside_the_command() -> None:
    """A plant that saturates at 9 N·m: the log's applied torque is what acted, not the 12 N·m."""
    import dataclasses

    weak = TWIPPlant(dataclasses.replace(PARAMS, max_torque=9.0), method="RK45-compiled")
    log = _push_run(weak)
    assert not log.fell and log.error is None  # survived,
    assert np.max(np.abs(log["phi"][-50:])) < 0.05  # and recovered
    command = np.abs(log["tau_r"])
    applied = np.abs(log["applied_tau_r"])
    assert np.max(command) > 9.5  # the push drives the command beyond the plant's limit
    assert np.max(applied) <= 9.0 + 1e-12
    unsaturated = command < 9.0
    np.testing.assert_allclose(log["applied_tau_r"][unsaturated], log["tau_r"][unsaturated])
    np.testing.assert_allclose(log["applied_tau_l"][unsaturated], log["tau_l"][unsaturated])


@pytest.mark.parametrize("estimator", ["perfect", "complementary"])
def test_a_non_finite_pitch_reading_is_bridged_not_a_fall(estimator: str) -> None:
    """The plant reports NaN pitch for 5 ticks during a push: bridged, logged, no fall."""
    from twip.estimation import SensorEstimator
    from twip.sensors import SensorSettings

    def nan_pitch(observation, k):
        if 105 <= k < 110:  # 50 ms in the push's recovery
            state = observation.state.copy()
            state[3] = math.nan if k % 2 else math.inf
            return Observation(observation.time, state, observation.ground, observation.slip,
                               observation.applied_torque, observation.contact)
        return observation

    sensing = None if estimator == "perfect" else SensorEstimator(SensorSettings())
    log = _push_run(FaultyPlant(TWIPPlant(PARAMS, method="RK45-compiled"), nan_pitch),
                    sensing)
    assert not log.fell and log.error is None and len(log) == 400
    bad = ~np.isfinite(log["phi"])
    assert np.count_nonzero(bad) == 5
    assert np.all(np.isfinite(log["meas_phi"])) and np.all(np.isfinite(log["tau_r"]))
    if estimator == "perfect":
        assert np.all(log["measurement_rejected"][bad] == 1)
    assert np.max(np.abs(log["phi"][~bad][-50:])) < 0.05


def _encoder_fault(estimator, start, end, mode):
    """Make the right encoder freeze (``"stuck"``) or read NaN (``"dropped"``) in [start, end)."""
    read = estimator.sensors.read
    frozen = {}

    def faulty(observation):
        r = read(observation)
        if start <= r.sample_time < end:
            if mode == "stuck":
                value = frozen.setdefault("angle", float(r.encoder_angle[0]))
                r.encoder_angle[0], r.encoder_rate[0] = value, 0.0
            else:
                r.encoder_angle[0] = r.encoder_rate[0] = math.nan
        return r

    estimator.sensors.read = faulty


@pytest.mark.parametrize(("mode", "end"), [("stuck", 1.3), ("stuck", math.inf),
                                           ("dropped", 1.3), ("dropped", math.inf)])
def test_a_stuck_or_dropped_encoder_is_flagged_and_bridged_from_the_imu(mode, end) -> None:
    """The right encoder fails from the 120 N push on, for 0.3 s or for good: no fall.

    It is flagged (``encoder_fault``), bridged from the left wheel and the gyro's yaw
    rate, and when it reads again none of its good readings are rejected.
    """
    from twip.estimation import SensorEstimator
    from twip.sensors import SensorSettings

    estimator = SensorEstimator(SensorSettings())
    _encoder_fault(estimator, 1.0, end, mode)
    log = _push_run(TWIPPlant(PARAMS, method="RK45-compiled"), estimator)
    assert not log.fell and log.error is None
    assert estimator.rejected == 0
    faulty = estimator.encoder_fault_ticks
    assert faulty[1] == 0  # the left encoder is never blamed
    assert faulty[0] >= (25 if end < 2 else 250)  # flagged for (nearly) all of the fault
    if end < 2:
        assert faulty[0] <= 31 and not estimator.encoder_fault[0]  # and released after it
    else:
        assert estimator.encoder_fault[0]
    assert np.max(np.abs(log["phi"][-50:])) < 0.05
    assert np.max(np.abs(log["meas_phi"] - log["phi"])) < 0.03


def _bias_step_run(gate, step):
    """LQR, 120 N pushes at 3 s and 6 s; the gyro's pitch axis gains ``step`` rad/s at 1 s."""
    from twip.closed_loop import run_closed_loop
    from twip.controllers import build_controller
    from twip.estimation import SensorEstimator
    from twip.sensors import SensorSettings

    estimator = SensorEstimator(SensorSettings(), bias_step_gate=gate)
    read = estimator.sensors.read

    def faulty(observation):
        r = read(observation)
        if r.sample_time >= 1.0:
            r.gyro[1] += step
        return r

    estimator.sensors.read = faulty
    pushes = [Push((120.0, 0.0, 0.0), (0.0, 0.0, 2.0 * L), t, 0.1) for t in (3.0, 6.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        log = run_closed_loop(TWIPPlant(PARAMS, method="RK45-compiled"),
                              build_controller("lqr", PARAMS), CommandReference.for_robot(PARAMS),
                              9.0, pushes=pushes, initial_state=make_state(0.0),
                              sensing=estimator)
    return log, estimator


def test_a_gyro_bias_step_is_tracked_with_the_bias_step_gate() -> None:
    """+0.2 rad/s on the gyro at 1 s: the gated filter learns it; the pitch error stays small.

    Without the gate the bias estimate creeps (time constant about 19 s) and the pitch
    estimate sits b·τ = 0.2 rad off for seconds (measured: RMS 0.25 rad over 12 s).
    """
    log, estimator = _bias_step_run(0.03, 0.2)
    assert not log.fell and log.error is None
    assert estimator.bias == pytest.approx(0.2, rel=0.15)
    error = log["meas_phi"] - log["phi"]
    assert np.max(np.abs(log["phi"][-50:])) < 0.05  # recovered from both pushes
    assert np.sqrt(np.mean(error[log["t"] > 4.0] ** 2)) < 0.02  # after the step is learnt
    assert np.max(np.abs(error)) < 0.2
    _, ungated = _bias_step_run(None, 0.2)
    assert ungated.bias < 0.5 * 0.2  # what the gate fixes


def test_the_bias_step_gate_changes_nothing_without_a_bias_step() -> None:
    """No fault: the gated filter never runs fast, its log is the ungated one exactly."""
    gated, estimator = _bias_step_run(0.03, 0.0)
    plain, _ = _bias_step_run(None, 0.0)
    assert not estimator.bias_step
    np.testing.assert_array_equal(gated["meas_phi"], plain["meas_phi"])
    np.testing.assert_array_equal(gated["tau_r"], plain["tau_r"])


# --- an actuator that delivers less torque than commanded ------------------------------------


class WeakActuator(FaultyPlant):
    """Wraps a plant; wheel ``wheel`` delivers half its torque from ``start`` in [s] on."""

    def __init__(self, inner, wheel: int, start: float = 0.0, gain: float = 0.5) -> None:
        super().__init__(inner, lambda observation, k: observation)
        self.gain = np.ones(2)
        self.gain[wheel] = gain
        self.start = start

    def step(self, tau, duration, pushes=()):
        """Step the inner plant with the torques the motors deliver."""
        gain = self.gain if self.inner.time >= self.start - 1e-12 else np.ones(2)
        return super().step(np.asarray(tau) * gain, duration, pushes)


def _station_keeping(monkeypatch, health: bool, plant_of, sensing=None, tuning=None):
    """Run station keeping (DMD-MPC, its pushes) with ActuatorHealth outermost or not.

    ``tuning``: the scenario's tuning overrides. Returns the run's log and the
    ActuatorHealth's (e_r, e_l) per tick ((0, 2) without).
    """
    import functools

    import twip.scenarios
    from twip.scenario_build import wrap_run_controller
    from twip.scenarios import SCENARIOS, run_scenario

    monkeypatch.setattr(twip.scenarios, "wrap_run_controller",
                        functools.partial(wrap_run_controller, actuator_health=health))
    scenario = SCENARIOS["station-keeping"]
    if sensing:
        scenario = scenario.replace(sensing=sensing)
    if tuning:
        scenario = scenario.replace(tuning=tuning)
    trace = []

    def record(loop, k):
        if health:
            trace.append(np.array(loop.controller.effectiveness))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run = run_scenario(scenario, plant=plant_of(scenario.build_params()),
                           observers=[record])
    return run.log, np.array(trace).reshape(-1, 2)


def _recovered(log) -> bool:
    """Standing at the end of the run: |φ| < 0.05 rad and |v| < 0.15 m/s over 19.75-20 s.

    The healthy robot: 0.02 rad and 0.06-0.07 m/s there. (A robot with a weak motor
    recovers from each push more slowly: with the complementary filter it still rolls
    at 0.74 m/s 1.75 s after the last 120 N push, the healthy one at 0.08 m/s.)
    """
    window = (log["t"] >= 19.75) & (log["t"] < 20.0)
    return bool(np.count_nonzero(window) and np.max(np.abs(log["phi"][window])) < 0.05
                and np.max(np.abs(log["v"][window])) < 0.15)


@pytest.mark.parametrize(("wheel", "sensing"), [(0, None), (1, None),
                                                (0, {"estimator": "complementary"})])
def test_a_half_torque_actuator_is_estimated_and_compensated(monkeypatch, wheel, sensing) -> None:
    """One motor at 50 %: the DMD-MPC falls in station keeping without the estimate, stands with it.

    Without it the right wheel's fault ends the run at 6.07 s, the left's at 5.18 s. The
    estimate reads the weak wheel within 0.05 of 0.5 and the other at exactly 1; the MPC
    is told the weak wheel's limit and the command is divided by the estimate. (With the
    complementary filter the left wheel's fault still ends the run, at 10.37 s: see
    docs/robustness.md, Faults.) Measured with (19)'s feedback unbounded
    (``feedback_lean_limit = inf``), as it was designed; with the default bound the
    offset-free design stands on the weak motor even without the estimate (checked last).
    """
    def weak(params):
        return WeakActuator(TWIPPlant(params, method="RK45-compiled"), wheel)

    unbounded = {"feedback_lean_limit": math.inf}
    plain, _ = _station_keeping(monkeypatch, False, weak, sensing, unbounded)
    assert plain.fell and plain.fall_time < 7.0
    log, effectiveness = _station_keeping(monkeypatch, True, weak, sensing, unbounded)
    assert not log.fell and log.error is None and _recovered(log)
    assert effectiveness[-1, wheel] == pytest.approx(0.5, abs=0.05)
    assert np.all(effectiveness[:, 1 - wheel] == 1.0)
    assert np.all(np.abs(log["applied_tau_r" if wheel == 0 else "applied_tau_l"])
                  <= 0.5 * PARAMS.max_torque + 1e-9)  # the plant's torque, logged as it acted
    bounded, _ = _station_keeping(monkeypatch, False, weak, sensing)
    assert not bounded.fell and _recovered(bounded)


@pytest.mark.parametrize("sensing", [None, {"estimator": "complementary"}])
def test_the_actuator_estimate_does_not_trigger_in_station_keeping(monkeypatch, sensing) -> None:
    """No fault: the estimate stays within its dead band; the run is the one without it exactly.

    Station keeping's six 120 N pushes (off-centre: yaw moments) and the 25 N push.
    """
    from twip.actuator_health import ActuatorHealth

    def nominal(params):
        return TWIPPlant(params, method="RK45-compiled")

    plain, _ = _station_keeping(monkeypatch, False, nominal, sensing)
    log, effectiveness = _station_keeping(monkeypatch, True, nominal, sensing)
    dead_band = ActuatorHealth.for_robot(DMDMPC(PARAMS), PARAMS).dead_band
    assert not log.fell and np.min(effectiveness) > 1.0 - dead_band
    np.testing.assert_array_equal(log["tau_r"], plain["tau_r"])
    np.testing.assert_array_equal(log["tau_l"], plain["tau_l"])
