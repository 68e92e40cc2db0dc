"""Tests of the model-error defences: wheel radius online, its correction, mass-matrix terms.

The wheel-radius estimate (:class:`twip.estimation.WheelRadiusEstimator`), its correction at
the controller's boundary, and the observer's mass-matrix corrections.
"""

import math

import numpy as np
import pytest

from twip.closed_loop import run_closed_loop
from twip.compensation import DisturbanceObserver, WheelRadiusCorrection
from twip.controllers import build_controller
from twip.disturbances import Push
from twip.estimation import SensorEstimator, WheelRadiusEstimator
from twip.exceptions import ParameterError
from twip.model import State
from twip.params import RobotParams
from twip.references import CommandReference
from twip.sensors import SensorSettings
from twip.simulation import Observation, TWIPPlant, make_state

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())

DT = 0.01


def _speed_profile(t):
    """An axle speed in [m/s] with push-like bumps and a slow drift."""
    bumps = sum(a * np.exp(-((t - c) / 0.25) ** 2) for a, c in ((0.6, 1.0), (-0.8, 3.0),
                                                                   (0.5, 5.5), (-0.4, 8.0)))
    return bumps + 0.1 * np.sin(0.3 * t)


def _feed(estimator, ratio, *, excite=True, seed=0):
    """Feed synthetic IMU and encoder signals of a wheel ``ratio`` × nominal; return ρ̂."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 10.0, DT)
    v = _speed_profile(t) if excite else np.full_like(t, 0.3)
    R = ratio * estimator.nominal_radius
    resolution = 2 * math.pi / 2048
    # true wheel angle [rad] (trapezoidal: the encoder rate is then the tick's mean)
    angle = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / R) * DT])
    counts = np.floor(angle / resolution + 0.5) * resolution
    rate = np.diff(counts, prepend=counts[0]) / DT         # finite-difference encoder rate
    accel = np.diff(v, prepend=v[0]) / DT                  # mean acceleration over the tick
    accel = accel + 0.09 * rng.standard_normal(t.size) + 0.05 * np.sin(0.2 * t)  # noise, leak
    for a, w in zip(accel, rate, strict=True):
        estimator.update(float(a), estimator.nominal_radius * float(w), DT)
    return estimator.ratio


class _SpeedRecorder:
    """Sensing wrapper: records the true axle speed and the estimator's odometry speed."""

    def __init__(self, sensing, plant_radius):
        self.sensing, self.radius, self.true, self.estimated = sensing, plant_radius, [], []

    def reset(self, observation):
        self.sensing.reset(observation)

    def measure(self, observation):
        out = self.sensing.measure(observation)
        s, e = observation.state, out.state
        self.true.append(0.5 * self.radius * (s[State.DTHETA_R] + s[State.DTHETA_L]))
        self.estimated.append(0.5 * self.sensing.wheel_radius
                              * (e[State.DTHETA_R] + e[State.DTHETA_L]))
        return out


@pytest.mark.parametrize("ratio", [0.8, 0.9, 1.0, 1.2])
def test_wheel_radius_estimate_finds_the_ratio(ratio):
    """The IMU's and the encoders' accelerations give the radius ratio to 1 %.

    With a weak prior: the default's pull towards 1 is 1-2 % on these four small bumps,
    0.2 % after the study's pushes.
    """
    estimator = WheelRadiusEstimator(0.1, prior=0.05)
    assert _feed(estimator, ratio) == pytest.approx(ratio, rel=0.01)
    assert estimator.radius == pytest.approx(0.1 * ratio, rel=0.01)


def test_wheel_radius_estimate_holds_without_excitation():
    """At constant speed (nothing to compare) the estimate stays near its prior, 1."""
    estimator = WheelRadiusEstimator(0.1)
    assert _feed(estimator, 0.8, excite=False) == pytest.approx(1.0, abs=0.05)
    estimator.reset()
    assert estimator.ratio == 1.0


def test_wheel_radius_estimator_rejects_bad_settings():
    """Non-positive time constants, a fast >= slow band and bad bounds raise ParameterError."""
    with pytest.raises(ParameterError, match="fast"):
        WheelRadiusEstimator(0.1, fast=1.0, slow=0.5)
    with pytest.raises(ParameterError, match="memory"):
        WheelRadiusEstimator(0.1, memory=0.0)
    with pytest.raises(ParameterError, match="bounds"):
        WheelRadiusEstimator(0.1, bounds=(1.1, 2.0))


def test_sensor_estimator_learns_the_plant_wheel_radius():
    """In the loop, with sensors only, the estimate reaches the plant's radius.

    The odometry's speed then follows the true speed better than at the nominal radius.
    """
    nominal = RobotParams()
    plant_params = nominal.replace(wheel_radius=0.85 * nominal.wheel_radius)
    push = (Push(force=(80.0, 0.0, 0.0), point=(0.0, 0.0, 2 * nominal.axle_to_com),
                 start=1.0, duration=0.1),)
    errors = {}
    for estimate in (False, True):
        sensing = SensorEstimator(SensorSettings(estimator="complementary"), plant_params,
                                  nominal, estimate_wheel_radius=estimate)
        recorder = _SpeedRecorder(sensing, plant_params.wheel_radius)
        run_closed_loop(TWIPPlant(plant_params, method="RK45-compiled"),
                        build_controller("lqr", nominal), STILL, 4.0,
                        pushes=push, initial_state=make_state(0.1), sensing=recorder)
        late = slice(len(recorder.true) // 2, None)
        errors[estimate] = float(np.sqrt(np.mean(np.square(
            np.subtract(recorder.estimated, recorder.true)[late]))))
        if estimate:
            assert sensing.wheel_radius == pytest.approx(plant_params.wheel_radius, rel=0.02)
        else:
            assert sensing.wheel_radius == nominal.wheel_radius
    assert errors[True] < 0.5 * errors[False]


class _Stub:
    """A controller that records what it sees and returns fixed torques."""

    control_period = DT
    params = RobotParams()

    def __init__(self):
        self.seen = []

    def reset(self):
        self.seen = []

    def control(self, observation, reference):
        del reference
        self.seen.append(observation.state.copy())
        return np.array([1.0, -2.0])


def test_wheel_radius_correction_scales_angles_rates_and_torques():
    """The controller sees R_0·θ' = R·θ (angles and rates × R/R_0); its torques × R/R_0."""
    stub = _Stub()

    class _Source:
        wheel_radius = 0.08

    wrapper = WheelRadiusCorrection(stub, 0.1, _Source())
    state = make_state(0.05)
    state[[State.THETA_R, State.THETA_L, State.DTHETA_R, State.DTHETA_L]] = (1.0, 2.0, 3.0, 4.0)
    tau = wrapper.control(Observation(time=0.0, state=state), STILL)
    seen = stub.seen[-1]
    entries = [State.THETA_R, State.THETA_L, State.DTHETA_R, State.DTHETA_L]
    assert np.allclose(0.1 * seen[entries], 0.08 * state[entries])
    others = [i for i in range(len(state)) if i not in entries]
    assert np.array_equal(seen[others], state[others])
    assert np.allclose(tau, [0.8, -1.6])
    # a number is a fixed radius; the attribute is read every tick
    assert np.allclose(WheelRadiusCorrection(_Stub(), 0.1, 0.1).control(
        Observation(time=0.0, state=state), STILL), [1.0, -2.0])
    with pytest.raises(ParameterError, match="radius"):
        WheelRadiusCorrection(_Stub(), 0.1, "big")
    with pytest.raises(ParameterError, match="nominal_radius"):
        WheelRadiusCorrection(_Stub(), 0.0, 0.1)


def test_inertia_correction_still_finds_a_constant_force():
    """With the mass-matrix corrections the observer still converges to a constant push."""
    params = RobotParams()
    push = (Push(force=(20.0, 0.0, 0.0), point=(0.0, 0.0, params.axle_to_com), start=0.0,
                 duration=10.0),)
    observer = DisturbanceObserver(build_controller("lqr", params), params, time_constant=0.2,
                                   inertia_correction=True)
    run_closed_loop(TWIPPlant(params, method="RK45-compiled"), observer, STILL,
                    3.0, pushes=push, initial_state=make_state(0.0))
    assert observer.force == pytest.approx(20.0, rel=0.03)
    assert abs(observer.torque) < 0.5


def test_inertia_correction_keeps_the_offset_free_loop_stable():
    """A plant with a 20 % higher CoM and a 20 % lighter body holds a constant push.

    The plain observer reads the robot's own acceleration as a push, and the lean target
    drives it into an oscillation at > 1 m/s; with the mass-matrix corrections it holds
    the push still. (With (19)'s feedback unbounded, ``feedback_lean_limit = inf``, as the
    corrections were designed; the default bound keeps the uncorrected oscillation to
    about 0.67 m/s.)
    """
    nominal = RobotParams()
    plant_params = nominal.replace(body_mass=0.8 * nominal.body_mass,
                                   axle_to_com=1.2 * nominal.axle_to_com)
    top = (0.0, 0.0, 2 * plant_params.axle_to_com)
    pushes = (Push(force=(120.0, 0.0, 0.0), point=top, start=1.0, duration=0.1),
              Push(force=(25.0, 0.0, 0.0), point=top, start=4.0, duration=3.0))
    speeds = {}
    for correct in (False, True):
        observer = DisturbanceObserver(
            build_controller("dmd-mpc", nominal, {"feedback_lean_limit": math.inf}), nominal,
            inertia_correction=correct)
        log = run_closed_loop(TWIPPlant(plant_params, method="RK45-compiled"), observer,
                              CommandReference.for_robot(nominal), 7.0,
                              pushes=pushes, initial_state=make_state(0.1))
        assert not log.fell
        v = 0.5 * plant_params.wheel_radius * (log["dtheta_r"] + log["dtheta_l"])
        speeds[correct] = float(np.max(np.abs(v[log["t"] > 6.0])))
    assert speeds[False] > 1.0
    assert speeds[True] < 0.1


def test_observer_rejects_bad_noise_settings():
    """A residual σ that is not three positive numbers raises ParameterError."""
    params = RobotParams()
    with pytest.raises(ParameterError, match="residual_sigma"):
        DisturbanceObserver(build_controller("lqr", params), params, inertia_correction=True,
                            residual_sigma=(1.0, 2.0))
    with pytest.raises(ParameterError, match="correction_sigma"):
        DisturbanceObserver(build_controller("lqr", params), params, correction_sigma=-1.0)


def test_observer_predicts_with_the_torques_that_acted():
    """With a known actuation delay the observer's prediction uses the delayed torques.

    Exact model, no disturbance, 10 ms delay: the delay-aware observer estimates ~0 through
    the release transient; told nothing of the delay it reads the torque's change as a
    wrench.
    """
    from twip.compensation import LatencyCompensator
    from twip.robustness import DelayedPlant

    params = RobotParams()
    peaks = {}
    for delay in (0.0, 0.01):
        inner = LatencyCompensator(build_controller("lqr", params), params, actuation_delay=0.01)
        observer = DisturbanceObserver(inner, params, inertia_correction=True, delay=delay)
        forces = []

        class _Probe:
            def reset(self, observation):
                del observation

            def measure(self, observation):
                forces.append(abs(observer.force))  # noqa: B023 - read within this loop
                return observation

        run_closed_loop(DelayedPlant(TWIPPlant(params, method="RK45-compiled"), 0.01),
                        observer, STILL, 2.0, initial_state=make_state(0.1),
                        sensing=_Probe())
        peaks[delay] = max(forces)
    assert peaks[0.01] < 0.5
    assert peaks[0.0] > 5 * peaks[0.01]
    with pytest.raises(ParameterError, match="delay"):
        DisturbanceObserver(build_controller("lqr", params), params, delay=-0.01)
