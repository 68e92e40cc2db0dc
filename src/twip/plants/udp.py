r"""A plant on the other side of a UDP socket: the hardware boundary, minimally.

[`UDPPlant`][twip.plants.udp.UDPPlant] implements the
[`twip.simulation.Plant`][twip.simulation.Plant] protocol by talking to
a device (a robot's motor board, or a simulator standing in for one) over UDP, so
that [`twip.closed_loop.ClosedLoop`][twip.closed_loop.ClosedLoop] with a
[`twip.realtime.WallClock`][twip.realtime.WallClock]
drives it exactly as it drives the built-in plant. [`UDPDevice`][twip.plants.udp.UDPDevice] is the
other
side: it serves any twip plant on a socket (a fake device for tests, or a simulator
on another machine).

Wire format: one datagram per message, little-endian, request then reply.

=========  ====================================  ==========================================
message    layout (``struct``)                   meaning
=========  ====================================  ==========================================
reset      ``<4sI d 9d`` ``b"RSET"``, seq, t,    put the device in ``state`` at time t [s]
           state
step       ``<4sI d 2d`` ``b"STEP"``, seq,       apply ``[τ_r, τ_l]`` [N·m] for ``duration``
           duration, tau                         [s]
observe    ``<4sI`` ``b"OBSV"``, seq             report without acting
reply      ``<4sI d 9d 2d`` ``b"STAT"``, seq,    the device's time [s], state (9,) in the
           t, state, applied                     order of [`twip.model.State`][twip.model.State],
                                                 and
                                                 the torques it applied [N·m]
=========  ====================================  ==========================================

Each request carries a sequence number that the reply echoes; replies to older
requests (late datagrams) are dropped. A request without a reply within ``timeout``
is sent again up to ``retries`` times, then [`DeviceTimeout`][twip.plants.udp.DeviceTimeout] is
raised (the
closed loop then ends the run with [`twip.closed_loop.RunLog.error`][twip.closed_loop.RunLog] set).

On a real robot the device applies the torques at once and replies with its newest
measurement; it cannot be pushed (``pushes`` are ignored) and a measurement latency
belongs to the loop's [`Sensing`][twip.closed_loop.Sensing].
"""

from __future__ import annotations

import socket
import struct
import threading
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from twip.disturbances import Push
from twip.exceptions import ShapeError, TwipError
from twip.model import STATE_SIZE
from twip.params import RobotParams
from twip.simulation import Observation, Plant, check_state

RESET = struct.Struct("<4sId9d")
STEP = struct.Struct("<4sId2d")
OBSERVE = struct.Struct("<4sI")
REPLY = struct.Struct("<4sId9d2d")
#: Largest datagram of the protocol in bytes.
MAX_MESSAGE: int = max(s.size for s in (RESET, STEP, OBSERVE, REPLY))


class DeviceTimeout(TwipError, TimeoutError):
    """The device did not answer in time."""


class UDPPlant:
    """A plant reached over UDP: send each command, wait for the device's state.

    Args:
        address: ``(host, port)`` of the device.
        params: Parameters of the robot (for the controller and the log).
        timeout: Time to wait for a reply in [s] before sending again.
        retries: How many times to send a request again before giving up.

    Raises:
        DeviceTimeout: From any call, if the device does not answer.
    """

    def __init__(self, address: tuple[str, int], params: RobotParams | None = None, *,
                 timeout: float = 0.05, retries: int = 2) -> None:
        self.params = params if params is not None else RobotParams()
        self.address = (str(address[0]), int(address[1]))
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.settimeout(self.timeout)
        self._sequence = 0
        self._last: Observation | None = None

    @property
    def time(self) -> float:
        """The device's time of the last reply in [s]."""
        return 0.0 if self._last is None else self._last.time

    def _request(self, message: bytes, sequence: int) -> Observation:
        for _ in range(self.retries + 1):
            self.socket.sendto(message, self.address)
            while True:
                try:
                    reply = self.socket.recv(MAX_MESSAGE)
                except TimeoutError:
                    break  # send again
                if len(reply) != REPLY.size:
                    continue
                magic, echoed, t, *values = REPLY.unpack(reply)
                if magic != b"STAT" or echoed != sequence:
                    continue  # a late reply to an earlier request
                state = np.array(values[:STATE_SIZE])
                applied = np.array(values[STATE_SIZE:])
                self._last = Observation(time=t, state=state, applied_torque=applied)
                return self._last
        raise DeviceTimeout(
            f"device at {self.address[0]}:{self.address[1]} did not answer within "
            f"{self.timeout:g} s ({self.retries + 1} tries): check that it runs and listens "
            "on that address, or raise timeout="
        )

    def _next(self) -> int:
        self._sequence = (self._sequence + 1) % 2**32
        return self._sequence

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Ask the device to start from ``state`` (9,) at ``time`` in [s]."""
        state = check_state(state)
        sequence = self._next()
        return self._request(RESET.pack(b"RSET", sequence, float(time), *state), sequence)

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Send torques ``tau`` [N·m] for ``duration`` [s]; return the device's reply.

        ``pushes`` are ignored: a device cannot be pushed by software.
        """
        del pushes
        torque = np.asarray(tau, dtype=np.float64)
        if torque.shape != (2,) or not np.all(np.isfinite(torque)):
            raise ShapeError(f"torques {torque!r}: expected 2 finite numbers [tau_r, tau_l] in N·m")
        sequence = self._next()
        return self._request(STEP.pack(b"STEP", sequence, float(duration), *torque), sequence)

    def observe(self) -> Observation:
        """Ask the device for its state without acting."""
        sequence = self._next()
        return self._request(OBSERVE.pack(b"OBSV", sequence), sequence)

    def close(self) -> None:
        """Close the socket."""
        self.socket.close()


class UDPDevice:
    """Serve a twip plant over UDP as a device would (a fake device, or a remote simulator).

    Args:
        plant: The plant that answers the requests.
        host: Address to listen on (``"127.0.0.1"``: this machine only).
        port: Port to listen on; 0 picks a free one (see [`address`][twip.plants.udp.UDPDevice]).

    Use it as a context manager, or [`start`][twip.plants.udp.UDPDevice.start] and
    [`stop`][twip.plants.udp.UDPDevice.stop]; it serves in a
    background thread.
    """

    def __init__(self, plant: Plant, host: str = "127.0.0.1", port: int = 0) -> None:
        self.plant = plant
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((host, port))
        self.socket.settimeout(0.05)
        self.address: tuple[str, int] = self.socket.getsockname()
        self.requests = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="twip-udp-device", daemon=True)

    def _answer(self, message: bytes) -> bytes | None:
        magic = message[:4]
        if magic == b"RSET" and len(message) == RESET.size:
            _, sequence, t, *state = RESET.unpack(message)
            observation = self.plant.reset(np.array(state), t)
        elif magic == b"STEP" and len(message) == STEP.size:
            _, sequence, duration, *tau = STEP.unpack(message)
            observation = self.plant.step(np.array(tau), duration)
        elif magic == b"OBSV" and len(message) == OBSERVE.size:
            _, sequence = OBSERVE.unpack(message)
            observation = self.plant.observe()
        else:
            return None
        return REPLY.pack(b"STAT", sequence, observation.time, *observation.state,
                          *observation.applied_torque)

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                message, sender = self.socket.recvfrom(MAX_MESSAGE)
            except TimeoutError:
                continue
            except OSError:
                break
            reply = self._answer(message)
            if reply is not None:
                self.requests += 1
                self.socket.sendto(reply, sender)

    def start(self) -> UDPDevice:
        """Start serving in the background."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)
        self.socket.close()

    def __enter__(self) -> UDPDevice:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
