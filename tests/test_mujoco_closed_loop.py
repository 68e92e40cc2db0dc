"""Closed-loop tests of the DMD-MPC on the MuJoCo plant (fast versions of issue 6's checks).

The full runs (``twip run SCENARIO --plant mujoco``, ``twip compare-plants``) measured:
balanced within 0.93 s of a release at φ = 0.1 rad; 100 N and 120 N pushes of 100 ms
at the top of the body, 0 or ±3 cm off the centre line, recovered in 0.65–0.72 s; the
25 N push held at a steady lean of −0.36 rad; velocity-tracking within 1e-5 of the
built-in plant. The bounds below are those numbers with a margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from twip import Push, RobotParams
from twip.closed_loop import SLIP_COLUMNS, RunLog, run_closed_loop
from twip.controllers import build_controller
from twip.metrics import compute_metrics, recovery_times
from twip.plants import build_plant
from twip.references import CommandReference, Profile
from twip.scenarios import ReferenceSpec, get_scenario, run_scenario
from twip.simulation import make_state

pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

PARAMS = RobotParams()
TOP: float = 2.0 * PARAMS.axle_to_com  # [m]


def run_push(force: float, offset: float = 0.0, *, duration: float = 0.1, watch: float = 2.5,
             plant: str = "mujoco") -> tuple[RunLog, Push]:
    """Return the log of one push at the top of the balanced robot, and the push."""
    push = Push((force, 0.0, 0.0), (0.0, offset, TOP), start=0.5, duration=duration)
    log = run_closed_loop(
        build_plant(plant, PARAMS), build_controller("dmd-mpc", PARAMS, {}),
        CommandReference.for_robot(PARAMS), 0.5 + duration + watch,
        pushes=(push,), initial_state=make_state(0.0),
    )
    return log, push


def test_balances_from_a_tilted_release():
    """Released at rest at φ = 0.1 rad, the robot is upright and still within 1.5 s.

    With the paper's controller settings (relative position reference, no friction
    feedforward): the scenario's absolute reference would drive it back to the release
    point afterwards, at about 0.02 m/s.
    """
    scenario = get_scenario("station-keeping").with_overrides(duration=1.8, plant="mujoco")
    scenario = scenario.replace(controller_settings={}, reference=ReferenceSpec())
    run = run_scenario(scenario)
    log = run.log
    assert run.scenario.plant == "mujoco"
    assert not log.fell
    late = log["t"] >= 1.5
    assert np.max(np.abs(log["phi"][late])) < 0.01
    assert np.max(np.abs(log["v"][late])) < 0.01
    metrics = compute_metrics(log)
    assert metrics["qp_failures"] == 0
    assert metrics["max_slip_speed"] < 1e-3  # no push: the wheels roll


@pytest.mark.parametrize(("force", "offset"), [(100.0, 0.03), (-100.0, -0.03)])
def test_recovers_a_100_newton_push(force, offset):
    """A 100 N, 100 ms push at the top, 3 cm off the centre line, is recovered within 1 s."""
    log, push = run_push(force, offset)
    assert not log.fell
    (recovery,) = recovery_times(log, [push])
    assert recovery is not None and recovery < 1.0
    assert abs(log["phi"][-1]) < 1e-3
    assert np.max(np.abs(log["y"])) < 0.06  # [m] stays near its line
    assert np.all(np.isfinite(log.slip)) and np.all(log.slip >= 0.0)
    assert np.max(log.slip) > 1e-3  # the friction cone is exceeded: the wheels slide


def test_holds_a_constant_push():
    """Under station-keeping's 25 N at the top, the robot settles to a steady backward lean."""
    log, _ = run_push(25.0, duration=2.5, watch=0.1)
    assert not log.fell
    steady = (log["t"] > 2.0) & (log["t"] < 3.0)
    phi = log["phi"][steady]
    assert -0.45 < np.mean(phi) < -0.25  # [rad] leaning against the push (−0.36 measured)
    assert np.std(phi) < 5e-3
    assert np.std(log["v"][steady]) < 5e-3  # a steady drift (relative position reference)


def test_tracks_velocity_and_yaw_rate_like_the_builtin_plant():
    """Velocity steps and a yaw-rate triangle are tracked on MuJoCo as on the built-in plant."""
    reference = ReferenceSpec(
        kind="command",
        forward_velocity=Profile((0.0, 0.5, 0.5, 2.0, 2.0), (0.0, 0.0, 0.45, 0.45, 0.9)),
        yaw_rate=Profile((0.0, 0.5, 2.0, 3.5), (0.0, 0.0, 0.5, 0.0)),
    )
    scenario = get_scenario("velocity-tracking").replace(duration=3.5, reference=reference)
    metrics = {}
    for plant in ("builtin", "mujoco"):
        run = run_scenario(scenario.with_overrides(plant=plant))
        assert not run.log.fell
        metrics[plant] = compute_metrics(run.log)
    builtin, mujoco = metrics["builtin"], metrics["mujoco"]
    assert mujoco["rms_velocity_error_steady"] < 0.05  # [m/s]
    assert mujoco["rms_yaw_rate_error"] < 0.03  # [rad/s] (0.014 measured)
    assert mujoco["rms_velocity_error_steady"] == pytest.approx(
        builtin["rms_velocity_error_steady"], abs=1e-3)
    assert mujoco["rms_yaw_rate_error"] == pytest.approx(builtin["rms_yaw_rate_error"], abs=1e-3)


def test_slip_columns_are_zero_on_the_builtin_plant(tmp_path):
    """The built-in plant logs zero slip; the columns survive a CSV round trip."""
    log, _ = run_push(100.0, watch=0.2, plant="builtin")
    np.testing.assert_array_equal(log.slip, 0.0)
    assert set(SLIP_COLUMNS) <= set(log.columns)
    log.write_csv(tmp_path / "log.csv")
    again = RunLog.read_csv(tmp_path / "log.csv")
    np.testing.assert_array_equal(again.slip, log.slip)
    np.testing.assert_allclose(again["phi"], log["phi"], rtol=1e-9, atol=1e-12)
