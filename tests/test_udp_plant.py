"""Tests of the UDP device plant against a fake device on the loopback interface."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

from twip.closed_loop import run_closed_loop
from twip.controllers import build_controller
from twip.exceptions import ParameterError, ShapeError
from twip.params import RobotParams
from twip.plants.udp import (
    ERROR,
    OBSERVE,
    REPLY,
    RESET,
    STEP,
    DeviceError,
    DeviceTimeout,
    UDPDevice,
    UDPPlant,
)
from twip.references import CommandReference
from twip.simulation import Plant, TWIPPlant, make_state

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())

#: Reply timeout in [s] for the tests whose device must answer every request: the device
#: serves from a thread of the test's process, which a busy machine can hold up.
GENEROUS_TIMEOUT = 5.0


@pytest.fixture
def device():
    """A fake device: the built-in plant served on 127.0.0.1, stopped after the test."""
    server = UDPDevice(TWIPPlant(RobotParams(), method="RK45-compiled")).start()
    yield server
    server.stop()


def test_udp_plant_is_a_plant(device):
    """UDPPlant implements the Plant protocol."""
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    assert isinstance(plant, Plant)
    plant.close()


def test_closed_loop_through_udp_equals_the_direct_loop(device):
    """The loop over the socket logs exactly what the same loop on the plant itself logs."""
    params = RobotParams()
    initial = make_state(0.08, dphi=-0.1)
    direct = run_closed_loop(TWIPPlant(params, method="RK45-compiled"),
                             build_controller("lqr", params), STILL, 0.5,
                             initial_state=initial)
    # a generous timeout: a request sent again would step the device twice, and a busy
    # machine can delay the device's thread by more than the default 50 ms
    plant = UDPPlant(device.address, params, timeout=GENEROUS_TIMEOUT)
    remote = run_closed_loop(plant, build_controller("lqr", params), STILL, 0.5,
                             initial_state=initial)
    plant.close()
    assert remote.error is None
    for name in ("t", "phi", "dphi", "theta_r", "dtheta_l", "tau_r", "tau_l"):
        np.testing.assert_array_equal(remote[name], direct[name])
    assert device.requests == 1 + len(remote)  # one reset, one step per tick


def test_observe_reports_without_acting(device):
    """observe() returns the device's state and leaves its time unchanged."""
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    plant.reset(make_state(0.05))
    after = plant.step([1.0, 1.0], 0.01)
    seen = plant.observe()
    assert seen.time == pytest.approx(0.01)
    np.testing.assert_array_equal(seen.state, after.state)
    np.testing.assert_array_equal(seen.applied_torque, [1.0, 1.0])
    plant.close()


def test_late_replies_are_dropped(device):
    """A reply to an older request is skipped; the plant returns the reply to its own."""
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    plant.reset(make_state(0.0))
    # a stale datagram, echoing sequence 0, arrives at the plant's socket first
    stale = REPLY.pack(b"STAT", 0, 99.0, *np.full(9, 7.0), 0.0, 0.0)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.sendto(stale, plant.socket.getsockname())
    sender.close()
    observation = plant.step([0.0, 0.0], 0.01)
    assert observation.time == pytest.approx(0.01)
    plant.close()


def test_silent_device_times_out():
    """No device on the port: DeviceTimeout names the address and the fix."""
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))  # listens, never answers
    plant = UDPPlant(silent.getsockname(), timeout=0.01, retries=1)
    with pytest.raises(DeviceTimeout, match=r"did not answer within 0\.01 s \(2 tries\)"):
        plant.observe()
    plant.close()
    silent.close()


def test_timeout_ends_the_closed_loop_with_an_error():
    """A device that stops answering ends the run with RunLog.error, the log kept."""
    server = UDPDevice(TWIPPlant(RobotParams(), method="RK45-compiled")).start()
    plant = UDPPlant(server.address, timeout=GENEROUS_TIMEOUT, retries=0)
    controller = build_controller("lqr", plant.params)

    stop_after = 5

    class StopDevice:
        def __call__(self, loop, k):
            if k == stop_after:  # the device answered every tick so far, however slowly
                server.stop()
                plant.timeout = 0.01
                plant.socket.settimeout(plant.timeout)

    with pytest.warns(RuntimeWarning, match="DeviceTimeout"):
        log = run_closed_loop(plant, controller, STILL, 0.2,
                              initial_state=make_state(0.05), observers=(StopDevice(),))
    plant.close()
    assert log.error is not None and "did not answer" in log.error
    assert len(log) == stop_after + 1


def test_bad_torques_are_rejected(device):
    """Torques that are not two finite numbers raise ShapeError before anything is sent."""
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    with pytest.raises(ShapeError, match="expected 2 finite numbers"):
        plant.step([1.0, np.nan], 0.01)
    plant.close()


def _malformed_requests() -> list[bytes]:
    """Every kind of bad request: non-finite numbers, bad durations, wrong lengths, garbage."""
    good_state = np.zeros(9)
    bad: list[bytes] = []
    for tau in ([np.nan, 0.0], [0.0, np.inf], [-np.inf, 0.0]):
        bad.append(STEP.pack(b"STEP", 7, 0.01, *tau))
    for duration in (np.nan, 0.0, -1.0, np.inf, 10.0):
        bad.append(STEP.pack(b"STEP", 7, duration, 0.0, 0.0))
    for index, value in ((3, np.nan), (6, np.inf), (0, -np.inf)):
        state = good_state.copy()
        state[index] = value
        bad.append(RESET.pack(b"RSET", 7, 0.0, *state))
    for t in (np.nan, np.inf):
        bad.append(RESET.pack(b"RSET", 7, t, *good_state))
    step = STEP.pack(b"STEP", 7, 0.01, 0.0, 0.0)
    bad += [step[:-3], step + b"\0", OBSERVE.pack(b"OBSV", 7) + b"x",
            RESET.pack(b"RSET", 7, 0.0, *good_state)[:-8], OBSERVE.pack(b"WHAT", 7),
            b"", b"\x01", b"\xff" * 2000, bytes(range(40))]
    return bad


def test_device_answers_every_malformed_datagram_with_an_error_and_lives(device):
    """Each bad request gets an error reply and is counted; the serving thread survives."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.settimeout(2.0)
    malformed = _malformed_requests()
    for message in malformed:
        probe.sendto(message, device.address)
        reply = probe.recv(256)
        assert len(reply) == ERROR.size and reply[:4] == b"ERRR", message
        sequence = ERROR.unpack(reply)[1]
        header = OBSERVE.unpack_from(message)[1] if len(message) >= OBSERVE.size else 0
        assert sequence == header  # echoed when there is one
    probe.close()
    assert device.serving
    assert device.rejected == len(malformed) and device.requests == 0
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    plant.reset(make_state(0.05))
    assert plant.step([0.1, 0.1], 0.01).time == pytest.approx(0.01)
    plant.close()


def test_device_error_reply_names_the_field(device):
    """The plant raises DeviceError with the device's reason (here a duration beyond 1 s)."""
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    plant.reset(make_state(0.0))
    with pytest.raises(DeviceError, match=r"duration = 5\.0 is invalid"):
        plant.step([0.0, 0.0], 5.0)
    assert device.rejected == 1
    plant.close()


def test_a_failing_plant_is_an_error_reply_not_a_dead_thread():
    """An exception inside the served plant becomes an error reply; serving goes on."""

    class Fragile(TWIPPlant):
        def step(self, tau, duration, pushes=()):
            if tau[0] > 5.0:
                raise RuntimeError("motor driver fault")
            return super().step(tau, duration, pushes)

    with UDPDevice(Fragile(RobotParams(), method="RK45-compiled")) as server:
        plant = UDPPlant(server.address, timeout=GENEROUS_TIMEOUT)
        plant.reset(make_state(0.0))
        with pytest.raises(DeviceError, match="motor driver fault"):
            plant.step([6.0, 0.0], 0.01)
        assert plant.step([0.0, 0.0], 0.01).time == pytest.approx(0.01)
        assert server.serving and server.rejected == 1
        plant.close()


def test_plant_refuses_bad_arguments_before_sending(device):
    """A NaN reset time or a duration that is not finite and > 0 raises ParameterError."""
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    with pytest.raises(ParameterError, match="time"):
        plant.reset(make_state(0.0), np.nan)
    for duration in (np.nan, 0.0, -1.0, np.inf):
        with pytest.raises(ParameterError, match="duration"):
            plant.step([0.0, 0.0], duration)
    assert device.requests == 0 and device.rejected == 0
    plant.close()


class FakeDevice:
    """A socket on 127.0.0.1 that answers each request with replies the test scripts."""

    def __init__(self):
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(2.0)
        self.address = self.socket.getsockname()

    def answer(self, *replies):
        """Receive one request; send each of ``replies(sequence)`` back."""
        message, sender = self.socket.recvfrom(256)
        sequence = OBSERVE.unpack_from(message)[1]
        for reply in replies:
            self.socket.sendto(reply(sequence), sender)

    def close(self):
        """Close the socket."""
        self.socket.close()


def _stat(t, state=None, applied=(0.0, 0.0)):
    state = np.zeros(9) if state is None else state
    return lambda sequence: REPLY.pack(b"STAT", sequence, t, *state, *applied)


@pytest.mark.parametrize(("reply", "reason"), [
    (_stat(np.nan), "device time"),
    (_stat(0.02, np.r_[np.nan, np.zeros(8)]), "device state"),
    (_stat(0.02, applied=(np.inf, 0.0)), "applied torques"),
    (_stat(0.005), "previous reply"),  # time goes backwards
    (lambda sequence: REPLY.pack(b"STAT", sequence, 0.02, *np.zeros(11))[:-1], "bytes"),
    (lambda sequence: b"garbage", "bytes"),
])
def test_plant_skips_invalid_replies_and_takes_the_next_valid_one(reply, reason):
    """NaN state or time, time going backwards, wrong lengths: skipped, counted, named."""
    device = FakeDevice()
    plant = UDPPlant(device.address, timeout=2.0, retries=0)
    threading.Thread(target=device.answer, args=(_stat(0.01),), daemon=True).start()
    plant.reset(make_state(0.0), 0.01)
    threading.Thread(target=device.answer, args=(reply, _stat(0.02)), daemon=True).start()
    observation = plant.step([0.0, 0.0], 0.01)
    assert observation.time == 0.02 and np.all(np.isfinite(observation.state))
    assert plant.rejected == 1 and reason in plant.last_rejection
    plant.close()
    device.close()


def test_plant_reports_invalid_replies_when_it_times_out():
    """Only invalid replies until the deadline: DeviceTimeout says how many and why."""
    device = FakeDevice()
    plant = UDPPlant(device.address, timeout=1.0, retries=0)
    threading.Thread(target=device.answer, args=(_stat(np.nan),), daemon=True).start()
    with pytest.raises(DeviceTimeout, match=r"1 invalid replies skipped \(last: device time"):
        plant.observe()
    plant.close()
    device.close()


class TickingClock:
    """A clock that advances by ``tick`` [s] each time it is read (no wall clock)."""

    def __init__(self, tick):
        self.now = 0.0
        self.tick = tick

    def __call__(self):
        """The time after one more tick in [s]."""
        self.now += self.tick
        return self.now


def test_a_flood_of_garbage_cannot_stretch_the_deadline():
    """A bounded flood on 127.0.0.1: the plant gives up after its deadline, flood unread.

    The clock advances 1 ms per reading, so the three 50 ms tries read about 150
    datagrams; a deadline restarted by every datagram would read the whole flood (and
    with a real clock wait for as long as the flood lasts).
    """
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))  # a device that never answers
    clock = TickingClock(0.001)
    plant = UDPPlant(silent.getsockname(), timeout=0.05, retries=2, clock=clock)
    plant.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    plant.socket.bind(("127.0.0.1", 0))
    flood = 600
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(flood):
        attacker.sendto(b"garbage %d" % k, plant.socket.getsockname())
    attacker.close()
    with pytest.raises(DeviceTimeout, match=r"did not answer within 0\.05 s"):
        plant.observe()
    assert 0 < plant.rejected <= 3 * 0.05 / 0.001
    assert clock.now <= 3 * (0.05 + 2 * 0.001) + 1e-9  # time spent: bounded by the deadlines
    plant.socket.setblocking(False)
    leftover = 0
    while True:
        try:
            plant.socket.recv(256)
        except BlockingIOError:
            break
        leftover += 1
    assert leftover + plant.rejected == flood  # the rest of the flood was never read
    plant.close()
    silent.close()
