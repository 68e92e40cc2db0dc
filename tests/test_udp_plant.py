"""Tests of the UDP device plant against a fake device on the loopback interface."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from twip.closed_loop import run_closed_loop
from twip.controllers import build_controller
from twip.exceptions import ShapeError
from twip.params import RobotParams
from twip.plants.udp import REPLY, STEP, DeviceTimeout, UDPDevice, UDPPlant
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


def test_device_ignores_malformed_datagrams(device):
    """A datagram of the wrong size gets no reply; the device keeps serving."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.settimeout(0.05)
    probe.sendto(STEP.pack(b"STEP", 1, 0.01, 0.0, 0.0)[:-3], device.address)
    with pytest.raises(TimeoutError):
        probe.recv(256)
    probe.close()
    plant = UDPPlant(device.address, timeout=GENEROUS_TIMEOUT)
    assert plant.observe().state.shape == (9,)
    plant.close()
