"""Tests of the robot zoo (twip.zoo) and its benchmark (twip.zoo_bench)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from twip.closed_loop import COLUMN, LOG_COLUMNS, RunLog
from twip.disturbances import Push
from twip.exceptions import ParameterError
from twip.params import RobotParams
from twip.tuning import default_tuning, sampling_period
from twip.zoo import (
    BODY_MASS_RANGE,
    COM_HEIGHT_RANGE,
    FAMILY_SIZE,
    PUBLIC_MODELS,
    WHEEL_FORCE_RANGE,
    WHEEL_RADIUS_RANGE,
    generate_family,
    load_balancer,
)
from twip.zoo_envelope import envelope_ratio, largest_push

mujoco = pytest.importorskip("mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

import twip.scenarios as scenarios  # noqa: E402
from twip.contact_sensing import ContactAwareSensing  # noqa: E402
from twip.robot_import import import_robot  # noqa: E402
from twip.scenarios import PushSpec, run_scenario  # noqa: E402
from twip.zoo_bench import (  # noqa: E402
    BALANCE_DURATION,
    LATE_FALL_MARGIN,
    ZooResult,
    format_zoo_table,
    judge_station_keeping,
    run_zoo_robot,
    station_keeping_duration,
)
from twip.zoo_bench import _scenario as zoo_scenario  # noqa: E402


def test_the_family_round_trips_through_its_mjcf(tmp_path: Path) -> None:
    """Every generated MJCF imports back to the parameters it was generated from (1e-9)."""
    family = generate_family()
    assert len(family) == FAMILY_SIZE >= 20
    for robot in family:
        imported = import_robot(robot.write(tmp_path), max_motor_speed=robot.max_motor_speed)
        got, want = imported.params.to_dict(), robot.params.to_dict()
        for name, value in want.items():
            assert got[name] == pytest.approx(value, rel=1e-9, abs=1e-12), (robot.name, name)
        assert imported.wheel_centre_distance == pytest.approx(robot.params.wheel_distance)
        assert not imported.axle.corrected


def test_the_family_spans_the_ranges_and_follows_the_motor_law() -> None:
    """Sizes within the stated ranges, covering them; τ_max and ω_max by the motor law."""
    family = generate_family(60, seed=3)
    masses = [r.params.body_mass for r in family]
    heights = [r.params.axle_to_com for r in family]
    radii = [r.params.wheel_radius for r in family]
    for values, (low, high) in ((masses, BODY_MASS_RANGE), (heights, COM_HEIGHT_RANGE),
                                (radii, WHEEL_RADIUS_RANGE)):
        assert low <= min(values) and max(values) <= high
        # log-uniform: both ends of the range are reached within a factor of 2
        assert min(values) < 2.0 * low and max(values) > 0.5 * high
    forces = []
    for robot in family:
        p = robot.params
        force = 2.0 * p.max_torque / (p.wheel_radius * p.total_mass * p.gravity)
        froude = p.max_motor_speed * p.wheel_radius / math.sqrt(p.gravity * p.axle_to_com)
        assert WHEEL_FORCE_RANGE[0] <= force <= WHEEL_FORCE_RANGE[1] and 1.2 <= froude <= 2.5
        forces.append(force)
        assert p.rolling_resistance_coefficient == 0.0
        assert p.wheel_distance > 2.0 * robot.wheel_width
    # uniform: both ends of the range are approached
    assert min(forces) < WHEEL_FORCE_RANGE[0] + 0.2 and max(forces) > WHEEL_FORCE_RANGE[1] - 0.2


def test_every_generated_robot_can_push_back_harder_than_its_push() -> None:
    """The motors' ground force 2τ_max/R exceeds the scaled scenario push (in weights).

    The scenario's impulsive push on the paper's robot is 120 N on 20 kg: 0.61 weights,
    and every robot's push is that fraction of its own weight (push_force_scale).
    """
    paper = RobotParams()
    push = 120.0 / (paper.total_mass * paper.gravity)
    assert 2.0 * paper.max_torque / paper.wheel_radius / (paper.total_mass * paper.gravity) \
        == pytest.approx(1.2232, abs=1e-4)
    assert WHEEL_FORCE_RANGE[0] <= 1.2232 <= WHEEL_FORCE_RANGE[1]
    for robot in generate_family():
        p = robot.params
        scaled = 120.0 * default_tuning(p).push_force_scale
        assert scaled / (p.total_mass * p.gravity) == pytest.approx(push)
        assert 2.0 * p.max_torque / p.wheel_radius > 1.2 * scaled


def test_the_family_is_seeded() -> None:
    """The same seed gives the same robots, another seed others; bad counts are refused."""
    assert generate_family(5, 1) == generate_family(5, 1)
    assert generate_family(5, 1) != generate_family(5, 2)
    with pytest.raises(ParameterError, match="count"):
        generate_family(0)
    with pytest.raises(ParameterError, match="seed"):
        generate_family(3, -1)


def test_a_zoo_robot_runs_station_keeping(tmp_path: Path) -> None:
    """The bench's slice: a generated robot released at 0.1 rad balances on its own model."""
    robot = generate_family(1)[0]
    result = run_zoo_robot(robot.name, robot.write(tmp_path),
                           {"max_motor_speed": robot.max_motor_speed}, duration=1.5)
    assert result.error == ""
    assert result.balances and not result.fell and result.stands
    assert result.total_mass == pytest.approx(robot.params.total_mass)
    missing = run_zoo_robot("missing", tmp_path / "none.xml", {}, duration=1.0)
    assert "does not exist" in missing.error and not missing.stands
    table = format_zoo_table([result, missing, ZooResult("empty")])
    assert f"| {robot.name} |" in table and "1 of 3 stand" in table


def test_the_zoo_runs_station_keeping_past_the_release_window() -> None:
    """The run lasts past the last push's end + its recovery window, by LATE_FALL_MARGIN.

    The scenario's constant push ends at 18 s and its 20 s run ends with the release's
    2 s recovery window, so a fall just after it went unseen; the zoo runs 22 s. A
    scenario without pushes, or one already longer, keeps its duration.
    """
    from twip.scenarios import get_scenario
    from twip.zoo_envelope import RECOVERY_LIMIT

    scenario = get_scenario("station-keeping")
    last_end = max(t + spec.duration for spec in scenario.pushes for t in spec.times)
    assert last_end == pytest.approx(18.0) and scenario.duration == pytest.approx(20.0)
    assert station_keeping_duration(scenario) == pytest.approx(
        last_end + RECOVERY_LIMIT + LATE_FALL_MARGIN)
    assert station_keeping_duration(scenario) > scenario.duration
    assert station_keeping_duration(scenario.replace(pushes=())) == scenario.duration
    assert station_keeping_duration(scenario.replace(duration=30.0)) == pytest.approx(30.0)


def test_run_zoo_robot_uses_the_longer_run_unless_told(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a duration the station keeping asks for station_keeping_duration; a given one wins.

    The runs are recorded and cut to 0.5 s (the verdict is not what is tested here).
    """
    asked: list[float] = []
    real = scenarios.run_scenario

    def recording(scenario, *args, **kwargs):  # type: ignore[no-untyped-def]
        asked.append(float(scenario.duration))
        return real(scenario.replace(duration=0.5), *args, **kwargs)

    monkeypatch.setattr(scenarios, "run_scenario", recording)
    robot = generate_family(1)[0]
    options = {"max_motor_speed": robot.max_motor_speed}
    path = robot.write(tmp_path)
    assert run_zoo_robot(robot.name, path, options).error == ""
    want = station_keeping_duration(zoo_scenario(path, options, ZooResult(robot.name)))
    assert asked == [pytest.approx(BALANCE_DURATION), pytest.approx(want)]
    assert want > 20.0
    asked.clear()
    assert run_zoo_robot(robot.name, path, options, duration=1.5).error == ""
    assert asked == [pytest.approx(1.5), pytest.approx(1.5)]


def test_the_bisection_finds_the_threshold(monkeypatch: pytest.MonkeyPatch) -> None:
    """largest_push brackets a survival threshold to its resolution; 0 and high at the ends."""
    import twip.zoo_envelope as zoo_envelope

    for threshold in (0.0, 3.0, 119.0, 250.0, 479.0, 480.0, 1000.0):
        tried: list[float] = []

        def survived(scenario, force, direction, design="default", controller=None,
                     limit=threshold, tried=tried):
            tried.append(force)
            return force <= limit

        monkeypatch.setattr(zoo_envelope, "push_survived", survived)
        got = largest_push(None, "forward", resolution=7.5)  # type: ignore[arg-type]
        assert got <= min(threshold, 480.0) and got > min(threshold, 480.0) - 7.5
        assert len(tried) <= 8
    ratio = envelope_ratio({"plain": {"forward": 100.0, "backward": 80.0},
                            "default": {"forward": 95.0, "backward": 60.0}})
    assert ratio == pytest.approx(0.75)
    assert math.isnan(envelope_ratio({"own": {"forward": 1.0, "backward": 1.0}}))


def test_the_public_models_import_with_their_contact_track() -> None:
    """Each installed public model imports; its track is its tyres', beside the CoMs'."""
    paths = [(m, m.path()) for m in PUBLIC_MODELS]
    installed = [(m, p) for m, p in paths if p is not None]
    if not installed:
        pytest.skip("no public model package installed: pip install 'twip-mpc[zoo]'")
    for model, path in installed:
        imported = import_robot(path, **dict(model.options))
        assert imported.params.wheel_distance > 0.0
        assert "contact patches" in imported.sources["wheel_distance"]
        assert imported.wheel_centre_distance > 0.0


def test_upkies_own_balancer_reads_the_spine_and_balances_upkie() -> None:
    """The adapted interface: the spine's pitch, odometry and contact; upkie stands on it."""
    model = next(m for m in PUBLIC_MODELS if m.name == "upkie")
    factory = load_balancer(model.balancer)
    if factory is None or model.path() is None:
        pytest.skip("needs upkie and upkie_description: pip install 'twip-mpc[peers,zoo]'")
    import numpy as np

    from twip.simulation import Observation

    params = import_robot(model.path()).params
    balancer = factory(params)
    state = np.zeros(9)
    state[3], state[4], state[5] = 0.1, 2.0, 3.0  # φ, θ_r, θ_l
    state[6], state[7], state[8] = 0.5, 1.5, 2.5  # φ̇, θ̇_r, θ̇_l
    spine = balancer.spine_observation(Observation(0.0, state,
                                                   contact=np.array([1.0, 0.0])))
    body = 0.1 - params.com_pitch_offset
    assert spine["base_orientation"]["pitch"] == 0.1
    assert spine["wheel_odometry"]["position"] == pytest.approx(
        params.wheel_radius * (2.5 - body))
    assert spine["wheel_odometry"]["velocity"] == pytest.approx(params.wheel_radius * 1.5)
    assert spine["floor_contact"]["contact"] is False
    result = run_zoo_robot("upkie", model.path(), dict(model.options), duration=1.0)
    assert result.balances
    from twip.zoo_bench import _scenario
    from twip.zoo_envelope import push_survived

    scenario = _scenario(model.path(), dict(model.options), ZooResult("upkie"))
    assert push_survived(scenario, 40.0, "forward", controller=factory)


def test_zoo14_holds_its_first_push_with_the_gyroscopes_yaw_rate(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """zoo-14's first push (backward, offset sideways) saturates the friction in braking.

    The wheels slip unequally; read from their difference, the yaw rate jumps to a value
    the body does not have, the yaw loop lifts a wheel and the robot falls. With the
    gyroscope's yaw rate (the default sensing) it recovers. (19) is left unbounded
    (``feedback_lean_limit = inf``), as when this was measured: the bound of (19)'s
    feedback also keeps it up after the wheel lifts, and would hide the sensing's part.
    """
    robot = generate_family(15)[14]
    scenario = zoo_scenario(robot.write(tmp_path), {"max_motor_speed": robot.max_motor_speed},
                         ZooResult(robot.name)).replace(
        duration=3.6, tuning={"feedback_lean_limit": math.inf})
    held = run_scenario(scenario)
    assert not held.log.fell
    monkeypatch.setattr(scenarios, "default_sensing", lambda plant, params: (
        ContactAwareSensing(params, gyro_yaw_rate=False)))
    wheels = run_scenario(scenario)
    assert wheels.log.fell and wheels.log.fall_time is not None
    assert 2.0 < wheels.log.fall_time < 3.6


def test_the_last_impulsive_push_is_judged_up_to_the_constant_push() -> None:
    """The sixth push's recovery is looked for up to the constant push, as the others'.

    The robot settles 1.6 s after each impulsive push's end and 0.3 s before the next
    push (the hold cut short by it counts, as for the first five); the constant push then
    moves it. Judged across the constant push, the last one would read as recovered only
    after it (before: zoo-21's 7.3 s).
    """
    t = np.arange(0.0, 20.0, 0.01)
    data = np.zeros((len(t), len(LOG_COLUMNS)))
    data[:, COLUMN["t"]] = t
    impulsive = [Push((120.0, 0.0, 0.0), (0.0, 0.0, 1.0), start, 0.1)
                 for start in (2.0, 4.0, 6.0, 8.0, 10.0, 12.0)]
    steady = Push((25.0, 0.0, 0.0), (0.0, 0.0, 1.0), 14.0, 4.0)
    v = np.zeros(len(t))
    for push in impulsive:  # moving from the tick after its start to 1.6 s after its end
        v[(t > push.start + 0.005) & (t < push.end + 1.6)] = 0.5
    v[(t > 14.005) & (t < 14.5)] = 0.5  # the constant push moves it, then it holds
    data[:, COLUMN["v"]] = v
    log = RunLog(data, np.full(len(t), "solved"), 0.01, 20.0)
    result = ZooResult("synthetic")
    judge_station_keeping(SimpleNamespace(log=log, push_scale=1.0,
                                          pushes=(*impulsive, steady)), result)
    assert result.recoveries == pytest.approx([1.6] * 6, abs=0.011)
    assert result.worst_recovery == pytest.approx(1.6, abs=0.011)
    assert result.hold_speed == 0.0 and result.stands


def test_a_far_lean_let_go_near_the_motors_speed_limit_is_caught_on_the_finer_step(
        tmp_path: Path) -> None:
    """zoo-02 (tuning set) slowed to 0.80 √(gR) lets go of a 0.77 rad steady-push lean.

    The push is built up in two halves (from 1 s and 3 s) and released at 5 s, as the
    held-out zoo-01's station keeping does at 18 s. On the pendulum's step (0.06 s, N = 6)
    the plan's motor-speed rows bind on a pitch rate the frozen-pitch model over-predicts,
    the catch is held back and the robot falls; on the step the rule gives its slow motors
    (ω_max T = 0.58: 0.02 s, the same 0.28 s look-ahead) it is caught.
    """
    robot = generate_family(3)[2]
    base = zoo_scenario(robot.write(tmp_path), {"max_motor_speed": robot.max_motor_speed},
                        ZooResult(robot.name))
    slowed = {**base.robot, "max_motor_speed": 4.59}
    params = RobotParams(**slowed)
    assert params.max_motor_speed * params.wheel_radius < 0.81 * math.sqrt(
        params.gravity * params.wheel_radius)
    pushes = (PushSpec(times=(1.0,), force=15.85, duration=4.0, direction="forward"),
              PushSpec(times=(3.0,), force=15.85, duration=2.0, direction="forward"))

    def run(step: float, horizon: int) -> RunLog:
        scenario = base.replace(robot=slowed, pushes=pushes, duration=7.5, controller_settings={
            "dmd-mpc": {"sampling_period": step, "horizon": horizon}})
        return run_scenario(scenario).log

    tuning = default_tuning(params)
    assert tuning.sampling_period == sampling_period(params) == 0.02
    caught = run(tuning.sampling_period, tuning.horizon)
    assert not caught.fell
    phi = np.asarray(caught["phi"])
    assert phi[np.asarray(caught["t"]) < 5.0].min() < -0.7  # it did hold the far lean
    held_back = run(0.06, 6)
    assert held_back.fell and held_back.fall_time is not None
    assert 5.0 < held_back.fall_time < 7.5


def test_cookie_stands_with_the_airborne_drive_opted_in() -> None:
    """The zoo's cookie: its first push hops a wheel, which the plan's torque spins up.

    Landing at 20 m/s of rim speed, it kicked the robot over (it falls at 2.91 s with the
    defaults). With [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive] given to
    the run, the observer's τ_d at 0.5 s and the bound of (19) that does not follow the
    body (``feedback_lean_reach = 0``, the rule the drive was measured with) it stands,
    narrowly (docs/robots.md); with the same settings and no drive it falls. (With the
    default reach it falls in its fourth push, at 8.83 s.) The drive is not the default:
    it fells three robots of a fresh generated family that stand without it.
    """
    from twip.airborne_drive import AirborneWheelDrive

    model = next(m for m in PUBLIC_MODELS if m.name == "cookie")
    if model.path() is None:
        pytest.skip("needs cookie_description: pip install 'twip-mpc[zoo]'")
    scenario = zoo_scenario(model.path(), dict(model.options), ZooResult("cookie"))
    scenario = scenario.replace(duration=station_keeping_duration(scenario),
                                tuning={"observer_time_constant": 0.5,
                                        "feedback_lean_reach": 0.0})
    drive = AirborneWheelDrive(scenario.build_params())
    run = run_scenario(scenario, actuation=drive)
    result = ZooResult("cookie")
    judge_station_keeping(run, result)
    assert result.stands, result
    assert run.actuation is drive and drive.replaced > 0
    assert run_scenario(scenario).log.fell
