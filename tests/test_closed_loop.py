"""Tests of the closed loop and its log."""

import numpy as np
import pytest

from twip import ParameterError, Push, TWIPPlant, make_state
from twip.closed_loop import FALL_PITCH, LOG_COLUMNS, RunLog, fall_reason, run_closed_loop
from twip.control import StepInfo
from twip.controllers import LQRController
from twip.paths import ArcPath, build_yaw_rate_reference
from twip.references import CommandReference


class ZeroTorque:
    """A controller that does nothing (the robot falls)."""

    name = "zero"
    control_period = 0.01
    info = StepInfo(status="idle", success=False)

    def reset(self):
        """Nothing to forget."""

    def control(self, observation, reference):
        """Return no torque."""
        return np.zeros(2)


@pytest.fixture(scope="module")
def pushed_log():
    push = Push(force=(60.0, 0.0, 0.0), point=(0.0, 0.0, 1.0), start=0.5, duration=0.1)
    log = run_closed_loop(
        TWIPPlant(), LQRController(), CommandReference(), 1.5,
        pushes=[push], initial_state=make_state(0.05),
    )
    return log, push


def test_log_has_one_row_per_tick(pushed_log):
    """A 1.5 s run at 100 Hz logs 150 rows at t = 0, 0.01, ..."""
    log, _ = pushed_log
    assert len(log) == 150
    np.testing.assert_allclose(log["t"], 0.01 * np.arange(150), atol=1e-9)
    assert log.data.shape == (150, len(LOG_COLUMNS))
    assert not log.fell


def test_log_columns_hold_sane_values(pushed_log):
    """States, torques, ground forces and timing columns are finite and consistent."""
    log, _ = pushed_log
    for name in ("x", "phi", "v", "dpsi", "v_ref", "tau_r", "tau_l", "f_r", "n_r", "n_l",
                 "qp_success", "solve_time_us"):
        assert np.all(np.isfinite(log[name])), name
    np.testing.assert_allclose(log["v"], 0.05 * (log["dtheta_r"] + log["dtheta_l"]))
    assert log["phi"][0] == pytest.approx(0.05)
    assert np.all(log["n_r"] > 0.0)
    assert np.all(np.abs(log["tau_r"]) <= 12.0)
    assert np.all(np.isnan(log["x_ref"]))  # no path given
    assert set(log["qp_status"]) == {"n/a"}
    np.testing.assert_allclose(log["phi_ref"], 0.0)


def test_push_columns_mark_the_push_window(pushed_log):
    """push_fx is the push force exactly on the ticks inside the push window."""
    log, push = pushed_log
    inside = (log["t"] >= push.start - 1e-9) & (log["t"] < push.end - 1e-9)
    np.testing.assert_allclose(log["push_fx"][inside], 60.0)
    np.testing.assert_allclose(log["push_fx"][~inside], 0.0)
    assert 9 <= inside.sum() <= 11


def test_fall_stops_the_run():
    """Without control the robot falls; the run stops and records when."""
    log = run_closed_loop(TWIPPlant(), ZeroTorque(), CommandReference(), 5.0,
                          initial_state=make_state(0.3))
    assert log.fell
    assert log.fall_time is not None and log.fall_time < 5.0
    assert len(log) < 500
    assert abs(log["phi"][-1]) > FALL_PITCH
    assert np.isnan(log["tau_r"][-1])
    assert log.qp_status[-1] == "fallen"


def test_fall_reason():
    """Falls are a large pitch or a negative normal force."""
    assert fall_reason(0.1, [50.0, 50.0]) is None
    assert "phi" in fall_reason(1.3, [50.0, 50.0])
    assert "normal force" in fall_reason(0.1, [50.0, -1.0])


def test_path_columns():
    """With a path, x_ref, y_ref is the closest path point and path_error its distance."""
    path = ArcPath()
    log = run_closed_loop(TWIPPlant(), LQRController(), build_yaw_rate_reference(path), 2.0,
                          initial_state=make_state(), path=path)
    distance = np.hypot(log["x"] - log["x_ref"], log["y"] - log["y_ref"])
    np.testing.assert_allclose(distance, log["path_error"], atol=1e-9)
    assert np.all(log["path_error"] < 0.1)
    assert np.all(np.isfinite(log["path_heading"]))


def test_csv_round_trip(pushed_log, tmp_path):
    """A log written to CSV reads back with the same values."""
    log, _ = pushed_log
    log.write_csv(tmp_path / "log.csv")
    again = RunLog.read_csv(tmp_path / "log.csv")
    assert again.columns == log.columns
    np.testing.assert_allclose(again.data, log.data, rtol=1e-9, equal_nan=True)
    assert list(again.qp_status) == list(log.qp_status)
    assert again.control_period == pytest.approx(0.01)


def test_control_period_override():
    """An explicit control period sets the tick."""
    log = run_closed_loop(TWIPPlant(), LQRController(), CommandReference(), 0.2,
                          initial_state=make_state(), control_period=0.02)
    assert len(log) == 10


def test_progress_is_called():
    """The progress callback sees the time advance to the duration."""
    seen = []
    run_closed_loop(TWIPPlant(), LQRController(), CommandReference(), 0.1,
                    initial_state=make_state(), progress=lambda t, d: seen.append((t, d)))
    assert len(seen) == 10
    assert seen[-1] == pytest.approx((0.1, 0.1))


@pytest.mark.parametrize(("duration", "period"), [(0.0, None), (1.0, -0.01), (float("nan"), None)])
def test_invalid_duration_or_period_raises(duration, period):
    """A non-positive duration or period raises ParameterError."""
    with pytest.raises(ParameterError):
        run_closed_loop(TWIPPlant(), LQRController(), CommandReference(), duration,
                        initial_state=make_state(), control_period=period)


def test_unknown_column_lists_columns(pushed_log):
    """Asking for an unknown column names the valid ones."""
    log, _ = pushed_log
    with pytest.raises(KeyError, match="columns are t, x"):
        log["speed"]
