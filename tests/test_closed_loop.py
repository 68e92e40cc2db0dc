"""Tests of the closed loop and its log."""

import numpy as np
import pytest

from twip import ParameterError, Push, RobotParams, TWIPPlant, make_state
from twip.closed_loop import FALL_PITCH, LOG_COLUMNS, RunLog, fall_reason, run_closed_loop
from twip.control import StepInfo
from twip.controllers import LQRController
from twip.paths import ArcPath, build_yaw_rate_reference
from twip.references import CommandReference, Profile

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())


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
        TWIPPlant(), LQRController(), STILL, 1.5,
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
    log = run_closed_loop(TWIPPlant(), ZeroTorque(), STILL, 5.0,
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
    reference = build_yaw_rate_reference(path, RobotParams())
    log = run_closed_loop(TWIPPlant(), LQRController(), reference, 2.0,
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
    log = run_closed_loop(TWIPPlant(), LQRController(), STILL, 0.2,
                          initial_state=make_state(), control_period=0.02)
    assert len(log) == 10


def test_progress_is_called():
    """The progress callback sees the time advance to the duration."""
    seen = []
    run_closed_loop(TWIPPlant(), LQRController(), STILL, 0.1,
                    initial_state=make_state(), progress=lambda t, d: seen.append((t, d)))
    assert len(seen) == 10
    assert seen[-1] == pytest.approx((0.1, 0.1))


@pytest.mark.parametrize(("duration", "period"), [(0.0, None), (1.0, -0.01), (float("nan"), None)])
def test_invalid_duration_or_period_raises(duration, period):
    """A non-positive duration or period raises ParameterError."""
    with pytest.raises(ParameterError):
        run_closed_loop(TWIPPlant(), LQRController(), STILL, duration,
                        initial_state=make_state(), control_period=period)


def test_unknown_column_lists_columns(pushed_log):
    """Asking for an unknown column names the valid ones."""
    log, _ = pushed_log
    with pytest.raises(KeyError, match="columns are t, x"):
        log["speed"]


# --- the seams of the ClosedLoop: sensing, delay, clock, observers, faults --------------------


class ConstantTorque:
    """A controller that asks for a fixed torque after ``switch`` s, zero before."""

    name = "constant"
    control_period = 0.01
    info = StepInfo(status="n/a", success=True)

    def __init__(self, torque, switch=0.0):
        self.torque = np.asarray(torque, dtype=float)
        self.switch = switch

    def reset(self):
        """Nothing to forget."""

    def control(self, observation, reference):
        """Return the torque once the switch time has come."""
        return self.torque.copy() if observation.time >= self.switch - 1e-12 else np.zeros(2)


class RecordingPlant(TWIPPlant):
    """The built-in plant that remembers every (torque, duration) it was stepped with."""

    def __init__(self, *args, **kwargs):
        self.calls = []
        super().__init__(*args, **kwargs)

    def step(self, tau, duration, pushes=()):
        """Record, then step."""
        self.calls.append((np.array(tau, dtype=float), float(duration)))
        return super().step(tau, duration, pushes)


@pytest.mark.parametrize("delay", [0.0, 0.004, 0.01, 0.023])
def test_actuation_delay_is_exact(delay):
    """With a delay d the plant receives each torque exactly d seconds after its command.

    Checked against the same plant driven by hand with the ideal delayed torque schedule:
    the final states agree to the integrator's tolerance, and the torque schedule handed to
    the plant changes exactly at command time + d.
    """
    plant = RecordingPlant(method="RK45-compiled", rtol=1e-10, atol=1e-12)
    controller = ConstantTorque([0.3, -0.2], switch=0.05)
    log = run_closed_loop(plant, controller, STILL, 0.1, initial_state=make_state(),
                          actuation_delay=delay)
    assert len(log) == 10
    # when did the first non-zero torque reach the plant?
    elapsed, first = 0.0, None
    for tau, duration in plant.calls:
        if first is None and np.any(tau != 0.0):
            first = elapsed
        elapsed += duration
    assert elapsed == pytest.approx(0.1, abs=1e-12)
    assert first == pytest.approx(0.05 + delay, abs=1e-12) if delay < 0.05 else first is None
    # the same schedule by hand
    reference = TWIPPlant(method="RK45-compiled", rtol=1e-10, atol=1e-12)
    reference.reset(make_state())
    switch = min(0.05 + delay, 0.1)
    reference.step([0.0, 0.0], switch)
    if switch < 0.1:
        reference.step([0.3, -0.2], 0.1 - switch)
    np.testing.assert_allclose(plant.observe().state, reference.observe().state, atol=1e-9)


class Biased:
    """A sensing that adds a constant pitch bias (and can return NaN once)."""

    def __init__(self, bias, nan_at=None):
        self.bias = bias
        self.nan_at = nan_at
        self.resets = 0

    def reset(self, observation):
        """Count the resets."""
        self.resets += 1

    def measure(self, observation):
        """Return the observation with a biased (or NaN) pitch."""
        from twip.model import State
        from twip.simulation import Observation

        state = observation.state.copy()
        state[State.PHI] += self.bias
        if self.nan_at is not None and abs(observation.time - self.nan_at) < 1e-9:
            state[State.PHI] = np.nan
        return Observation(time=observation.time, state=state, ground=observation.ground)


def test_sensing_feeds_the_controller_and_the_log_keeps_both():
    """The controller sees the sensing's view; the log keeps the true and the measured pitch."""
    sensing = Biased(0.01)
    log = run_closed_loop(TWIPPlant(), LQRController(), STILL, 0.5,
                          initial_state=make_state(0.05), sensing=sensing)
    assert sensing.resets == 1
    np.testing.assert_allclose(log["meas_phi"] - log["phi"], 0.01, atol=1e-12)
    np.testing.assert_allclose(log["meas_v"], log["v"], atol=1e-12)
    assert np.all(log["measurement_rejected"] == 0.0)


def test_non_finite_measurement_is_held_not_a_fall():
    """A NaN pitch reading is rejected, the last good one held and counted; no fall."""
    log = run_closed_loop(TWIPPlant(), LQRController(), STILL, 0.5,
                          initial_state=make_state(0.03), sensing=Biased(0.0, nan_at=0.2))
    assert not log.fell and log.error is None and len(log) == 50
    k = round(0.2 / 0.01)
    assert log["measurement_rejected"][k] == 1.0
    assert log["measurement_rejected"].sum() == 1.0
    assert log["meas_phi"][k] == log["meas_phi"][k - 1]  # held
    assert np.all(np.isfinite(log["tau_r"]))


class Exploding(ConstantTorque):
    """A controller that raises at a given time."""

    def control(self, observation, reference):
        """Raise at 0.2 s."""
        if observation.time >= 0.2 - 1e-12:
            raise RuntimeError("solver crashed")
        return np.zeros(2)


def test_an_exception_ends_the_run_but_keeps_the_log():
    """An exception from the controller ends the run with RunLog.error; the rows are kept."""
    with pytest.warns(RuntimeWarning, match="solver crashed"):
        log = run_closed_loop(TWIPPlant(), Exploding([0.0, 0.0]), STILL, 1.0,
                              initial_state=make_state())
    assert log.error == "RuntimeError: solver crashed"
    assert len(log) == 21 and log["qp_status"][-1] == "error" and not log.fell
    assert log.ended_early


def test_observers_and_clock_are_called_every_tick():
    """Each observer runs once per tick with its row written; the clock's lateness is logged."""

    class LateClock:
        started = 0

        def start(self):
            self.started += 1

        def wait(self, time):
            return 0.001

    seen = []
    clock = LateClock()
    log = run_closed_loop(TWIPPlant(), LQRController(), STILL, 0.1,
                          initial_state=make_state(), clock=clock,
                          observers=[lambda loop, k: seen.append((k, loop.data[k, 0]))])
    assert clock.started == 1
    assert seen == [(k, pytest.approx(0.01 * k)) for k in range(10)]
    np.testing.assert_allclose(log["lateness_us"], 1000.0)


def test_log_csv_round_trip_with_schema(tmp_path, pushed_log):
    """write_csv writes the units beside the log; read_csv gives the same numbers back."""
    import json

    from twip.closed_loop import COLUMN_UNITS, schema_path

    log, _ = pushed_log
    sidecar = log.write_csv(tmp_path / "log.csv")
    assert sidecar == schema_path(tmp_path / "log.csv") == tmp_path / "log.schema.json"
    schema = json.loads(sidecar.read_text())
    units = {c["name"]: c["unit"] for c in schema["columns"]}
    assert units["phi"] == "rad" and units["tau_r"] == "N·m" and units["v"] == "m/s"
    assert set(COLUMN_UNITS) == set(LOG_COLUMNS)
    again = RunLog.read_csv(tmp_path / "log.csv")
    np.testing.assert_allclose(again.data, log.data, rtol=1e-9, equal_nan=True)


def test_to_pandas_has_every_column(pushed_log):
    """RunLog.to_pandas gives one column per log column, units in attrs."""
    pd = pytest.importorskip("pandas")
    frame = pushed_log[0].to_pandas()
    assert isinstance(frame, pd.DataFrame)
    assert list(frame.columns) == list(pushed_log[0].columns)
    assert frame.attrs["units"]["phi"] == "rad"


def test_huge_duration_is_refused_before_any_allocation():
    """A run of more than MAX_TICKS ticks is refused with a ParameterError, at once."""
    from twip.closed_loop import MAX_TICKS

    with pytest.raises(ParameterError, match="ticks"):
        run_closed_loop(TWIPPlant(), LQRController(), STILL,
                        (MAX_TICKS + 1) * 0.01, initial_state=make_state())


def test_push_schedule_answers_like_the_plain_pushes():
    """PushSchedule's rows, breakpoints and total force equal those of the plain sequence."""
    from twip.disturbances import PushSchedule, breakpoints, push_rows, total_force

    rng = np.random.default_rng(3)
    pushes = [Push(tuple(rng.normal(size=3)), tuple(rng.normal(size=3)), float(rng.uniform(0, 2)),
                   float(rng.uniform(0.01, 0.5))) for _ in range(6)]
    pushes.append(Push((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5, 0.5))
    pushes.append(Push((2.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.0, 0.25))  # starts as one ends
    schedule = PushSchedule(pushes)
    assert tuple(schedule) == tuple(pushes)
    for t in [*rng.uniform(-0.5, 3.0, 300), 0.5, 1.0, 1.25, 0.0]:
        np.testing.assert_array_equal(push_rows(schedule, t), push_rows(pushes, t))
        np.testing.assert_allclose(total_force(schedule, t), total_force(pushes, t), atol=1e-12)
        t1 = t + float(rng.uniform(0.0, 0.7))
        assert breakpoints(schedule, t, t1) == breakpoints(pushes, t, t1)


@pytest.mark.parametrize("spool", [False, True])
def test_reference_columns_on_the_python_path_are_the_reference_at_each_tick(spool, tmp_path):
    """Off the compiled path (a sensing in between) the reference's columns are its values.

    Filled when the log is read (in memory) or at each tick (spooled), they are the
    reference's own numbers at each row's time, bit for bit.
    """
    reference = CommandReference.for_robot(
        RobotParams(), forward_velocity=Profile(times=(0.0, 0.3, 0.3), values=(0.0, 0.0, 0.5)),
        yaw_rate=Profile(times=(0.0, 0.6), values=(0.0, -0.4)))
    log = run_closed_loop(TWIPPlant(), LQRController(), reference, 1.0,
                          initial_state=make_state(0.02), sensing=Biased(0.0),
                          log_file=tmp_path / "log.bin" if spool else None)
    assert len(log) == 100
    for k in (0, 1, 29, 30, 31, 60, 99):
        expected = reference.body_reference(np.array([log["t"][k]]), make_state())[0]
        assert log["v_ref"][k] == expected[4]
        assert log["dpsi_ref"][k] == expected[6]
        assert log["psi_ref"][k] == expected[2]


def test_sensing_chain_applies_its_stages_in_order_and_resets_each() -> None:
    """Each stage sees the view of the one before; every stage is reset with the plant's."""
    from twip.closed_loop import SensingChain
    from twip.exceptions import ConfigError
    from twip.simulation import Observation

    class Shift:
        def __init__(self, by: float, scale: float) -> None:
            self.by, self.scale, self.reset_with = by, scale, None

        def reset(self, observation: Observation) -> None:
            self.reset_with = observation

        def measure(self, observation: Observation) -> Observation:
            return Observation(time=observation.time,
                               state=(observation.state + self.by) * self.scale)

    first, second = Shift(1.0, 2.0), Shift(0.0, 10.0)
    chain = SensingChain(first, second)
    true = Observation(time=0.5, state=np.zeros(9))
    chain.reset(true)
    assert first.reset_with is true and second.reset_with is true
    seen = chain.measure(true)
    assert np.allclose(seen.state, 20.0)  # (0 + 1) * 2, then * 10; the other order gives 2
    with pytest.raises(ConfigError, match="one sensing or more"):
        SensingChain()
    with pytest.raises(ConfigError, match="a Sensing"):
        SensingChain(first, object())  # type: ignore[arg-type]
