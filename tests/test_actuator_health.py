"""The actuator-effectiveness estimate: settings, the weaker wheel, void windows, MPC limits."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from twip.actuator_health import (
    RESIDUAL_SIGMA_RATIO,
    TIME_CONSTANT_RATIO,
    ActuatorHealth,
    find_torque_bounds,
    update_torque_bounds,
)
from twip.closed_loop import run_closed_loop
from twip.controllers import build_controller
from twip.controllers.wholebody_mpc import WholeBodyMPC
from twip.disturbances import Push
from twip.exceptions import ParameterError
from twip.mpc import DMDMPC
from twip.params import RobotParams
from twip.references import CommandReference, command_reference_horizon
from twip.simulation import Observation, TWIPPlant, make_state
from twip.tuning import default_tuning

PARAMS = RobotParams()
L = PARAMS.axle_to_com


class WeakActuator:
    """Wraps a plant; wheel j delivers ``gain[j]`` of its torque from ``start`` in [s] on.

    ``slip`` in [m/s], if given, is reported as both wheels' slip speed.
    """

    def __init__(self, inner, gain, start: float = 0.0, slip: float | None = None) -> None:
        self.inner, self.gain, self.start, self.slip = inner, np.asarray(gain), start, slip
        self.params = inner.params

    @property
    def time(self) -> float:
        """The inner plant's time in [s]."""
        return self.inner.time

    def reset(self, state, time=0.0):
        """Reset the inner plant."""
        return self._report(self.inner.reset(state, time))

    def step(self, tau, duration, pushes=()):
        """Step the inner plant with the torques it delivers."""
        gain = self.gain if self.inner.time >= self.start - 1e-12 else np.ones(2)
        return self._report(self.inner.step(np.asarray(tau) * gain, duration, pushes))

    def _report(self, observation):
        if self.slip is None:
            return observation
        return Observation(observation.time, observation.state, observation.ground,
                           np.full(2, self.slip), observation.applied_torque,
                           observation.contact)

    def observe(self):
        """Observe the inner plant."""
        return self._report(self.inner.observe())


def _lqr_run(plant, health: ActuatorHealth, duration: float = 3.0):
    """The LQR in ``health`` from 0.1 rad, a 120 N push at 1 s; returns the log."""
    push = Push((120.0, 0.0, 0.0), (0.0, 0.0, 2.0 * L), 1.0, 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return run_closed_loop(plant, health, CommandReference.for_robot(PARAMS), duration,
                               pushes=(push,), initial_state=make_state(0.1))


@pytest.mark.parametrize(("setting", "value", "match"), [
    ("time_constant", 0.0, "time_constant = 0.0 is invalid"),
    ("residual_sigma", math.nan, "residual_sigma = nan is invalid"),
    ("window", -0.1, "window = -0.1 is invalid"),
    ("min_effectiveness", 1.0, r"min_effectiveness = 1.0 is invalid: expected .* \(0, 1\)"),
    ("dead_band", 1.0, "dead_band = 1.0 is invalid"),
    ("delay", -0.01, "delay = -0.01 is invalid: expected a delay >= 0 s"),
])
def test_invalid_settings_raise(setting, value, match) -> None:
    """Each bad setting raises ParameterError naming it, the value and what is expected."""
    with pytest.raises(ParameterError, match=match):
        ActuatorHealth.for_robot(build_controller("lqr", PARAMS), PARAMS, **{setting: value})


def test_settings_follow_the_robots_scales() -> None:
    """σ_y scales with τ_max, τ_e with the observer's τ_d, the window is the MPC's Δt."""
    big = PARAMS.replace(max_torque=2.0 * PARAMS.max_torque)
    for params in (PARAMS, big):
        health = ActuatorHealth.for_robot(build_controller("lqr", params), params)
        tuning = default_tuning(params)
        assert health.residual_sigma == pytest.approx(RESIDUAL_SIGMA_RATIO * params.max_torque)
        assert health.time_constant == pytest.approx(
            TIME_CONSTANT_RATIO * tuning.observer_time_constant)
        assert health.window == tuning.sampling_period and health.delay == 0.0


@pytest.mark.parametrize("wheel", [0, 1])
def test_the_weaker_wheel_is_found_and_the_other_kept_at_one(wheel: int) -> None:
    """Wheel ``wheel`` at 50 %: estimated within 0.05 of 0.5, the other exactly 1 (no fall)."""
    gain = np.ones(2)
    gain[wheel] = 0.5
    health = ActuatorHealth.for_robot(build_controller("lqr", PARAMS), PARAMS,
                                      compensate=False)
    log = _lqr_run(WeakActuator(TWIPPlant(PARAMS, method="RK45-compiled"), gain), health)
    assert not log.fell and health.updates > 10
    assert health.effectiveness[wheel] == pytest.approx(0.5, abs=0.05)
    assert health.effectiveness[1 - wheel] == 1.0
    np.testing.assert_array_equal(health.applied_effectiveness, [1.0, 1.0])  # only estimated


def test_healthy_wheels_read_one_and_slipping_windows_are_void() -> None:
    """No fault: both wheels read within the dead band. A reported slip voids every window."""
    plant = TWIPPlant(PARAMS, method="RK45-compiled")
    health = ActuatorHealth.for_robot(build_controller("lqr", PARAMS), PARAMS)
    _lqr_run(plant, health)
    assert np.all(health.effectiveness > 1.0 - health.dead_band)
    slipping = WeakActuator(TWIPPlant(PARAMS, method="RK45-compiled"), (0.5, 1.0),
                            slip=2.0 * PARAMS.wheel_radius)
    health = ActuatorHealth.for_robot(build_controller("lqr", PARAMS), PARAMS)
    _lqr_run(slipping, health)
    assert health.updates == 0 and health.skipped > 0
    np.testing.assert_array_equal(health.effectiveness, [1.0, 1.0])


@pytest.mark.parametrize("kind", ["dmd-mpc", "wholebody-mpc"])
def test_the_mpc_is_told_each_wheels_limit(kind: str) -> None:
    """A limit written for one wheel binds its planned torque; writing τ_max restores the QP."""
    ctrl = DMDMPC(PARAMS) if kind == "dmd-mpc" else WholeBodyMPC(PARAMS)
    bounds = find_torque_bounds(ctrl)
    assert bounds is not None and find_torque_bounds(build_controller("lqr", PARAMS)) is None
    torques = np.concatenate([bounds.right, bounds.left])
    lower, upper = bounds.lower[torques].copy(), bounds.upper[torques].copy()
    rest = command_reference_horizon(0.0, 0.0, ctrl.config.horizon, 0.1, com_height=L)
    tilt = (np.array([0.3, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    free = ctrl.step(*tilt, rest)
    assert np.all(np.abs(free) > 6.5)  # the tilt asks for more than 6 N·m on both wheels
    update_torque_bounds(bounds, np.array([6.0, PARAMS.max_torque]))
    ctrl.reset()
    limited = ctrl.step(*tilt, rest)
    assert abs(limited[0]) <= 6.0 + 1e-6 < abs(limited[1])
    update_torque_bounds(bounds, np.full(2, PARAMS.max_torque))
    np.testing.assert_array_equal(bounds.lower[torques], lower)
    np.testing.assert_array_equal(bounds.upper[torques], upper)
    np.testing.assert_array_equal(upper, PARAMS.max_torque)
