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
                                                 the torques it applied ``[τ_r, τ_l]`` [N·m]
error      ``<4sI 96s`` ``b"ERRR"``, seq,        the request was refused: why, in UTF-8
           reason                                (NUL-padded); seq 0 if it had no header
=========  ====================================  ==========================================

Both sides check every datagram. The device answers a malformed or out-of-range request
(wrong length, unknown kind, a NaN/inf torque, state or time, a duration that is not in
``(0, max_duration]``, a plant that fails) with an error reply, counts it in
`UDPDevice.rejected`, and keeps serving. The plant skips a reply that is not a
well-formed ``STAT`` with finite numbers and a time that does not go backwards, and
counts it in `UDPPlant.rejected`; an error reply to its own request raises
[`DeviceError`][twip.plants.udp.DeviceError].

Each request carries a sequence number that the reply echoes; replies to older
requests (late datagrams) are dropped. A request without a valid reply within
``timeout`` of being sent is sent again up to ``retries`` times, then
[`DeviceTimeout`][twip.plants.udp.DeviceTimeout] is raised (the closed loop then ends the run with
`twip.closed_loop.RunLog.error` set). The deadline is per request, not per
datagram: whatever arrives in the meantime (a flood of garbage included) cannot
stretch a call beyond ``timeout × (retries + 1)``.

On a real robot the device applies the torques at once and replies with its newest
measurement; it cannot be pushed (``pushes`` are ignored) and a measurement latency
belongs to the loop's [`Sensing`][twip.closed_loop.Sensing].
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time as _time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from twip.disturbances import Push
from twip.exceptions import ParameterError, TwipError
from twip.model import STATE_SIZE
from twip.params import RobotParams
from twip.simulation import Observation, Plant, check_state
from twip.validation import plant_step_inputs

RESET = struct.Struct("<4sId9d")
STEP = struct.Struct("<4sId2d")
OBSERVE = struct.Struct("<4sI")
REPLY = struct.Struct("<4sId9d2d")
ERROR = struct.Struct("<4sI96s")
#: Largest datagram of the protocol in bytes.
MAX_MESSAGE: int = max(s.size for s in (RESET, STEP, OBSERVE, REPLY, ERROR))
#: Requests the device serves, by their magic.
REQUESTS: dict[bytes, struct.Struct] = {b"RSET": RESET, b"STEP": STEP, b"OBSV": OBSERVE}
#: Longest step a device accepts by default in [s] (a step is one control tick).
MAX_DURATION: float = 1.0  # [s]


class DeviceTimeout(TwipError, TimeoutError):
    """The device did not answer in time."""


class DeviceError(TwipError, RuntimeError):
    """The device refused a request (its error reply's reason is the message)."""


class DatagramError(TwipError, ValueError):
    """A datagram is malformed or holds values out of range.

    Attributes:
        sequence: The sequence number it carried (0 if it had no header).
        reason: What was wrong, naming the field, the value and what is expected.
    """

    def __init__(self, sequence: int, reason: str) -> None:
        self.sequence = sequence
        self.reason = reason
        super().__init__(reason)

    def __reduce__(self) -> tuple[type, tuple[int, str]]:
        return (type(self), (self.sequence, self.reason))


def _finite(sequence: int, field: str, values: Sequence[float], expected: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise DatagramError(sequence, f"{field} = {list(values)!r} is invalid: expected {expected}")


def parse_request(message: bytes, max_duration: float = MAX_DURATION) -> tuple[bytes, int, tuple]:
    """Split a request datagram into its kind, sequence number and checked values.

    Args:
        message: The datagram as received.
        max_duration: Longest step accepted in [s].

    Returns:
        ``(magic, sequence, values)``: ``values`` is ``(t, state)`` for a reset (time in
        [s], state (9,)), ``(duration, tau)`` for a step (in [s] and [N·m], ``[τ_r, τ_l]``)
        and ``()`` for an observe.

    Raises:
        DatagramError: If it is too short, of an unknown kind or of the wrong length, or
            holds a NaN/inf number or a duration outside ``(0, max_duration]``.
    """
    if len(message) < OBSERVE.size:
        raise DatagramError(0, f"datagram of {len(message)} bytes: shorter than the "
                               f"{OBSERVE.size}-byte header")
    magic, sequence = OBSERVE.unpack_from(message)
    layout = REQUESTS.get(magic)
    if layout is None:
        raise DatagramError(sequence, f"request kind {magic!r} is unknown: expected one of "
                                      f"{sorted(k.decode() for k in REQUESTS)}")
    if len(message) != layout.size:
        raise DatagramError(sequence, f"{magic.decode()} of {len(message)} bytes: expected "
                                      f"{layout.size}")
    _, _, *numbers = layout.unpack(message)
    if magic == b"RSET":
        _finite(sequence, "reset time", numbers[:1], "a finite time in s")
        _finite(sequence, "reset state", numbers[1:], "9 finite numbers")
        return magic, sequence, (numbers[0], np.array(numbers[1:]))
    if magic == b"STEP":
        duration, *tau = numbers
        if not 0.0 < duration <= max_duration:  # False for NaN
            raise DatagramError(sequence, f"duration = {duration!r} is invalid: expected a "
                                          f"step in (0, {max_duration:g}] s")
        _finite(sequence, "torques", tau, "2 finite numbers [tau_r, tau_l] in N·m")
        return magic, sequence, (duration, np.array(tau))
    return magic, sequence, ()


def parse_reply(message: bytes, sequence: int, after: float | None) -> Observation:
    """Read a device's reply to request ``sequence``.

    Args:
        message: The datagram as received.
        sequence: The sequence number of the request it must answer.
        after: Device time in [s] it must not precede (the previous reply's), or None.

    Returns:
        The observation it carries.

    Raises:
        DeviceError: If it is the device's error reply to this request.
        DatagramError: If it is malformed, answers another request (``sequence`` of the
            error is then that request's), or holds a NaN/inf number or a time before
            ``after``.
    """
    if len(message) == ERROR.size and message[:4] == b"ERRR":
        _, echoed, reason = ERROR.unpack(message)
        if echoed != sequence:
            raise DatagramError(echoed, f"an error reply to request {echoed}, not {sequence}")
        raise DeviceError(reason.rstrip(b"\0").decode("utf-8", "replace"))
    if len(message) != REPLY.size or message[:4] != b"STAT":
        raise DatagramError(0, f"reply of {len(message)} bytes starting {message[:4]!r}: "
                               f"expected {REPLY.size} bytes starting b'STAT'")
    _, echoed, t, *values = REPLY.unpack(message)
    if echoed != sequence:
        raise DatagramError(echoed, f"a reply to request {echoed}, not {sequence}")
    _finite(sequence, "device time", [t], "a finite time in s")
    _finite(sequence, "device state", values[:STATE_SIZE], "9 finite numbers")
    _finite(sequence, "applied torques", values[STATE_SIZE:], "2 finite numbers in N·m")
    if after is not None and t < after:
        raise DatagramError(sequence, f"device time = {t!r} is invalid: expected a time "
                                      f"not before the previous reply's {after!r} s")
    return Observation(time=t, state=np.array(values[:STATE_SIZE]),
                       applied_torque=np.array(values[STATE_SIZE:]))


class UDPPlant:
    """A plant reached over UDP: send each command, wait for the device's state.

    Args:
        address: ``(host, port)`` of the device.
        params: Parameters of the robot (for the controller and the log).
        timeout: Time to wait for a valid reply in [s] after each send.
        retries: How many times to send a request again before giving up.
        clock: Monotonic clock in [s] that times the deadlines (``time.monotonic``).

    Attributes:
        rejected: Replies skipped because they were malformed, out of range or went
            back in time (late replies to earlier requests are not counted).
        last_rejection: Why the newest of them was skipped, or None.

    Raises:
        DeviceTimeout: From any call, if the device does not answer in time.
        DeviceError: From any call, if the device refuses the request.
    """

    def __init__(self, address: tuple[str, int], params: RobotParams | None = None, *,
                 timeout: float = 0.05, retries: int = 2,
                 clock: Callable[[], float] = _time.monotonic) -> None:
        self.params = params if params is not None else RobotParams()
        self.address = (str(address[0]), int(address[1]))
        self.timeout = float(timeout)
        if not self.timeout > 0:
            raise ParameterError("timeout", timeout, "a reply timeout > 0 s")
        self.retries = int(retries)
        self.clock = clock
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.settimeout(self.timeout)
        self.rejected = 0
        self.last_rejection: str | None = None
        self._sequence = 0
        self._last: Observation | None = None

    @property
    def time(self) -> float:
        """The device's time of the last reply in [s]."""
        return 0.0 if self._last is None else self._last.time

    def _receive(self, sequence: int, deadline: float, after: float | None) -> Observation | None:
        """The first valid reply to ``sequence`` before ``deadline``, or None."""
        while (remaining := deadline - self.clock()) > 0:
            self.socket.settimeout(remaining)
            try:
                reply = self.socket.recv(MAX_MESSAGE + 1)  # a longer one shows as too long
            except TimeoutError:
                return None
            try:
                return parse_reply(reply, sequence, after)
            except DatagramError as error:
                if error.sequence == sequence or error.sequence == 0:
                    self.rejected += 1
                    self.last_rejection = error.reason
                # else a late reply to an earlier request: dropped
        return None

    def _request(self, message: bytes, sequence: int, after: float | None) -> Observation:
        rejected = self.rejected
        for _ in range(self.retries + 1):
            self.socket.sendto(message, self.address)
            observation = self._receive(sequence, self.clock() + self.timeout, after)
            if observation is not None:
                self._last = observation
                return observation
        skipped = ""
        if self.rejected > rejected:
            skipped = (f"; {self.rejected - rejected} invalid replies skipped (last: "
                       f"{self.last_rejection})")
        raise DeviceTimeout(
            f"device at {self.address[0]}:{self.address[1]} did not answer within "
            f"{self.timeout:g} s ({self.retries + 1} tries){skipped}: check that it runs and "
            "listens on that address, or raise timeout="
        )

    def _next(self) -> int:
        self._sequence = self._sequence % (2**32 - 1) + 1  # 1 .. 2**32 - 1; 0 means none
        return self._sequence

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Ask the device to start from ``state`` (9,) at ``time`` in [s]."""
        state = check_state(state)
        if not math.isfinite(time):
            raise ParameterError("time", time, "a finite reset time in s")
        sequence = self._next()
        return self._request(RESET.pack(b"RSET", sequence, float(time), *state), sequence,
                             None)

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Send torques ``tau`` ``[τ_r, τ_l]`` [N·m] for ``duration`` [s]; return the reply.

        ``pushes`` are ignored: a device cannot be pushed by software.
        """
        del pushes
        torque, seconds = plant_step_inputs(tau, duration, None)  # the device saturates
        sequence = self._next()
        return self._request(STEP.pack(b"STEP", sequence, seconds, *torque), sequence,
                             self._after())

    def observe(self) -> Observation:
        """Ask the device for its state without acting."""
        sequence = self._next()
        return self._request(OBSERVE.pack(b"OBSV", sequence), sequence, self._after())

    def _after(self) -> float | None:
        return None if self._last is None else self._last.time

    def close(self) -> None:
        """Close the socket."""
        self.socket.close()


class UDPDevice:
    """Serve a twip plant over UDP as a device would (a fake device, or a remote simulator).

    Args:
        plant: The plant that answers the requests.
        host: Address to listen on (``"127.0.0.1"``: this machine only).
        port: Port to listen on; 0 picks a free one (see `address`).
        max_duration: Longest step it accepts in [s].

    Attributes:
        requests: Requests answered with the plant's state.
        rejected: Requests answered with an error reply (malformed, out of range, or
            failed in the plant).
        last_rejection: Why the newest of them was refused, or None.

    Use it as a context manager, or `start` and `stop`; it serves in a
    background thread, which no datagram ends.
    """

    def __init__(self, plant: Plant, host: str = "127.0.0.1", port: int = 0, *,
                 max_duration: float = MAX_DURATION) -> None:
        if not 0 < max_duration < math.inf:
            raise ParameterError("max_duration", max_duration, "a finite step duration > 0 s")
        self.plant = plant
        self.max_duration = float(max_duration)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((host, port))
        self.socket.settimeout(0.05)
        self.address: tuple[str, int] = self.socket.getsockname()
        self.requests = 0
        self.rejected = 0
        self.last_rejection: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="twip-udp-device", daemon=True)

    def _answer(self, message: bytes) -> bytes:
        """The reply to ``message``: the plant's state, or an error reply (never raises)."""
        sequence = 0
        try:
            magic, sequence, values = parse_request(message, self.max_duration)
            if magic == b"RSET":
                observation = self.plant.reset(values[1], values[0])
            elif magic == b"STEP":
                observation = self.plant.step(values[1], values[0])
            else:
                observation = self.plant.observe()
            state = check_state(observation.state)
            applied = np.asarray(observation.applied_torque, dtype=np.float64)
            _finite(sequence, "applied torques", list(applied), "2 finite numbers in N·m")
            reply = REPLY.pack(b"STAT", sequence, observation.time, *state, *applied)
        except Exception as error:  # any failure is a reply; the thread lives
            if isinstance(error, DatagramError):
                sequence = error.sequence
            self.rejected += 1
            self.last_rejection = f"{type(error).__name__}: {error}"
            reason = self.last_rejection.encode("utf-8")[:ERROR.size - 8]
            return ERROR.pack(b"ERRR", sequence, reason)
        self.requests += 1
        return reply

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                message, sender = self.socket.recvfrom(MAX_MESSAGE + 1)
            except TimeoutError:
                continue
            except OSError:
                break
            reply = self._answer(message)
            try:
                self.socket.sendto(reply, sender)
            except OSError:
                continue  # the sender went away; keep serving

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

    @property
    def serving(self) -> bool:
        """Whether the serving thread runs."""
        return self._thread.is_alive()

    def __enter__(self) -> UDPDevice:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
