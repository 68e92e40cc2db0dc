"""The bound on the feedback part of (19) around the disturbance lean (feedback_lean_limit)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.exceptions import ConfigError, ParameterError
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.controller import equilibrium_lean
from twip.mpc.horizon import feedback_lean_bound, fill_body_reference, pitch_settings
from twip.params import RobotParams
from twip.references import command_reference_horizon
from twip.tuning import FEEDBACK_LEAN_LIMIT, default_tuning, read_tuning_overrides

PARAMS = RobotParams()
L = PARAMS.axle_to_com
#: The former rule: the one-sided bound around φ_d, no duration split.
ONE_SIDED = {"feedback_lean_time_constant": None}


def reference_of(pitch: np.ndarray, s_b: float, ds_b: float,
                 speed: float = 0.4) -> np.ndarray:
    """The pitch column (19) writes for a moving reference at ``speed`` [m/s]."""
    x_ref = command_reference_horizon(speed, 0.0, 6, 0.1, com_height=L)
    elapsed = 0.1 * np.arange(6)
    return fill_body_reference(np.empty_like(x_ref), x_ref, s_b, ds_b, elapsed, pitch, 0.0)[:, 3]


def printed_19(pitch: np.ndarray, s_b: float, ds_b: float, speed: float = 0.4) -> np.ndarray:
    """(19) with its lean offset, summed as before the bound existed: φ_d + k_p e + k_d e_v."""
    x_ref = command_reference_horizon(speed, 0.0, 6, 0.1, com_height=L)
    elapsed, out = 0.1 * np.arange(6), []
    for k in range(6):
        error = x_ref[k, 0] - s_b - ds_b * elapsed[k]
        out.append(pitch[5] + pitch[1] * error + pitch[2] * (x_ref[k, 4] - ds_b))
    return np.array(out)


@pytest.mark.parametrize("ds_b", [-3.0, -0.2, 0.0, 0.7, 4.0])
def test_an_infinite_bound_gives_19_as_before_bit_for_bit(ds_b) -> None:
    """B = inf: the same sum in the same order, so the same floats, with a lean offset too."""
    pitch = pitch_settings(MPCConfig(**ONE_SIDED), PARAMS)
    assert pitch[6] == math.inf
    pitch[5] = 0.2345678  # a lean offset: (a + b) + c and a + (b + c) would round apart
    np.testing.assert_array_equal(reference_of(pitch, 0.03, ds_b), printed_19(pitch, 0.03, ds_b))


@pytest.mark.parametrize("offset", [-0.4, 0.0, 0.3])
def test_the_bound_clips_only_the_feedback_that_adds_to_the_offset(offset) -> None:
    """Feedback leaning further the offset's way is bounded to B; against it, it is free.

    So φ_ref stays within φ_d ± B on the offset's side however fast the robot goes,
    while the feedback that brakes against a stale offset (the push has ended) is (19)'s
    own; small feedback is untouched.
    """
    pitch = pitch_settings(MPCConfig(**ONE_SIDED), PARAMS)
    pitch[5], pitch[6] = offset, 0.1
    for ds_b in (-5.0, 5.0):
        column = reference_of(pitch, 0.0, ds_b)
        unbounded = printed_19(pitch, 0.0, ds_b)
        feedback = unbounded - offset
        assert np.all(np.abs(feedback) > 0.1)  # large enough to bind
        if feedback[0] * offset >= 0.0:  # the offset's way (or no offset): bounded
            np.testing.assert_allclose(column, offset + np.sign(feedback) * 0.1,
                                       rtol=0, atol=1e-15)
        else:  # against the offset: (19) as printed
            np.testing.assert_allclose(column, unbounded, rtol=0, atol=1e-15)
    calm = reference_of(pitch, 0.0, 0.39, speed=0.4)  # feedback k_d × 0.01 + k_p e: small
    np.testing.assert_allclose(calm, printed_19(pitch, 0.0, 0.39, speed=0.4), rtol=0, atol=1e-15)


def test_the_lean_limit_still_clips_the_total() -> None:
    """pitch_reference_limit clips φ_d + the bounded feedback, as it clipped (19) before."""
    pitch = pitch_settings(MPCConfig(pitch_reference_limit=0.25, **ONE_SIDED), PARAMS)
    pitch[5], pitch[6] = 0.2, 0.1
    column = reference_of(pitch, 0.0, -5.0)  # feedback +: 0.2 + 0.1 beyond 0.25
    np.testing.assert_allclose(column, 0.25, rtol=0, atol=0)


def test_the_plain_design_keeps_19_unbounded() -> None:
    """A DMD-MPC never given a wrench has B = inf: the plain design's (19) is the paper's."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    ctrl = DMDMPC(PARAMS)
    assert ctrl.config.feedback_lean_limit == FEEDBACK_LEAN_LIMIT < math.inf
    ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert ctrl.last.pitch_reference[0] == pytest.approx(0.3 * 2.0)  # 0.6 rad, not bounded


def test_a_wrench_bounds_the_feedback_around_its_lean() -> None:
    """After set_disturbance the lean is φ_d ± B: the steady lean from φ_d, the rest bounded."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    for limit in (0.05, 0.1, 0.3):
        ctrl = DMDMPC(PARAMS, MPCConfig(feedback_lean_limit=limit, **ONE_SIDED))
        ctrl.set_disturbance(-30.0, 2.0)
        lean = equilibrium_lean(PARAMS, -30.0, 2.0)
        assert lean > 0.05  # a push backward: the robot leans forward against it
        ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
        np.testing.assert_allclose(ctrl.last.pitch_reference, lean + limit, rtol=0, atol=1e-12)
    unbounded = DMDMPC(PARAMS, MPCConfig(feedback_lean_limit=None))
    unbounded.set_disturbance(-30.0, 2.0)
    unbounded.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert unbounded.last.pitch_reference[0] == pytest.approx(
        equilibrium_lean(PARAMS, -30.0, 2.0) + 0.3 * 2.0)


def test_without_the_disturbance_lean_nothing_is_bounded() -> None:
    """disturbance_lean = false: no lean offset, so (19) keeps its feedback unbounded."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    ctrl = DMDMPC(PARAMS, MPCConfig(disturbance_lean=False))
    ctrl.set_disturbance(-30.0, 2.0)
    ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert ctrl.last.pitch_reference[0] == pytest.approx(0.3 * 2.0)


def test_the_bound_is_validated() -> None:
    for bad in (0.0, -0.1, math.nan, True, "0.1"):
        with pytest.raises(ParameterError, match="feedback_lean_limit"):
            MPCConfig(feedback_lean_limit=bad)
    assert MPCConfig(feedback_lean_limit=1).feedback_lean_limit == 1.0
    assert feedback_lean_bound(MPCConfig(feedback_lean_limit=math.inf)) == math.inf
    assert feedback_lean_bound(MPCConfig(feedback_lean_limit=None)) == math.inf
    assert feedback_lean_bound(object()) == math.inf  # a config without the field


def test_the_tuning_gives_the_bound_by_the_robots_lean_per_deceleration(tmp_path) -> None:
    """The paper's robot and a slimmer one get 0.1 rad; a robot on heavy wheels more.

    (The rule itself is tested in tests/test_deceleration_lean.py.)
    """
    small = RobotParams(body_mass=1.0, axle_to_com=0.08, wheel_radius=0.03, max_torque=0.3)
    slim = RobotParams(axle_to_com=0.8)  # κ below the paper's
    assert default_tuning(PARAMS).feedback_lean_limit == FEEDBACK_LEAN_LIMIT
    assert default_tuning(slim).feedback_lean_limit == FEEDBACK_LEAN_LIMIT
    assert default_tuning(small).feedback_lean_limit > 2.0 * FEEDBACK_LEAN_LIMIT
    assert default_tuning(small).mpc_settings()["feedback_lean_limit"] == (
        default_tuning(small).feedback_lean_limit)
    assert default_tuning(small, {"feedback_lean_limit": 0.2}).feedback_lean_limit == 0.2
    assert default_tuning(small, {"feedback_lean_limit": math.inf}).feedback_lean_limit == (
        math.inf)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ParameterError, match="feedback_lean_limit"):
            default_tuning(small, {"feedback_lean_limit": bad})
    robot = tmp_path / "robot.toml"
    robot.write_text("[tuning]\nfeedback_lean_limit = 0.2  # rad\n")
    assert read_tuning_overrides(robot) == {"feedback_lean_limit": 0.2}
    robot.write_text("[tuning]\nfeedback_lean_limit = inf\n")
    assert read_tuning_overrides(robot) == {"feedback_lean_limit": math.inf}


def test_an_unbounded_limit_is_written_as_toml_inf(tmp_path) -> None:
    """write_tuning_values writes inf as TOML's inf, read back as the same float."""
    from twip.tuning_toml import format_value, write_tuning_values

    assert format_value(math.inf) == "inf"
    for bad in (-math.inf, math.nan):
        with pytest.raises(ConfigError, match="finite number or inf"):
            format_value(bad)
    robot = tmp_path / "robot.toml"
    robot.write_text("[robot]\nbody_mass = 18.0\n")
    write_tuning_values(robot, {"feedback_lean_limit": math.inf})
    assert read_tuning_overrides(robot) == {"feedback_lean_limit": math.inf}
