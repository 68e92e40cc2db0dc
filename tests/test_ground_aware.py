"""Slip and lift-off from the sensors, and the control that holds while a wheel slides."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.compensation import DisturbanceObserver
from twip.estimation import WheelRadiusEstimator
from twip.exceptions import ParameterError
from twip.ground_aware import (
    GroundAwareController,
    GroundAwareEstimator,
    SlipDetector,
    build_ground_sensing,
    find_wrapped,
    normal_load,
)
from twip.model import STATE_SIZE
from twip.params import RobotParams
from twip.sensors import SensorSettings
from twip.simulation import Observation

DT = 0.01


def _drive(detector: SlipDetector, accelerations, encoder_speeds, yaw_rates=None):
    """Feed the detector; return the sliding flags (ticks, 2)."""
    flags = []
    for k, (a, enc) in enumerate(zip(accelerations, encoder_speeds, strict=True)):
        yaw = 0.0 if yaw_rates is None else yaw_rates[k]
        flags.append(detector.update(a, yaw, np.asarray(enc), DT).copy())
    return np.array(flags)


def test_rolling_wheels_never_slide() -> None:
    """Encoders that follow the IMU's acceleration (with a turn) are never flagged."""
    p = RobotParams()
    rng = np.random.default_rng(0)
    t = np.arange(400) * DT
    accel = 2.0 * np.sin(3.0 * t) + 0.05 * rng.standard_normal(t.size)
    speed = np.cumsum(accel) * DT
    yaw = 0.5 * np.sin(t)
    half = 0.5 * p.wheel_distance * yaw
    enc = np.column_stack([speed + half, speed - half]) + 0.02 * rng.standard_normal((t.size, 2))
    detector = SlipDetector(p)
    flags = _drive(detector, accel, enc, yaw)
    assert not flags.any()
    assert detector.events == 0 and detector.sliding_ticks == 0


def test_one_wheel_spinning_is_flagged_and_released() -> None:
    """A right wheel spinning 1 m/s faster than the body slides; the left one carries."""
    p = RobotParams()
    detector = SlipDetector(p, hold=0.1)
    n = 100
    accel = np.zeros(n)
    enc = np.zeros((n, 2))
    enc[30:50, 0] = 1.0  # the right wheel spins for 0.2 s, the body does not move
    flags = _drive(detector, accel, enc)
    assert not flags[:30].any()
    assert flags[30:50, 0].all() and not flags[30:50, 1].any()
    # held for `hold` after it grips again, then released
    assert flags[50:59, 0].all()
    assert not flags[62:, 0].any()
    assert detector.events == 1


def test_single_support_reads_one_gripping_wheel() -> None:
    p = RobotParams()
    detector = SlipDetector(p)
    detector.update(0.0, 0.0, np.array([1.0, 0.0]), DT)
    assert detector.single_support and detector.any_sliding
    detector.update(0.0, 0.0, np.array([1.0, 1.0]), DT)
    assert not detector.single_support and detector.any_sliding


def test_a_long_slide_rebases_on_the_encoders() -> None:
    """Both wheels off by 0.5 m/s for longer than max_slide: the IMU's speed is re-based."""
    p = RobotParams()
    detector = SlipDetector(p, max_slide=0.3, hold=0.0)
    flags = _drive(detector, np.zeros(80), np.full((80, 2), 0.5))
    assert flags[0].all()
    assert not flags[40:].any()
    assert detector.axle_speed == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("field,value", [("slip_speed", 0.0), ("time_constant", -1.0),
                                         ("hold", math.nan), ("max_slide", 0.0)])
def test_bad_settings_are_refused(field: str, value: float) -> None:
    with pytest.raises(ParameterError, match=field):
        SlipDetector(RobotParams(), **{field: value})


def test_normal_load_at_rest_and_spinning() -> None:
    """At rest the weight; a pitch rate ω at φ = 0 lifts m_b L ω² off the wheels."""
    p = RobotParams()
    assert normal_load(p, 0.0, 0.0, 0.0) == pytest.approx(p.total_mass * p.gravity)
    omega = 2.0
    expected = p.total_mass * p.gravity - p.body_mass * p.axle_to_com * omega**2
    assert normal_load(p, 0.0, omega, 0.0) == pytest.approx(expected)
    # a push lifting by 10 N takes 10 N off the wheels
    assert normal_load(p, 0.0, 0.0, 0.0, vertical_force=10.0) == pytest.approx(
        p.total_mass * p.gravity - 10.0)


def test_frozen_wheel_radius_estimate_holds() -> None:
    """While frozen, a slide's encoder jump does not move the radius estimate."""
    est = WheelRadiusEstimator(0.1)
    for k in range(200):  # excite it: the encoders read 1.2 x the IMU
        a = math.sin(0.2 * k)
        est.update(a, 1.2 * 0.1 * (1 - math.cos(0.2 * k)) / 0.2 / DT * DT, DT)
    before = est.ratio
    est.frozen = True
    for k in range(50):
        est.update(0.0, 5.0 * k, DT)  # a wheel spinning up, the body still
    assert est.ratio == before


class _Recorder:
    """A controller that records what it sees and returns fixed torques."""

    control_period = DT
    name = "recorder"

    def __init__(self, tau) -> None:
        self.tau = np.asarray(tau, dtype=np.float64)
        self.disturbances: list[tuple[float, float]] = []

    def reset(self) -> None:
        pass

    def set_disturbance(self, force: float, torque: float) -> None:
        self.disturbances.append((force, torque))

    def control(self, observation, reference):
        return self.tau.copy()

    @property
    def info(self):
        return None


class _Sensing:
    def __init__(self, params: RobotParams) -> None:
        self.ground = SlipDetector(params)
        self.load = normal_load(params, 0.0, 0.0, 0.0)
        self.wheel_radius = params.wheel_radius


def _observation(t: float, speed: float = 0.0) -> Observation:
    state = np.zeros(STATE_SIZE)
    state[7] = state[8] = speed
    return Observation(time=t, state=state)


def test_controller_holds_the_observer_and_limits_a_sliding_wheel() -> None:
    p = RobotParams()
    inner = _Recorder([10.0, 10.0])
    observer = DisturbanceObserver(inner, p)
    sensing = _Sensing(p)
    ctrl = GroundAwareController(observer, sensing, p, hold_observer=True)
    assert find_wrapped(ctrl, DisturbanceObserver) is observer
    ctrl.control(_observation(0.0), None)
    # the right wheel spins backward against the IMU (slip < 0) under a torque that
    # feeds it (tau > 0 on the body is -tau on the wheel): limited to mu n R
    sensing.ground.update(0.0, 0.0, np.array([-1.0, 0.0]), DT)
    observer.force = 7.0
    tau = ctrl.control(_observation(DT, speed=-50.0), None)
    assert observer.frozen
    assert observer.force == 7.0  # the huge residual did not reach the estimate
    grip = p.friction_coefficient * 0.5 * sensing.load * p.wheel_radius
    assert grip < 10.0
    # one wheel carries: the yaw loop holds (mean torque), then traction limits the right
    assert tau[0] == pytest.approx(grip) and tau[1] == pytest.approx(10.0)
    assert ctrl.yaw_held_ticks == 1 and ctrl.traction_ticks == 1
    # gripping again: nothing held, torques passed through
    for _ in range(30):
        sensing.ground.update(0.0, 0.0, np.array([0.0, 0.0]), DT)
    tau = ctrl.control(_observation(0.3), None)
    assert not observer.frozen
    np.testing.assert_array_equal(tau, [10.0, 10.0])


def test_a_torque_that_works_against_the_slide_is_kept() -> None:
    p = RobotParams()
    sensing = _Sensing(p)
    ctrl = GroundAwareController(_Recorder([-10.0, -10.0]), sensing, p)
    sensing.ground.update(0.0, 0.0, np.array([-1.0, -1.0]), DT)
    np.testing.assert_array_equal(ctrl.control(_observation(0.0), None), [-10.0, -10.0])


def test_controller_needs_a_detector() -> None:
    with pytest.raises(ParameterError, match="sensing"):
        GroundAwareController(_Recorder([0.0, 0.0]), object(), RobotParams())


def test_estimator_sees_no_slip_on_the_rolling_plant() -> None:
    """On the built-in plant (it cannot slide) the study's first push is no slide."""
    from twip import robustness
    from twip.closed_loop import run_closed_loop

    task = robustness.STUDY_TASK.replace(duration=4.0)
    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 0, "builtin", task=task)
    assert isinstance(setup.sensing, GroundAwareEstimator)
    assert isinstance(setup.controller, GroundAwareController)
    log = run_closed_loop(setup.plant, setup.controller, setup.reference, task.duration,
                          pushes=setup.pushes, initial_state=task.initial_state(),
                          **setup.options)
    assert not log.fell
    assert setup.sensing.ground.sliding_ticks == 0
    assert setup.sensing.summary()["slip_events"] == 0
    assert setup.controller.held_ticks == 0 and setup.controller.yaw_held_ticks == 0


def test_build_ground_sensing_refuses_the_true_state() -> None:
    with pytest.raises(ParameterError, match="estimator"):
        build_ground_sensing(SensorSettings(), RobotParams(), RobotParams())


def test_the_observer_is_rolled_back_to_before_the_slide() -> None:
    """On a slide's first tick the estimate of `rollback` ticks before comes back, held."""
    p = RobotParams()
    observer = DisturbanceObserver(_Recorder([0.0, 0.0]), p)
    sensing = _Sensing(p)
    ctrl = GroundAwareController(observer, sensing, p, hold_observer=True, rollback=2)
    for k, force in enumerate([1.0, 2.0, 3.0]):
        observer.force = force
        ctrl.control(_observation(k * DT), None)
    sensing.ground.update(0.0, 0.0, np.array([-1.0, -1.0]), DT)  # both wheels slide
    observer.force = 30.0  # what the slide's first ticks put in
    ctrl.control(_observation(3 * DT), None)
    assert observer.frozen and observer.force == 2.0
    ctrl.control(_observation(4 * DT), None)
    assert observer.force == 2.0


def test_the_plan_knows_the_grip_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    """With grip_in_plan the MPC plans within mu n R per wheel (its QP's torque bounds)."""
    from twip import robustness
    from twip.closed_loop import run_closed_loop

    for name, value in (("grip_in_plan", True), ("grip_limit", True), ("cone_in_plan", False),
                        ("cone_split", "equal")):
        monkeypatch.setitem(robustness.GROUND_SETTINGS, name, value)

    task = robustness.STUDY_TASK.replace(duration=0.05)
    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 1, "builtin", task=task)
    ctrl = setup.controller
    assert ctrl.grip_in_plan and ctrl._plan is not None
    run_closed_loop(setup.plant, ctrl, setup.reference, task.duration, pushes=(),
                    initial_state=task.initial_state(), **setup.options)
    nominal = task.build_params()
    grip = nominal.friction_coefficient * 0.5 * setup.sensing.load * setup.sensing.wheel_radius
    assert grip < nominal.max_torque
    plan = ctrl._plan
    qp = plan.qp
    nf = qp.free_count
    # the last tick's limit: the grip of that tick's load (the loop measures once more
    # after the last control, so today's estimate is a step further)
    assert plan.limit == pytest.approx(grip, rel=0.02)
    # in the MPC's units: over the radius ratio the correction applied the tick before
    # (the early estimate moves by under 1 % a tick)
    assert plan.bound == plan.limit / plan.ratio
    assert abs(plan.ratio - plan.scale.ratio) < 0.01
    np.testing.assert_array_equal(qp.upper[0:qp.size:nf], plan.bound)
    np.testing.assert_array_equal(qp.lower[1:qp.size:nf], -plan.bound)
    assert np.all(qp.upper[2:qp.size:nf] == np.inf)  # the load split is left free


@pytest.mark.parametrize("option,value", [("grip_margin", 0.0), ("rollback", -1)])
def test_bad_controller_settings_are_refused(option: str, value: float) -> None:
    with pytest.raises(ParameterError, match=option):
        GroundAwareController(_Recorder([0.0, 0.0]), _Sensing(RobotParams()), RobotParams(),
                              **{option: value})


def test_the_grip_margin_scales_the_limit() -> None:
    p = RobotParams()
    sensing = _Sensing(p)
    one = GroundAwareController(_Recorder([12.0, -12.0]), sensing, p, grip_limit=True)
    two = GroundAwareController(_Recorder([12.0, -12.0]), sensing, p, grip_limit=True,
                                grip_margin=1.5)
    grip = p.friction_coefficient * 0.5 * sensing.load * p.wheel_radius
    np.testing.assert_allclose(one.control(_observation(0.0), None), [grip, -grip])
    np.testing.assert_allclose(two.control(_observation(0.0), None),
                               np.clip([12.0, -12.0], -1.5 * grip, 1.5 * grip))
    assert one.grip_ticks == two.grip_ticks == 1
