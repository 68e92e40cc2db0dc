"""(19)'s feedback split by duration: a slow part that passes, a fast part bounded by B."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.exceptions import ParameterError
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.horizon import (
    FEEDBACK_FILTER,
    FEEDBACK_LIMIT,
    FEEDBACK_SLOW,
    LEAN_FILTER,
    LEAN_HANDED,
    LEAN_OFFSET,
    LEAN_RELEASE,
    LEAN_RELEASE_RATIO,
    fill_body_reference,
    pitch_settings,
)
from twip.params import RobotParams
from twip.references import command_reference_horizon
from twip.tuning import (
    FEEDBACK_LEAN_TIME_CONSTANT,
    LEAN_HANDOFF_TIME_CONSTANT,
    default_tuning,
)

PARAMS = RobotParams()
L = PARAMS.axle_to_com
X_REF = command_reference_horizon(0.0, 0.0, 6, 0.1, com_height=L)
ELAPSED = 0.1 * np.arange(6)
#: The split on, with the time constant measured in docs/robots.md (off by default).
SPLIT = {"feedback_lean_time_constant": 1.0}


def column(pitch: np.ndarray, s_b: float, ds_b: float) -> np.ndarray:
    """One tick's pitch column (the slow parts of ``pitch`` stepped in place)."""
    return fill_body_reference(np.empty_like(X_REF), X_REF, s_b, ds_b, ELAPSED, pitch, 0.0)[:, 3]


def split_settings(offset: float, limit: float = 0.1, **config: object) -> np.ndarray:
    """The default design's settings after a lean offset is taken (``set_disturbance``)."""
    pitch = pitch_settings(MPCConfig(**{**SPLIT, **config}), PARAMS)  # type: ignore[arg-type]
    pitch[LEAN_OFFSET], pitch[FEEDBACK_LIMIT] = offset, limit
    return pitch


def feedback_of(s_b: float, ds_b: float) -> np.ndarray:
    """(19)'s feedback k_p e + k_d e_v at k = 1..N (the paper's gains, no clipping)."""
    return 0.3 * (X_REF[:, 0] - s_b - ds_b * ELAPSED) + 0.3 * (X_REF[:, 4] - ds_b)


def test_the_split_has_both_low_passes() -> None:
    """With τ_f set: α = 1 − exp(−h/τ_f), β = 1 − exp(−h/τ_h); the default keeps α = 0."""
    assert pitch_settings(MPCConfig(), PARAMS)[FEEDBACK_FILTER] == 0.0  # off by default
    assert FEEDBACK_LEAN_TIME_CONSTANT == 0.0
    pitch = pitch_settings(MPCConfig(**SPLIT), PARAMS)
    assert pitch[FEEDBACK_FILTER] == pytest.approx(-math.expm1(-0.01 / 1.0))
    assert pitch[LEAN_FILTER] == pytest.approx(-math.expm1(-0.01 / LEAN_HANDOFF_TIME_CONSTANT))
    assert pitch[FEEDBACK_SLOW] == pitch[LEAN_HANDED] == 0.0
    assert pitch[FEEDBACK_LIMIT] == math.inf  # until a lean offset is taken


def test_a_push_fast_feedback_adds_at_most_B_to_the_slow_parts() -> None:
    """First tick of a fast run: φ_ref = φ̄_d + s + clip(f − s, ±B), s one step of f."""
    for ds_b in (-4.0, 4.0):
        pitch = split_settings(0.2)
        alpha, beta = pitch[FEEDBACK_FILTER], pitch[LEAN_FILTER]
        out = column(pitch, 0.0, ds_b)
        f = feedback_of(0.0, ds_b)
        slow = alpha * float(f[0])  # one step of the low-pass from 0
        handed = min(max(beta * 0.2, 0.0), 0.2)
        assert pitch[FEEDBACK_SLOW] == pytest.approx(slow, rel=1e-12)
        assert pitch[LEAN_HANDED] == pytest.approx(handed, rel=1e-12)
        np.testing.assert_allclose(out, handed + slow + np.clip(f - slow, -0.1, 0.1),
                                   rtol=0, atol=1e-15)
        assert np.all(np.abs(out - handed - slow) <= 0.1 + 1e-15)


def test_a_lasting_feedback_and_a_lasting_lean_pass_in_full() -> None:
    """Held for many τ, the steady force's lean and the braking it needs are not bounded."""
    pitch = split_settings(-0.3)
    ticks = int(30 * 1.0 / 0.01)
    for _ in range(ticks):
        out = column(pitch, 0.0, 1.5)  # a robot driven at 1.5 m/s: f = −0.45 rad, > B
    f = feedback_of(0.0, 1.5)
    assert out[0] == pytest.approx(-0.3 + f[0], abs=1e-9)  # all of it, at k = 1
    assert abs(f[0]) > 0.3  # well beyond B = 0.1: the one-sided rule would cut it
    # along the horizon, what the prediction adds to f[1] is the fast part, bounded
    np.testing.assert_allclose(out, -0.3 + f[0] + np.clip(f - f[0], -0.1, 0.1),
                               rtol=0, atol=1e-9)


def test_the_slow_part_is_the_feedback_low_passed_with_its_time_constant() -> None:
    """Under a constant feedback f, s after n ticks is f (1 − (1 − α)^n): τ_f's low-pass."""
    pitch = split_settings(0.1)
    alpha = pitch[FEEDBACK_FILTER]
    f = feedback_of(0.0, -2.0)[0]
    for n in range(1, 41):
        column(pitch, 0.0, -2.0)
        assert pitch[FEEDBACK_SLOW] == pytest.approx(f * (1 - (1 - alpha) ** n), rel=1e-9)


def test_the_split_is_continuous_where_the_offset_changes_sign() -> None:
    """φ_d through 0 under a large feedback: φ_ref moves by at most |Δφ_d|.

    The one-sided rule jumps by |f| − B there.
    """
    offsets = np.linspace(-1e-3, 1e-3, 201)
    for config, continuous in ((SPLIT, True), ({"feedback_lean_time_constant": None}, False)):
        first = np.array([column(split_settings(float(o), **config), 0.0, 3.0)[0]
                          for o in offsets])
        jumps = np.abs(np.diff(first))
        if continuous:
            assert np.max(jumps) <= np.max(np.diff(offsets)) * (1 + 1e-9)
        else:
            assert np.max(jumps) > 0.5  # the former rule's jump, |f| − B ≈ 0.8 rad


def test_the_lean_is_handed_over_once_it_persists_and_given_back_faster() -> None:
    """φ̄_d builds up with τ_h under a steady φ_d and comes back with τ_h / 10."""
    pitch = split_settings(0.3)
    beta, release = pitch[LEAN_FILTER], pitch[LEAN_RELEASE]
    assert release == pytest.approx(-math.expm1(-0.01 / (LEAN_HANDOFF_TIME_CONSTANT
                                                         * LEAN_RELEASE_RATIO)))
    for n in range(1, 51):
        column(pitch, 0.0, 0.0)
        assert pitch[LEAN_HANDED] == pytest.approx(0.3 * (1 - (1 - beta) ** n), rel=1e-9)
    handed = pitch[LEAN_HANDED]
    pitch[LEAN_OFFSET] = 0.05  # the push is gone: the estimate decays below what was handed
    column(pitch, 0.0, 0.0)
    assert pitch[LEAN_HANDED] == pytest.approx(handed + release * (0.05 - handed), rel=1e-12)
    for _ in range(200):  # 4 τ_h: released long before it would have built up again
        column(pitch, 0.0, 0.0)
    assert pitch[LEAN_HANDED] == pytest.approx(0.05, abs=1e-9)
    pitch[LEAN_OFFSET] = -0.02  # and turns: through upright fast, then built up slowly
    column(pitch, 0.0, 0.0)
    assert pitch[LEAN_HANDED] == pytest.approx(0.05 + release * (-0.07), rel=1e-12)


def test_without_a_handoff_the_lean_is_taken_as_it_is() -> None:
    """lean_handoff_time_constant = None: φ_d enters (19) at once, only the feedback split."""
    pitch = split_settings(0.25, lean_handoff_time_constant=None)
    assert pitch[LEAN_FILTER] == 0.0
    out = column(pitch, 0.0, 0.0)
    f = feedback_of(0.0, 0.0)
    slow = pitch[FEEDBACK_SLOW]
    np.testing.assert_allclose(out, 0.25 + slow + np.clip(f - slow, -0.1, 0.1), rtol=0, atol=1e-15)


def test_the_plain_design_is_untouched() -> None:
    """Never given a wrench, B stays inf: (19) as printed, the slow parts never move."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    ctrl = DMDMPC(PARAMS)
    for _ in range(3):
        ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert ctrl.last.pitch_reference[0] == pytest.approx(0.3 * 2.0)
    assert ctrl._pitch_settings[FEEDBACK_SLOW] == ctrl._pitch_settings[LEAN_HANDED] == 0.0


def test_reset_forgets_the_slow_parts() -> None:
    """After some ticks with a wrench the slow parts are set; reset puts them back to 0."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    ctrl = DMDMPC(PARAMS, MPCConfig(**SPLIT))
    ctrl.set_disturbance(-30.0, 2.0)
    for _ in range(5):
        ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert ctrl._pitch_settings[FEEDBACK_SLOW] > 0.0 and ctrl._pitch_settings[LEAN_HANDED] > 0.0
    first = ctrl.last.pitch_reference.copy()
    ctrl.reset()
    assert ctrl._pitch_settings[FEEDBACK_SLOW] == ctrl._pitch_settings[LEAN_HANDED] == 0.0
    fresh = DMDMPC(PARAMS, MPCConfig(**SPLIT))
    fresh.set_disturbance(-30.0, 2.0)
    ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    fresh.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    np.testing.assert_array_equal(ctrl.last.pitch_reference, fresh.last.pitch_reference)
    assert not np.array_equal(first, fresh.last.pitch_reference)


def test_the_time_constants_follow_the_robots_time_scale() -> None:
    """τ_f and τ_h are times: the paper's values × T/T_p; 0 in [tuning] switches one off."""
    small = RobotParams(body_mass=1.0, axle_to_com=0.08, wheel_radius=0.03, max_torque=0.3)
    paper = default_tuning(PARAMS)
    assert paper.feedback_lean_time_constant == FEEDBACK_LEAN_TIME_CONSTANT == 0.0  # off
    assert paper.mpc_settings()["feedback_lean_time_constant"] is None
    assert paper.lean_handoff_time_constant == LEAN_HANDOFF_TIME_CONSTANT
    ratio = math.sqrt(small.axle_to_com / L)
    tuned = default_tuning(small)
    assert tuned.feedback_lean_time_constant == 0.0
    assert tuned.lean_handoff_time_constant == pytest.approx(LEAN_HANDOFF_TIME_CONSTANT * ratio)
    off = default_tuning(small, {"feedback_lean_time_constant": 0.0,
                                 "lean_handoff_time_constant": 0}).mpc_settings()
    assert off["feedback_lean_time_constant"] is None and off["lean_handoff_time_constant"] is None
    assert MPCConfig.from_dict(off).feedback_lean_time_constant is None
    for name in ("feedback_lean_time_constant", "lean_handoff_time_constant"):
        with pytest.raises(ParameterError, match=f"tuning.{name}"):
            default_tuning(small, {name: -1.0})


@pytest.mark.parametrize("name", ["feedback_lean_time_constant", "lean_handoff_time_constant"])
def test_the_time_constants_are_validated(name) -> None:
    """A time constant is a number > 0 in s, or 0 or unset for none (TOML has no null)."""
    for bad in (-0.5, math.nan, math.inf, True, "1"):
        with pytest.raises(ParameterError, match=name):
            MPCConfig(**{name: bad})
    assert getattr(MPCConfig(**{name: 1}), name) == 1.0
    assert getattr(MPCConfig(**{name: None}), name) is None
    assert getattr(MPCConfig(**{name: 0}), name) is None


def test_a_failed_tick_advances_the_slow_parts_once() -> None:
    """A tick without a plan (the template's re-run) steps the slow parts as a solved one."""
    far = command_reference_horizon(0.0, 0.0, 6, 0.1, position=2.0, com_height=L)
    solved, failed = DMDMPC(PARAMS, MPCConfig(**SPLIT)), DMDMPC(PARAMS, MPCConfig(**SPLIT))
    for ctrl in (solved, failed):
        ctrl.set_disturbance(-30.0, 2.0)
    failed.qp.lower[0], failed.qp.upper[0] = 1.0, -1.0  # an infeasible bound: no plan
    for ctrl in (solved, failed):
        ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], far)
    assert solved.last.success and not failed.last.success
    for entry in (FEEDBACK_SLOW, LEAN_HANDED):
        assert solved._pitch_settings[entry] != 0.0
        assert failed._pitch_settings[entry] == solved._pitch_settings[entry]
