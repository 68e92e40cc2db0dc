"""The bound on (19)'s feedback follows the body, up to its reach C (feedback_lean_reach)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.exceptions import ParameterError
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.horizon import (
    BODY_LEAN,
    BODY_LEAN_FILTER,
    FEEDBACK_REACH,
    body_lean_coefficient,
    fill_body_reference,
    pitch_settings,
)
from twip.params import RobotParams
from twip.references import command_reference_horizon
from twip.tuning import (
    BODY_LEAN_TIME,
    BODY_LEAN_TIME_CONSTANT,
    FEEDBACK_LEAN_REACH,
    FEEDBACK_REACH_MOTOR_SHARE,
    Tuning,
    default_tuning,
    feedback_lean_reach,
    lean_per_deceleration,
    motor_force_ratio,
)

PARAMS = RobotParams()
L = PARAMS.axle_to_com
B = 0.1
#: The one-sided rule (no duration split).
ONE_SIDED = {"feedback_lean_time_constant": None}


def column(pitch: np.ndarray, ds_b: float, phi: float) -> np.ndarray:
    """The pitch column (19) writes, the robot at s_b = 0 moving at ``ds_b``, leaning ``phi``."""
    x_ref = command_reference_horizon(0.0, 0.0, 6, 0.1, com_height=L)
    elapsed = 0.1 * np.arange(6)
    return fill_body_reference(np.empty_like(x_ref), x_ref, 0.0, ds_b, elapsed, pitch, phi)[:, 3]


def settings(reach: float | None, offset: float) -> np.ndarray:
    """The settings with the bound B, the offset, and the measured pitch itself as body lean."""
    pitch = pitch_settings(MPCConfig(feedback_lean_reach=reach, body_lean_time_constant=None,
                                     **ONE_SIDED), PARAMS)
    assert pitch[BODY_LEAN_FILTER] == 1.0
    pitch[5], pitch[6] = offset, B
    return pitch


@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_the_bound_is_b_ahead_of_the_body_up_to_the_reach(sign) -> None:
    """Feedback the offset's way: bounded at B past the body's own lean, within [B, C].

    The robot runs fast the way that makes (19) lean further than the offset (so the
    feedback binds); the body's lean φ is moved past the offset, in the feedback's
    direction, by 0 (bound B), 0.15 rad (B + 0.15) and 0.5 rad (capped at C = 0.3),
    and held back behind it (bound B). Both signs: the rule is mirror-symmetric.
    """
    offset, reach = sign * 0.2, 0.3
    pitch = settings(reach, offset)
    ds_b = sign * -5.0  # (19)'s speed term then leans the offset's way, far past B
    for past, bound in ((0.0, B), (0.15, B + 0.15), (0.5, reach), (-0.2, B)):
        np.testing.assert_allclose(column(pitch, ds_b, offset + sign * past),
                                   offset + sign * bound, rtol=0, atol=1e-15)


def test_feedback_against_the_offset_and_small_feedback_are_untouched() -> None:
    """Against the offset the feedback is (19)'s own whatever the body's lean."""
    reach = settings(0.3, 0.2)
    fixed = settings(None, 0.2)
    for phi in (-0.6, 0.0, 0.2, 0.7):
        np.testing.assert_array_equal(column(reach, 5.0, phi), column(fixed, 5.0, phi))
        np.testing.assert_array_equal(column(reach, -0.05, phi), column(fixed, -0.05, phi))


@pytest.mark.parametrize("reach", [None, 0.0, 0.05, B])
def test_a_reach_at_most_b_gives_the_one_sided_bound_bit_for_bit(reach) -> None:
    """C unset, 0 or ≤ B: the bound does not follow the body (the rule before it)."""
    for offset in (-0.3, 0.0, 0.25):
        for phi in (-0.8, -0.1, 0.0, 0.4):
            for ds_b in (-4.0, 0.3, 4.0):
                np.testing.assert_array_equal(
                    column(settings(reach, offset), ds_b, phi),
                    column(settings(None, offset), ds_b, 0.0))


def test_an_infinite_reach_follows_the_body_without_a_cap() -> None:
    pitch = settings(math.inf, -0.2)
    np.testing.assert_allclose(column(pitch, 8.0, -1.0), -1.0 - B, rtol=0, atol=1e-15)


def test_the_body_lean_is_the_pitch_low_passed_once_a_tick() -> None:
    """φ̄ steps by γ = 1 − exp(−h/τ_φ) toward the measured pitch on every call."""
    pitch = pitch_settings(MPCConfig(**ONE_SIDED), PARAMS)
    gamma = -math.expm1(-0.01 / BODY_LEAN_TIME_CONSTANT)
    assert pitch[BODY_LEAN_FILTER] == pytest.approx(gamma, rel=1e-15)
    assert body_lean_coefficient(object()) == 1.0  # a config without the field: φ itself
    pitch[5], pitch[6] = 0.2, B
    for n in range(1, 30):
        column(pitch, -5.0, 0.5)
        assert pitch[BODY_LEAN] == pytest.approx(0.5 * (1.0 - (1.0 - gamma) ** n), rel=1e-12)
    off = settings(None, 0.2)
    column(off, -5.0, 0.5)
    assert off[BODY_LEAN] == 0.0  # without a reach the lean is not tracked


def test_a_swing_through_the_bound_is_not_followed_a_held_lean_is() -> None:
    """Through DMDMPC.step: a swing past φ_d is not followed, a held lean is.

    A pitch 0.2 rad past φ_d for one tick leaves the bound at B; held for 10 τ_φ the
    bound has come to B + 0.2 (the controller's own low-pass).
    """
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    ctrl = DMDMPC(PARAMS, MPCConfig(feedback_lean_limit=B, feedback_lean_reach=0.5,
                                    **ONE_SIDED))
    ctrl.set_disturbance(-30.0, 2.0)  # leans forward (+) against a backward push
    offset = float(ctrl._pitch_settings[5])
    ticks = int(10 * BODY_LEAN_TIME_CONSTANT / 0.01)
    leans = []
    for _ in range(ticks):
        ctrl.step([offset + 0.2, 0.0, 0.0], [0.0, 0.0, 0.0], far)  # body 0.2 past it
        leans.append(ctrl.last.pitch_reference[0] - offset)
    assert leans[0] == pytest.approx(B)
    assert leans[-1] == pytest.approx(B + 0.2, abs=1e-4 + 0.2 * math.exp(-10))
    assert np.all(np.diff(leans) >= -1e-12)  # it follows monotonically
    ctrl.reset()
    assert ctrl._pitch_settings[BODY_LEAN] == 0.0


@pytest.mark.parametrize("fused", [False, True])
def test_a_failed_tick_steps_the_body_lean_once(fused) -> None:
    """A compiled tick that fails is re-run by the template path: φ̄ still steps once."""
    import warnings

    from twip.compensation import DisturbanceObserver

    ref = command_reference_horizon(0.0, 0.0, 6, 0.1, com_height=L)
    ctrl = DMDMPC(PARAMS, MPCConfig(**ONE_SIDED))
    if fused:
        DisturbanceObserver(ctrl, PARAMS)  # fuses its update into the controller's tick
    ctrl.set_disturbance(-30.0, 0.0)
    solve = ctrl._tick_solve

    def failing(*arguments):  # the compiled call's result with a failed status
        return (3, *solve(*arguments)[1:])

    ctrl._tick_solve = failing
    pitch = ctrl._pitch_settings
    gamma, before = pitch[BODY_LEAN_FILTER], pitch[BODY_LEAN]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ctrl.step(np.array([0.2, 0.0, 0.0]), np.zeros(3), ref)
    assert pitch[BODY_LEAN] == pytest.approx(before + gamma * (0.2 - before), rel=1e-15)


def test_the_reach_is_validated() -> None:
    for bad in (-0.1, math.nan, True, "0.3"):
        with pytest.raises(ParameterError, match="feedback_lean_reach"):
            MPCConfig(feedback_lean_reach=bad)
    assert MPCConfig(feedback_lean_reach=0).feedback_lean_reach is None
    assert MPCConfig(feedback_lean_reach=1).feedback_lean_reach == 1.0
    assert pitch_settings(MPCConfig(feedback_lean_reach=None), PARAMS)[FEEDBACK_REACH] == 0.0
    with pytest.raises(ParameterError, match="feedback_lean_reach"):
        default_tuning(PARAMS, {"feedback_lean_reach": -1.0})


def test_the_rule_brakes_with_a_share_of_the_motors() -> None:
    """Tan C = σ κ c_F: the paper's robot 0.446 rad, the default of MPCConfig and Tuning.

    A lean C brakes at g tan C / κ, which is σ of the motors' ground force at stall
    (2 τ_max / R = c_F m g): checked against that force directly.
    """
    for params in (PARAMS, RobotParams(axle_to_com=0.8, max_torque=4.0),
                   RobotParams(body_mass=1.0, axle_to_com=0.08, wheel_radius=0.03,
                               max_torque=0.3)):
        reach = feedback_lean_reach(params)
        braking = params.gravity * math.tan(reach) / lean_per_deceleration(params)
        stall = 2.0 * params.max_torque / params.wheel_radius / params.total_mass
        assert braking == pytest.approx(FEEDBACK_REACH_MOTOR_SHARE * stall, rel=1e-12)
        assert default_tuning(params).feedback_lean_reach == reach
        assert default_tuning(params).mpc_settings()["feedback_lean_reach"] == reach
    assert FEEDBACK_LEAN_REACH == feedback_lean_reach(PARAMS)
    assert FEEDBACK_LEAN_REACH == pytest.approx(0.4455, abs=1e-4)
    assert MPCConfig().feedback_lean_reach == Tuning().feedback_lean_reach == FEEDBACK_LEAN_REACH
    assert motor_force_ratio(PARAMS) == pytest.approx(1.2232, abs=1e-4)
    off = default_tuning(PARAMS, {"feedback_lean_reach": 0.0})
    assert off.mpc_settings()["feedback_lean_reach"] is None


def test_the_body_lean_time_is_half_the_robots_time() -> None:
    for params in (PARAMS, RobotParams(axle_to_com=0.2), RobotParams(axle_to_com=0.9)):
        T = math.sqrt(params.axle_to_com / params.gravity)
        assert default_tuning(params).body_lean_time_constant == pytest.approx(
            BODY_LEAN_TIME * T, rel=1e-15)
    assert MPCConfig().body_lean_time_constant == BODY_LEAN_TIME_CONSTANT
    assert MPCConfig(body_lean_time_constant=0).body_lean_time_constant is None
    for bad in (-0.1, math.inf, math.nan, True):
        with pytest.raises(ParameterError, match="body_lean_time_constant"):
            MPCConfig(body_lean_time_constant=bad)
