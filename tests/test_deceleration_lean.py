"""The bound of (19)'s feedback as a deceleration, and the observer's time constant.

`twip.tuning.lean_per_deceleration` (κ: tan φ = κ a/g at a steady acceleration a) is
checked against the robot's own nonlinear model; `twip.tuning.feedback_lean_limit`
gives every robot whose κ exceeds the paper's the lean that asks for the paper's
braking, and every other robot the paper's 0.1 rad; the observer's τ_d follows T/T_p
only below the paper's 0.5 s.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings

import numpy as np
import pytest

from twip.model import TWIPModel
from twip.params import RobotParams
from twip.tuning import (
    FEEDBACK_LEAN_CEILING,
    FEEDBACK_LEAN_LIMIT,
    PAPER_OBSERVER_TIME_CONSTANT,
    default_tuning,
    feedback_lean_limit,
    lean_per_deceleration,
    motor_force_ratio,
)
from twip.zoo import generate_family

PAPER = RobotParams()
#: A short body on big, heavy wheels (κ ≈ 5), a slim pendulum (κ < κ_p), a tiny robot.
BIG_WHEELS = RobotParams(body_mass=30.0, wheel_mass=4.0, axle_to_com=0.06, wheel_radius=0.16,
                         wheel_inertia=0.05, wheel_diametral_inertia=0.026,
                         body_inertia_xx=0.1, body_inertia_yy=0.05, body_inertia_zz=0.08)
SLIM = RobotParams(axle_to_com=0.8, wheel_radius=0.05)
SMALL = RobotParams(body_mass=1.0, axle_to_com=0.08, wheel_radius=0.03, max_torque=0.3)


def _steady_lean(params: RobotParams, acceleration: float) -> float:
    """The lean at which the model accelerates at ``acceleration`` [m/s²] with φ̈ = 0.

    At rest (all rates 0), with equal torques τ on both motors: φ̈ and v̇ are affine in
    τ for a fixed lean; τ is chosen so that φ̈ = 0, and the lean by bisection so that
    v̇ = R θ̈ equals the acceleration.
    """
    model = TWIPModel(params)
    R = params.wheel_radius

    def speed_rate(phi: float) -> float:
        q, dq = np.array([phi, 0.0, 0.0]), np.zeros(3)
        at0 = model.accelerations(q, dq, np.zeros(2))
        at1 = model.accelerations(q, dq, np.ones(2))
        tau = -at0[0] / (at1[0] - at0[0])  # φ̈ = 0
        qdd = at0 + tau * (at1 - at0)
        return R * 0.5 * (qdd[1] + qdd[2])

    low, high = 0.0, 0.5
    assert speed_rate(low) < acceleration < speed_rate(high)
    for _ in range(80):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if speed_rate(middle) < acceleration else (low, middle)
    return 0.5 * (low + high)


@pytest.mark.parametrize("params", [PAPER, BIG_WHEELS, SLIM, SMALL],
                         ids=["paper", "big-wheels", "slim", "small"])
def test_the_lean_per_deceleration_is_the_models(params: RobotParams) -> None:
    """The full nonlinear model's steady lean: tan φ = (a/g)(1 + (κ − 1)/cos φ), κ for small φ."""
    g, kappa = params.gravity, lean_per_deceleration(params)
    for fraction in (0.002, 0.01, 0.02):
        lean = _steady_lean(params, fraction * g)
        assert math.tan(lean) / fraction == pytest.approx(1.0 + (kappa - 1.0) / math.cos(lean),
                                                          rel=1e-6)
    assert math.tan(_steady_lean(params, 1e-4 * g)) / 1e-4 == pytest.approx(kappa, rel=1e-5)


def test_the_paper_robot_and_slimmer_ones_keep_the_papers_bound_exactly() -> None:
    """κ ≤ κ_p and motors no stronger: B is 0.1 rad bit for bit; the paper's κ is 1.30."""
    assert lean_per_deceleration(PAPER) == pytest.approx(1.3013, abs=1e-4)
    assert feedback_lean_limit(PAPER) == FEEDBACK_LEAN_LIMIT
    slim = dataclasses.replace(SLIM, max_torque=5.0)  # c_F 1.02 against the paper's 1.22
    assert lean_per_deceleration(slim) < lean_per_deceleration(PAPER)
    assert motor_force_ratio(slim) < motor_force_ratio(PAPER)
    assert feedback_lean_limit(slim) == FEEDBACK_LEAN_LIMIT
    assert default_tuning(PAPER).feedback_lean_limit == FEEDBACK_LEAN_LIMIT


def test_stronger_motors_may_brake_harder_in_proportion() -> None:
    """The braking per motor force is the paper's: tan B = max(κ/κ_p, 1) max(c_F/c_F,p, 1) tan B_p.

    c_F = 2τ_max/(R m g), the motors' ground force at stall in weights. SLIM (κ < κ_p,
    c_F 2.45) may ask for twice the paper's braking; doubling a robot's motors doubles
    tan B; weaker motors never lower it.
    """
    assert motor_force_ratio(PAPER) == pytest.approx(
        2 * PAPER.max_torque / (PAPER.wheel_radius * PAPER.total_mass * PAPER.gravity))
    strength = motor_force_ratio(SLIM) / motor_force_ratio(PAPER)
    assert strength == pytest.approx(2.0)
    assert math.tan(feedback_lean_limit(SLIM)) == pytest.approx(
        strength * math.tan(FEEDBACK_LEAN_LIMIT), rel=1e-12)
    stronger = dataclasses.replace(BIG_WHEELS, max_torque=BIG_WHEELS.max_torque * 8.0)
    assert motor_force_ratio(stronger) > motor_force_ratio(PAPER) > motor_force_ratio(BIG_WHEELS)
    kappa = lean_per_deceleration(BIG_WHEELS) / lean_per_deceleration(PAPER)
    assert math.tan(feedback_lean_limit(stronger)) == pytest.approx(
        kappa * motor_force_ratio(stronger) / motor_force_ratio(PAPER)
        * math.tan(FEEDBACK_LEAN_LIMIT), rel=1e-12)
    assert feedback_lean_limit(stronger) > feedback_lean_limit(BIG_WHEELS)


def test_a_robot_that_leans_more_per_deceleration_gets_the_papers_braking() -> None:
    """The braking g tan B / κ that the bounded feedback may ask for is the paper's."""
    braking_p = math.tan(FEEDBACK_LEAN_LIMIT) / lean_per_deceleration(PAPER)
    for params in (BIG_WHEELS, SMALL):
        kappa = lean_per_deceleration(params)
        assert kappa > 3.0
        limit = feedback_lean_limit(params)
        assert FEEDBACK_LEAN_LIMIT < limit < 0.5 * math.pi
        assert math.tan(limit) / kappa == pytest.approx(braking_p, rel=1e-12)
        assert default_tuning(params).feedback_lean_limit == limit


def test_the_bound_is_continuous_and_grows_with_the_wheels() -> None:
    """Heavier wheels (larger R, m_w, I_w) give a larger κ and never a smaller bound."""
    limits = []
    for radius in np.linspace(0.05, 0.3, 26):  # motors just under the paper's c_F
        params = RobotParams(wheel_radius=float(radius), max_torque=119.9 * float(radius))
        limits.append(feedback_lean_limit(params))
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(limits))
    assert min(limits) == FEEDBACK_LEAN_LIMIT < max(limits)
    steps = np.diff(limits)
    assert np.max(steps) < 0.02  # no jump where κ passes κ_p
    # just above the paper's κ the bound is just above 0.1 rad
    nudged = RobotParams(wheel_radius=0.1 + 1e-6)
    assert lean_per_deceleration(nudged) > lean_per_deceleration(PAPER)
    assert 0.0 < feedback_lean_limit(nudged) - FEEDBACK_LEAN_LIMIT < 1e-5


def test_the_zoo_robots_get_their_bound_from_their_wheels() -> None:
    """The family's short robots on big wheels or strong motors get up to 0.61 rad, the rest 0.1."""
    bounds = {r.name: feedback_lean_limit(r.params) for r in generate_family()}
    assert bounds["zoo-13"] == pytest.approx(0.61, abs=0.01)  # κ 5.0, c_F 2.2
    assert bounds["zoo-02"] == pytest.approx(0.28, abs=0.01)  # κ 3.7, c_F 1.0
    assert bounds["zoo-20"] == pytest.approx(FEEDBACK_LEAN_LIMIT, abs=1e-3)  # κ ≈ κ_p, weak
    assert all(FEEDBACK_LEAN_LIMIT <= b < FEEDBACK_LEAN_CEILING for b in bounds.values())


def test_the_observer_time_constant_is_never_longer_than_the_papers() -> None:
    """τ_d = 0.5 s × min(T/T_p, 1): shorter on a smaller robot, 0.5 s on a taller one."""
    assert default_tuning(PAPER).observer_time_constant == PAPER_OBSERVER_TIME_CONSTANT
    small = default_tuning(SMALL)
    time = math.sqrt(SMALL.axle_to_com / PAPER.axle_to_com)
    assert small.observer_time_constant == pytest.approx(PAPER_OBSERVER_TIME_CONSTANT * time)
    assert small.lean_handoff_time_constant == pytest.approx(small.observer_time_constant)
    tall = default_tuning(SLIM)
    assert tall.observer_time_constant == PAPER_OBSERVER_TIME_CONSTANT
    assert tall.lean_handoff_time_constant > PAPER_OBSERVER_TIME_CONSTANT  # a time, × T/T_p
    assert default_tuning(SLIM, {"observer_time_constant": 0.8}).observer_time_constant == 0.8


def test_the_former_rule_is_two_overrides_away() -> None:
    """[tuning] feedback_lean_limit = 0.1 and τ_d = 0.5 s · T/T_p give the previous tuning.

    Everything else of the tuning is the derived one's, and the two values reach the
    settings the controller and the observer are built from.
    """
    for params in (BIG_WHEELS, SLIM, SMALL):
        time = math.sqrt(params.axle_to_com / PAPER.axle_to_com)
        former = default_tuning(params, {"feedback_lean_limit": FEEDBACK_LEAN_LIMIT,
                                         "observer_time_constant": 0.5 * time})
        now = dataclasses.asdict(default_tuning(params))
        differ = {k for k, v in dataclasses.asdict(former).items() if v != now[k]}
        assert differ <= {"feedback_lean_limit", "observer_time_constant"}
        assert former.mpc_settings()["feedback_lean_limit"] == FEEDBACK_LEAN_LIMIT
        assert former.observer_settings()["time_constant"] == pytest.approx(0.5 * time)


def test_the_bound_stops_at_its_ceiling_with_a_warning() -> None:
    """A tiny body on heavy wheels (κ ≈ 180 κ_p) gets 0.9 rad and a warning, not 1.5 rad.

    An override of the bound is taken as it is, with no warning.
    """
    extreme = RobotParams(body_mass=0.2, axle_to_com=0.02, wheel_radius=0.15)
    assert lean_per_deceleration(extreme) > 100 * lean_per_deceleration(PAPER)
    with pytest.warns(UserWarning, match="feedback lean bound"):
        assert feedback_lean_limit(extreme) == FEEDBACK_LEAN_CEILING
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert default_tuning(extreme, {"feedback_lean_limit": 0.3}).feedback_lean_limit == 0.3
    assert all(feedback_lean_limit(r.params) < FEEDBACK_LEAN_CEILING for r in generate_family())
