"""The robot's mass from its momentum balance (`twip.load_estimate`) and its use in the cone."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twip import Push, RobotParams, TWIPPlant, make_state
from twip.closed_loop import run_closed_loop
from twip.compensation import LatencyCompensator
from twip.controllers import LQRController
from twip.exceptions import ParameterError
from twip.ground_aware import (
    GroundAwareController,
    SlipDetector,
    build_ground_sensing,
    normal_load,
)
from twip.load_estimate import LoadEstimate
from twip.model import STATE_SIZE
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC
from twip.references import CommandReference
from twip.sensors import SensorSettings
from twip.simulation import Observation

NOMINAL = RobotParams()
#: A robot 15 % lighter in the body, 10 % in the wheels, its CoM 10 % lower than the model's.
LIGHT = dataclasses.replace(NOMINAL, body_mass=0.85 * NOMINAL.body_mass,
                            wheel_mass=0.9 * NOMINAL.wheel_mass,
                            axle_to_com=0.9 * NOMINAL.axle_to_com)
LIGHT_MASS = LIGHT.body_mass + 2.0 * LIGHT.wheel_mass
PUSH_TIMES = (1.5, 3.0, 4.5)


@pytest.fixture(scope="module")
def light_log():
    """The light robot on the built-in plant, released at 0.1 rad and pushed three times."""
    pushes = [Push(force=(sign * 100.0, 0.0, 0.0), point=(0.0, 0.0, 2.0 * LIGHT.axle_to_com),
                   start=t, duration=0.1) for t, sign in zip(PUSH_TIMES, (1, -1, 1), strict=True)]
    reference = CommandReference.for_robot(LIGHT)
    return run_closed_loop(TWIPPlant(LIGHT), LQRController(LIGHT), reference, 6.0,
                           pushes=pushes, initial_state=make_state(0.1))


def _replay(log, estimate: LoadEstimate, *, speed_error: float = 0.0) -> list[float]:
    """Feed the log's true state and applied torques; return M̂ after each tick."""
    R = LIGHT.wheel_radius
    masses = []
    for k, t in enumerate(log["t"]):
        rates = np.array((log["dtheta_r"][k], log["dtheta_l"][k]))
        speed = 0.5 * R * float(rates.sum()) * (1.0 + speed_error)
        estimate.update(float(t), 0.0, speed, float(log["phi"][k]), float(log["dphi"][k]),
                        rates)
        estimate.command(float(t), np.array((log["applied_tau_r"][k], log["applied_tau_l"][k])))
        masses.append(estimate.mass)
    return masses


def test_the_momentum_balance_finds_the_lighter_robot(light_log) -> None:
    # the model's R, I_w, b and rolling resistance are the plant's: only the masses differ
    model = dataclasses.replace(LIGHT, body_mass=NOMINAL.body_mass,
                                wheel_mass=NOMINAL.wheel_mass, axle_to_com=NOMINAL.axle_to_com)
    estimate = LoadEstimate(model)
    masses = _replay(light_log, estimate)
    nominal_mass = model.body_mass + 2.0 * model.wheel_mass
    assert masses[0] == pytest.approx(nominal_mass)
    assert abs(masses[-1] - LIGHT_MASS) < 0.03 * LIGHT_MASS  # from 15 % off to under 3 %
    assert estimate.moment == pytest.approx(LIGHT.body_mass * LIGHT.axle_to_com, rel=0.1)
    assert estimate.windows >= 5
    # every push's window was left out: the estimate never dips under the truth by the
    # push's impulse (a push of 100 N for 0.1 s taken as ground force lowers M by ~30 %)
    assert estimate.rejected >= len(PUSH_TIMES)
    assert min(masses) > 0.95 * LIGHT_MASS
    # the load handed to the cone at rest is the estimated weight
    assert estimate.load(0.0, 0.0, 0.0) == pytest.approx(estimate.mass * LIGHT.gravity)


def test_without_the_push_gate_the_pushes_corrupt_the_fit(light_log) -> None:
    """The gate is what keeps the pushes out (its share set so high that nothing is flagged)."""
    model = dataclasses.replace(LIGHT, body_mass=NOMINAL.body_mass,
                                wheel_mass=NOMINAL.wheel_mass, axle_to_com=NOMINAL.axle_to_com)
    gated = _replay(light_log, LoadEstimate(model))[-1]
    ungated = _replay(light_log, LoadEstimate(model, push_share=1e6, gate=1e6))[-1]
    assert abs(ungated - LIGHT_MASS) > 2.0 * abs(gated - LIGHT_MASS)


def test_at_rest_nothing_is_learnt() -> None:
    estimate = LoadEstimate(NOMINAL)
    for k in range(300):
        estimate.update(0.01 * k, 0.01, 0.0, 0.0, 0.0, np.zeros(2))
        estimate.command(0.01 * k, np.zeros(2))
    assert estimate.windows == 0
    assert estimate.load(0.0, 0.0, 0.0) == pytest.approx(normal_load(NOMINAL, 0.0, 0.0, 0.0))
    # the lift term is normal_load's with the model's moment
    assert estimate.load(0.2, 1.5, -3.0) == pytest.approx(normal_load(NOMINAL, 0.2, 1.5, -3.0))


def test_the_estimate_stays_within_its_bounds() -> None:
    estimate = LoadEstimate(NOMINAL, bounds=(0.9, 1.1), prior=1.0, gate=1e6, push_share=1e6)
    # a window in which the speed rose by 1 m/s with no torque at all: M would be 0
    for k in range(40):
        estimate.update(0.01 * k, 0.0, 0.05 * k, 0.0, 0.0, np.full(2, 0.5 * k))
        estimate.command(0.01 * k, np.zeros(2))
    assert estimate.windows >= 1
    assert estimate.mass == pytest.approx(0.9 * (NOMINAL.body_mass + 2.0 * NOMINAL.wheel_mass))


def test_the_torque_that_acts_is_the_one_sent_a_lag_before() -> None:
    estimate = LoadEstimate(NOMINAL)
    estimate.command(0.0, np.array((1.0, 2.0)))
    estimate.command(0.01, np.array((3.0, 4.0)))
    estimate.command(0.02, np.array((50.0, -50.0)))  # clipped to the motor's limit
    np.testing.assert_array_equal(estimate._acting(-0.005), np.zeros(2))
    np.testing.assert_array_equal(estimate._acting(0.005), (1.0, 2.0))
    np.testing.assert_array_equal(estimate._acting(0.01), (3.0, 4.0))
    limit = NOMINAL.max_torque
    np.testing.assert_array_equal(estimate._acting(0.05), (limit, -limit))


@pytest.mark.parametrize("field,value", [
    ("window", 0.0), ("probe", -1.0), ("push_share", math.nan), ("noise", math.inf),
    ("relative_noise", -0.1), ("prior", 0.0), ("bounds", (1.2, 1.4)), ("bounds", (0.0, 1.0)),
])
def test_bad_settings_are_refused(field: str, value) -> None:
    with pytest.raises(ParameterError, match=f"load_estimate.{field}"):
        LoadEstimate(NOMINAL, **{field: value})


class _Sensing:
    """A sensing at rest whose own load estimate is half the robot's weight."""

    def __init__(self, params: RobotParams) -> None:
        self.ground = SlipDetector(params)
        self.load = 0.5 * normal_load(params, 0.0, 0.0, 0.0)
        self.wheel_radius = params.wheel_radius
        self.phi = self.dphi = self.ddphi = 0.0
        self.encoder_wheel_rates = np.zeros(2)


def test_the_ground_wrapper_hands_the_estimated_load_to_the_cone() -> None:
    ctrl = DMDMPC(NOMINAL, MPCConfig(friction_load="measured"))
    estimate = LoadEstimate(NOMINAL)
    estimate._theta[0] *= 0.8  # as if it had learnt a robot 20 % lighter
    chain = LatencyCompensator(ctrl, NOMINAL, measurement_latency=0.004, actuation_delay=0.01)
    ground = GroundAwareController(chain, _Sensing(NOMINAL), NOMINAL, cone_in_plan=True,
                                   load_estimate=estimate)
    assert ground.command_lag == pytest.approx(0.014)
    tau = ground.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                         CommandReference.for_robot(NOMINAL))
    mu = NOMINAL.friction_coefficient
    # each wheel's cone is mu n / 2, n from the estimate (not the sensing's half load)
    np.testing.assert_allclose(ctrl.qp.G_friction[:, -1],
                               mu * 0.5 * estimate.mass * NOMINAL.gravity)
    # the torque sent is recorded for the momentum balance
    np.testing.assert_array_equal(estimate._acting(1.0), np.clip(tau, -12.0, 12.0))
    ground.reset()
    assert estimate.mass == pytest.approx(NOMINAL.body_mass + 2.0 * NOMINAL.wheel_mass)
    with pytest.raises(ParameterError, match="load_estimate"):
        GroundAwareController(ctrl, _Sensing(NOMINAL), NOMINAL, load_estimate=object())


@pytest.mark.parametrize("missing", ["phi", "dphi", "ddphi", "encoder_wheel_rates"])
def test_a_sensing_without_what_the_estimate_reads_is_refused_at_construction(missing) -> None:
    ctrl = DMDMPC(NOMINAL, MPCConfig(friction_load="measured"))
    sensing = _Sensing(NOMINAL)
    delattr(sensing, missing)
    with pytest.raises(ParameterError, match=missing):
        GroundAwareController(ctrl, sensing, NOMINAL, cone_in_plan=True,
                              load_estimate=LoadEstimate(NOMINAL))
    # without a load estimate the wrapper reads none of them
    GroundAwareController(ctrl, sensing, NOMINAL, cone_in_plan=True)


def test_the_study_sensing_is_accepted_before_its_first_reset() -> None:
    # its pitch is a property of the estimate, which exists only after the reset: the
    # check must not evaluate it
    sensing = build_ground_sensing(SensorSettings(estimator="complementary"), NOMINAL, NOMINAL)
    ctrl = DMDMPC(NOMINAL, MPCConfig(friction_load="measured"))
    GroundAwareController(ctrl, sensing, NOMINAL, cone_in_plan=True,
                          load_estimate=LoadEstimate(NOMINAL))
