"""Tests of the airborne-wheel drive (twip.airborne_drive) and the loop's actuation stage."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twip import ParameterError, RobotParams
from twip.airborne_drive import LANDING_SLIP, AirborneWheelDrive
from twip.closed_loop import COLUMN, run_closed_loop
from twip.controllers import build_controller
from twip.model import State
from twip.references import CommandReference
from twip.simulation import Observation, TWIPPlant, make_state

#: The paper's robot with motor friction and no rolling resistance (the drive's test leaves it out).
PARAMS = dataclasses.replace(RobotParams(), motor_viscous_friction=0.05,
                             rolling_resistance_coefficient=0.0, rolling_resistance_viscous=0.0)
H = 0.01


def _observation(time: float, rates: tuple[float, float], torque: tuple[float, float],
                 contact: tuple[float, float], body: tuple[float, float] | None = (0.0, 0.0),
                 dphi: float = 0.0) -> Observation:
    state = np.zeros(9)
    state[State.DTHETA_R], state[State.DTHETA_L] = rates
    state[State.DPHI] = dphi
    return Observation(time, state, applied_torque=np.array(torque), contact=np.array(contact),
                       body_velocity=None if body is None else np.array(body))


def _free_wheel_rate(rate: float, torque: float, params: RobotParams = PARAMS) -> float:
    """The rate after H of a free wheel (the model's wheel equation with f = 0 and φ̇ = 0)."""
    return rate - H * (torque + params.motor_viscous_friction * rate) / params.wheel_inertia


def test_a_free_wheel_with_its_flag_off_is_airborne_and_a_rolling_one_is_not() -> None:
    """Airborne needs both: the flag off at the tick's end and the rate of a free wheel."""
    drive = AirborneWheelDrive(PARAMS)
    torque = (1.5, -2.0)
    before = _observation(0.0, (3.0, 3.0), (0.0, 0.0), (1.0, 1.0))
    free = (_free_wheel_rate(3.0, 1.5), _free_wheel_rate(3.0, -2.0))
    after = _observation(H, free, torque, (0.0, 0.0))
    assert drive.airborne(before, after).tolist() == [True, True]
    # the same rates with the flags on: the plant says the wheels touch
    assert drive.airborne(before, _observation(H, free, torque, (1.0, 1.0))).tolist() == [
        False, False]
    # flags off, but the rates barely moved: the torque went to the ground (a chattering flag)
    rolling = _observation(H, (3.0, 3.01), torque, (0.0, 0.0))
    assert drive.airborne(before, rolling).tolist() == [False, False]
    # one wheel each way
    mixed = _observation(H, (free[0], 3.0), torque, (0.0, 0.0))
    assert drive.airborne(before, mixed).tolist() == [True, False]


def test_the_implied_ground_force_is_the_built_in_plants() -> None:
    """R f = -(I_w θ̈ + τ + b(θ̇ - φ̇)) from two observations is the plant's ground force.

    On the built-in plant (rigid ground: the wheels never lift), over a short tick under a
    torque that leaves most of it to the ground, the force the drive's test implies
    equals the mean of the plant's tangential ground forces at the tick's two ends (both
    under that torque: the tick after the torque changed); so no
    wheel there is ever airborne, whatever its flag.
    """
    plant = TWIPPlant(PARAMS)
    previous = plant.reset(make_state(phi=0.05, dphi=0.3), 0.0)
    h = 0.001
    drive = AirborneWheelDrive(PARAMS)
    for tau in ([1.0, 0.6], [-2.0, 0.4], [3.0, 3.0]):
        previous = plant.step(np.array(tau), h)  # its ground force now under this torque
        observation = plant.step(np.array(tau), h)
        rates = observation.state[[State.DTHETA_R, State.DTHETA_L]]
        ddth = (rates - previous.state[[State.DTHETA_R, State.DTHETA_L]]) / h
        relative = rates - observation.state[State.DPHI]
        implied = -(PARAMS.wheel_inertia * ddth + np.asarray(tau)
                    + PARAMS.motor_viscous_friction * relative)
        mean = 0.5 * (previous.ground.tangential + observation.ground.tangential)
        np.testing.assert_allclose(implied, PARAMS.wheel_radius * mean, rtol=2e-3, atol=2e-3)
        off = dataclasses.replace(observation, contact=np.zeros(2))
        assert not drive.airborne(previous, off).any()


def _spun_right_wheel(drive: AirborneWheelDrive, speed: float, yaw_rate: float
                      ) -> tuple[Observation, tuple[float, float]]:
    """Reset ``drive``; return the next observation (the right wheel up), the rolling rates."""
    p = drive.params
    rolling = ((speed + 0.5 * p.wheel_distance * yaw_rate) / p.wheel_radius,
               (speed - 0.5 * p.wheel_distance * yaw_rate) / p.wheel_radius)
    start = (rolling[0] + 0.3, rolling[1])
    drive.reset(_observation(0.0, start, (0.0, 0.0), (1.0, 1.0)))
    torque = 1.0
    spun = (_free_wheel_rate(start[0], torque, p), rolling[1] + 0.01)
    return _observation(H, spun, (torque, 1.0), (0.0, 1.0), body=(speed, yaw_rate)), rolling


def test_an_airborne_wheel_lands_on_its_rolling_rate_within_the_slip_band() -> None:
    """δ = 0: deadbeat, motor friction included; δ > 0: the controller's torque clipped to the band.

    The torque, applied to the free wheel for a tick (its equation with the motor's
    viscous friction b > 0), lands it on its rolling rate, or within δ/R of it; a torque
    inside the band passes unchanged.
    """
    speed, yaw_rate = 0.4, 0.6
    held = AirborneWheelDrive(PARAMS, landing_slip=0.0)
    assert PARAMS.motor_viscous_friction > 0.0
    now, rolling = _spun_right_wheel(held, speed, yaw_rate)
    out = held.command(np.array([5.0, -5.0]), now)
    assert out[1] == -5.0  # the grounded wheel keeps the controller's torque
    assert abs(out[0]) < PARAMS.max_torque
    assert _free_wheel_rate(now.state[State.DTHETA_R], out[0], held.params) == pytest.approx(
        rolling[0], rel=1e-12)
    assert out[0] < 0.0  # this wheel lags its rolling rate: a torque < 0 on the body speeds it
    assert held.replaced == 1 and held.ticks == 1
    slip = 0.05
    banded = AirborneWheelDrive(PARAMS, landing_slip=slip)
    now, rolling = _spun_right_wheel(banded, speed, yaw_rate)
    far = banded.command(np.array([5.0, -5.0]), now)  # far outside: the band's edge
    landed = _free_wheel_rate(now.state[State.DTHETA_R], far[0], banded.params)
    assert PARAMS.wheel_radius * (landed - rolling[0]) == pytest.approx(-slip, rel=1e-9)
    inside = out[0] + 0.5 * PARAMS.wheel_inertia / H * slip / PARAMS.wheel_radius
    now, rolling = _spun_right_wheel(banded, speed, yaw_rate)
    assert banded.command(np.array([inside, -5.0]), now)[0] == inside
    assert AirborneWheelDrive(PARAMS).landing_slip == pytest.approx(
        LANDING_SLIP * np.sqrt(PARAMS.gravity * PARAMS.axle_to_com))


def test_a_wheel_stays_airborne_while_its_flag_stays_off() -> None:
    """Held at its rolling rate a wheel's torque is 0: the latch, not the test, keeps it held."""
    frictionless = dataclasses.replace(PARAMS, motor_viscous_friction=0.0)
    drive = AirborneWheelDrive(frictionless, landing_slip=0.0)
    now, rolling = _spun_right_wheel(drive, 0.4, 0.0)
    ticks = [now]
    out = drive.command(np.array([2.0, 2.0]), now)  # lands it on its rolling rate
    for k in (2, 3):
        state = ticks[-1].state.copy()
        state[State.DTHETA_R] = _free_wheel_rate(state[State.DTHETA_R], out[0], drive.params)
        ticks.append(Observation(k * H, state, applied_torque=np.array([out[0], 2.0]),
                                 contact=np.array([0.0, 1.0]),
                                 body_velocity=np.array([0.4, 0.0])))
        out = drive.command(np.array([2.0, 2.0]), ticks[-1])
        assert out[0] == pytest.approx(0.0, abs=1e-9)  # at its rolling rate: no torque
    assert ticks[-1].state[State.DTHETA_R] == pytest.approx(rolling[0], rel=1e-12)
    assert not drive.airborne(ticks[-2], ticks[-1])[0]  # the test alone: undecided (τ = 0)
    assert drive.replaced == 3  # still held on both later ticks
    landed = dataclasses.replace(ticks[-1], time=4 * H, contact=np.ones(2))
    assert drive.command(np.array([2.0, 2.0]), landed).tolist() == [2.0, 2.0]
    up = dataclasses.replace(ticks[-1], time=5 * H)  # the flag off again, but it rolls
    assert drive.command(np.array([2.0, 2.0]), up).tolist() == [2.0, 2.0]


def test_a_far_spinning_wheel_gets_the_torque_limit_and_nothing_without_the_body_motion() -> None:
    """Clipped to ±τ_max; both wheels up, or no reading of the body's motion: the torque passes."""
    p = PARAMS
    drive = AirborneWheelDrive(p, landing_slip=0.0)
    before = _observation(0.0, (50.0, 0.0), (0.0, 0.0), (1.0, 1.0))
    spun = _observation(H, (_free_wheel_rate(50.0, -4.0), _free_wheel_rate(0.0, -4.0)),
                        (-4.0, -4.0), (0.0, 1.0))  # the right wheel up, the left down
    drive.reset(before)
    out = drive.command(np.array([-4.0, -4.0]), spun)
    assert out[0] == p.max_torque  # spinning far forward of rest: the full braking torque
    assert out[1] == -4.0
    drive.reset(before)
    both = dataclasses.replace(spun, contact=np.zeros(2))  # the whole robot in the air
    assert drive.airborne(before, both).all()
    assert drive.command(np.array([-4.0, -4.0]), both).tolist() == [-4.0, -4.0]
    drive.reset(before)
    blind = dataclasses.replace(spun, body_velocity=None)
    assert drive.command(np.array([-4.0, -4.0]), blind).tolist() == [-4.0, -4.0]
    drive.reset(None)
    assert drive.command(np.array([1.0, 2.0]), spun).tolist() == [1.0, 2.0]  # first tick


def test_bad_settings_are_refused() -> None:
    for bad in (0.0, 1.0, -0.2, float("nan")):
        with pytest.raises(ParameterError, match="free_wheel_fraction"):
            AirborneWheelDrive(PARAMS, free_wheel_fraction=bad)
    with pytest.raises(ParameterError, match="landing_slip"):
        AirborneWheelDrive(PARAMS, landing_slip=-0.1)


class _Halve:
    """An actuation stage that halves the torque and records what it saw."""

    def __init__(self) -> None:
        self.seen: list[float] = []

    def reset(self, observation: Observation) -> None:
        self.seen = [observation.time]

    def command(self, tau: np.ndarray, observation: Observation) -> np.ndarray:
        self.seen.append(observation.time)
        return 0.5 * np.asarray(tau)


def test_the_loop_applies_the_actuation_stage_and_logs_both_torques() -> None:
    """``tau_*`` columns: the controller's; ``applied_tau_*``: what the stage gave the plant."""
    controller = build_controller("lqr", PARAMS)
    stage = _Halve()
    log = run_closed_loop(TWIPPlant(PARAMS), controller, CommandReference.for_robot(PARAMS), 0.2,
                          initial_state=make_state(phi=0.05), actuation=stage)
    tau = np.column_stack([log["tau_r"], log["tau_l"]])
    applied = np.column_stack([log["applied_tau_r"], log["applied_tau_l"]])
    assert np.abs(tau).max() > 0.1
    np.testing.assert_allclose(applied, 0.5 * tau, rtol=1e-12, atol=1e-15)
    assert len(stage.seen) == len(log) + 1  # reset, then once a tick
    assert stage.seen[1:] == pytest.approx(list(log["t"]))
    assert "applied_tau_r" in COLUMN


def test_on_mujoco_a_lifted_wheel_stays_within_its_landing_slip() -> None:
    """The paper's robot on MuJoCo, rolled so that its left wheel is 10 mm up, both driven.

    Without the drive the lifted wheel spins away from its rolling rate by 0.2 m/s of rim
    speed per 10 ms tick under 3 N·m; with it, from the first tick it is judged airborne,
    it stays within the landing slip δ (the motor friction and the body's motion over the
    tick aside), while the wheel on the floor keeps the controller's torque.
    """
    mujoco = pytest.importorskip("mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")
    from twip.plants.mujoco.plant import MujocoPlant

    p = RobotParams()
    roll = 0.02

    def run(drive: AirborneWheelDrive | None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        plant = MujocoPlant(p)
        plant.reset(make_state(), 0.0)
        quaternion = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quaternion, np.array([1.0, 0.0, 0.0]), roll)
        plant.data.qpos[3:7] = quaternion
        plant.data.qpos[2] += 0.5 * p.wheel_distance * np.sin(roll) + 2e-4  # right wheel down
        mujoco.mj_forward(plant.model, plant.data)
        observation = plant.observe()
        if drive is not None:
            drive.reset(observation)
        rows = []
        for _ in range(5):
            command = np.array([3.0, 3.0])
            if drive is not None:
                command = drive.command(command, observation)
            observation = plant.step(command, H)
            v, w = observation.body_velocity
            rolling = (np.array([v + 0.5 * p.wheel_distance * w, v - 0.5 * p.wheel_distance * w])
                       / p.wheel_radius)
            slip = p.wheel_radius * (observation.state[[State.DTHETA_R, State.DTHETA_L]] - rolling)
            rows.append((observation.contact.copy(), command, slip))
        return rows

    bare = run(None)
    assert all(contact.tolist() == [1.0, 0.0] for contact, _, _ in bare)  # the left wheel up
    assert bare[-1][2][1] < -0.8  # spun 0.2 m/s a tick
    drive = AirborneWheelDrive(p)
    held = run(drive)
    assert drive.replaced == 4  # every tick after the first, whose change it judges
    assert all(command[0] == 3.0 for _, command, _ in held)
    for _, _, slip in held[1:]:
        assert abs(slip[1]) <= 1.05 * drive.landing_slip
    assert abs(held[-1][2][1]) < 0.05 * abs(bare[-1][2][1])
