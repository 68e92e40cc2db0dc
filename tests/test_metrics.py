"""Tests of the run summary statistics."""

import numpy as np
import pytest

from twip import Push
from twip.closed_loop import COLUMN, LOG_COLUMNS, RunLog
from twip.metrics import (
    build_summary,
    compute_metrics,
    recovery_times,
    steady_velocity_mask,
    velocity_change_times,
)


def synthetic_log(duration=6.0, period=0.01):
    t = period * np.arange(round(duration / period))
    data = np.zeros((len(t), len(LOG_COLUMNS)))
    data[:, COLUMN["t"]] = t
    data[:, COLUMN["n_r"]] = data[:, COLUMN["n_l"]] = 100.0
    data[:, COLUMN["qp_success"]] = 1.0
    data[:, COLUMN["path_error"]] = np.nan
    return RunLog(data=data, qp_status=np.array(["solved"] * len(t)), control_period=period,
                  duration=duration, wall_time=1.0)


def test_recovery_time_after_a_push():
    """The robot recovers when pitch and speed stay small for 0.5 s after the push."""
    log = synthetic_log()
    t = log["t"]
    log["phi"][(t >= 1.0) & (t < 2.3)] = 0.2  # disturbed until 2.3 s
    push = Push((100.0, 0, 0), (0, 0, 1), start=1.0, duration=0.1)
    assert recovery_times(log, [push]) == [pytest.approx(1.2, abs=0.011)]


def test_recovery_needs_the_hold():
    """A brief calm shorter than the hold does not count as recovery."""
    log = synthetic_log()
    t = log["t"]
    log["v"][(t >= 1.0) & (t < 2.0)] = 0.5
    log["v"][(t >= 2.2) & (t < 3.0)] = 0.5  # 0.2 s of calm between
    push = Push((100.0, 0, 0), (0, 0, 1), start=1.0, duration=0.1)
    assert recovery_times(log, [push]) == [pytest.approx(1.9, abs=0.011)]


def test_no_recovery_before_next_push_is_none():
    """A robot still disturbed when the next push starts has not recovered (None)."""
    log = synthetic_log()
    t = log["t"]
    log["phi"][(t >= 1.0) & (t < 3.5)] = 0.2
    pushes = [Push((100.0, 0, 0), (0, 0, 1), start=s, duration=0.1) for s in (1.0, 3.0)]
    assert recovery_times(log, pushes)[0] is None


def test_velocity_windows():
    """The steady mask drops 0.5 s before to 1 s after each change of v_ref."""
    log = synthetic_log()
    log["v_ref"][log["t"] >= 2.0] = 0.5
    np.testing.assert_allclose(velocity_change_times(log), [2.0])
    mask = steady_velocity_mask(log)
    t = log["t"]
    assert not mask[(t > 1.5) & (t < 3.0)].any()
    assert mask[(t < 1.49) | (t > 3.01)].all()


def test_compute_metrics_keys_and_values():
    """The metrics hold the documented keys with values computed from the log."""
    log = synthetic_log()
    log["tau_r"][:] = 3.0
    log["f_r"][:] = 40.0
    log["v"][:] = 0.1
    log["qp_success"][:5] = 0.0
    log["solve_time_us"][:] = 100.0
    m = compute_metrics(log)
    for key in ("fell", "max_abs_pitch", "recovery_times", "rms_velocity_error",
                "rms_velocity_error_steady", "rms_yaw_rate_error", "rms_yaw_error",
                "rms_path_error", "max_abs_torque", "max_motor_speed", "max_friction_ratio",
                "qp_failures", "step_time_median_us", "step_time_p99_us", "wall_time",
                "real_time_factor"):
        assert key in m, key
    assert m["max_abs_torque"] == pytest.approx(3.0)
    assert m["max_friction_ratio"] == pytest.approx(0.4)
    assert m["rms_velocity_error"] == pytest.approx(0.1)
    assert m["qp_failures"] == 5
    assert m["rms_path_error"] is None
    assert m["step_time_median_us"] == pytest.approx(100.0)
    assert m["real_time_factor"] == pytest.approx(6.0)


def test_summary_has_metadata():
    """The summary records config, seed, version, commit and solver versions."""
    summary = build_summary(synthetic_log(), [], {"scenario": {"name": "x"}}, seed=7, scenario="x")
    meta = summary["metadata"]
    assert meta["seed"] == 7
    assert meta["config"] == {"scenario": {"name": "x"}}
    assert meta["twip_version"]
    assert "git_commit" in meta
    assert "daqp" in meta["package_versions"]
