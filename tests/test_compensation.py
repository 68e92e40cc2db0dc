"""Tests of the actuation delay, the latency compensation and the disturbance observer."""

from itertools import pairwise

import numpy as np
import pytest

from twip.closed_loop import run_closed_loop
from twip.compensation import DisturbanceObserver, LatencyCompensator, predict_state
from twip.controllers import build_controller
from twip.disturbances import Push
from twip.exceptions import ParameterError
from twip.model import TWIPModel
from twip.params import RobotParams
from twip.references import CommandReference
from twip.robustness import DelayedPlant
from twip.simulation import TWIPPlant, make_state

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())

PERIOD = 0.01


def _plant():
    return TWIPPlant(method="RK45-compiled", rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("delay", [0.0, 0.003, 0.01, 0.025])
def test_actuation_delay_is_exact(delay):
    """A delayed plant equals the plant stepped by hand with each torque from t + d."""
    torques = [np.array([np.sin(k), np.cos(2 * k)]) for k in range(12)]
    delayed = DelayedPlant(_plant(), delay)
    delayed.reset(make_state(0.05))
    by_hand = _plant()
    by_hand.reset(make_state(0.05))
    schedule = [(k * PERIOD + delay, u) for k, u in enumerate(torques)]
    for k, u in enumerate(torques):
        observation = delayed.step(u, PERIOD)
        t0, t1 = k * PERIOD, (k + 1) * PERIOD
        edges = [t0, *(t for t, _ in schedule if t0 + 1e-12 < t < t1 - 1e-12), t1]
        for a, b in pairwise(edges):
            active = [v for t, v in schedule if t <= a + 1e-12]
            by_hand.step(active[-1] if active else np.zeros(2), b - a)
        assert np.allclose(observation.state, by_hand.observe().state, rtol=0, atol=1e-12)


def test_one_tick_delay_is_the_previous_command():
    """A delay of one period applies at each tick exactly the previous tick's command."""
    torques = [np.array([0.5 * k, -0.2 * k]) for k in range(6)]
    delayed = DelayedPlant(_plant(), PERIOD)
    delayed.reset(make_state(0.02))
    plain = _plant()
    plain.reset(make_state(0.02))
    previous = np.zeros(2)
    for u in torques:
        a = delayed.step(u, PERIOD)
        b = plain.step(previous, PERIOD)
        previous = u
        assert np.allclose(a.state, b.state, rtol=0, atol=1e-12)
        assert np.allclose(a.applied_torque, b.applied_torque)


def test_loop_actuation_delay_is_exact():
    """The loop's own actuation_delay (when it has one) equals the delayed plant."""
    import inspect

    if "actuation_delay" not in inspect.signature(run_closed_loop).parameters:
        pytest.skip("run_closed_loop has no actuation_delay yet")
    params = RobotParams()
    logs = []
    for plant, options in ((DelayedPlant(_plant(), 0.004), {}),
                           (_plant(), {"actuation_delay": 0.004})):
        logs.append(run_closed_loop(plant, build_controller("lqr", params),
                                    STILL, 1.0, initial_state=make_state(0.1),
                                    **options))
    assert np.allclose(logs[0]["phi"], logs[1]["phi"], rtol=0, atol=1e-9)


def test_prediction_matches_the_delayed_plant():
    """With the exact model, the compensator's prediction is the true state at t + d."""
    delay = 0.02
    plant = DelayedPlant(_plant(), delay)
    model = TWIPModel(RobotParams())
    plant.reset(make_state(0.05))
    commands = []
    for k in range(5):
        u = np.array([0.3 * k, 0.1])
        commands.append((k * PERIOD + delay, u))
        observation = plant.step(u, PERIOD)
    t = observation.time
    predicted = predict_state(model, observation.state, t, t + delay, commands)
    for _ in range(2):
        observation = plant.step(np.zeros(2), PERIOD)
    assert observation.time == pytest.approx(t + delay)
    assert np.allclose(predicted, observation.state, atol=1e-6)


def test_compensation_restores_the_undelayed_loop():
    """With a 30 ms delay and compensation, the run is the undelayed one shifted by 30 ms.

    Before the first command acts the robot falls freely for d; from then on, with an
    exact prediction, each torque is the one the undelayed controller would give at the
    time it acts, so the run from x0 equals the undelayed run from x(d), d later.
    """
    params = RobotParams()
    delay, ticks = 0.03, 3
    x0 = make_state(0.1)
    x_d = predict_state(TWIPModel(params), x0, 0.0, delay, [])

    def run(initial, delay, compensate):
        controller = build_controller("lqr", params)
        if compensate:
            controller = LatencyCompensator(controller, params, actuation_delay=delay)
        plant = DelayedPlant(TWIPPlant(params, method="RK45-compiled", rtol=1e-10,
                                       atol=1e-12), delay)
        return run_closed_loop(plant, controller, STILL, 2.0,
                               initial_state=initial)["phi"]

    ideal = run(x_d, 0.0, False)
    compensated = run(x0, delay, True)
    plain = run(x0, delay, False)
    n = len(ideal) - ticks
    assert np.allclose(compensated[ticks:], ideal[:n], rtol=0, atol=1e-5)
    assert np.max(np.abs(plain[ticks:] - ideal[:n])) > 1e-3


def test_disturbance_observer_finds_a_constant_force():
    """Under a constant 20 N push at the CoM the observer's force estimate converges to it."""
    params = RobotParams()
    push = (Push(force=(20.0, 0.0, 0.0), point=(0.0, 0.0, params.axle_to_com), start=0.0,
                 duration=10.0),)
    observer = DisturbanceObserver(build_controller("lqr", params), params, time_constant=0.2)
    run_closed_loop(TWIPPlant(params, method="RK45-compiled"), observer, STILL,
                    3.0, pushes=push, initial_state=make_state(0.0))
    assert observer.force == pytest.approx(20.0, rel=0.02)
    assert abs(observer.torque) < 0.2


def test_negative_delays_raise():
    """Negative delays raise ParameterError."""
    with pytest.raises(ParameterError, match="actuation_delay"):
        DelayedPlant(_plant(), -0.01)
    with pytest.raises(ParameterError, match="measurement_latency"):
        LatencyCompensator(build_controller("lqr", RobotParams()), RobotParams(),
                           measurement_latency=-1.0)
