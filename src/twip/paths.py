r"""Planar paths of circular arcs, and the references that follow them.

The paper's path (Section IV-C, Fig. 5) is "composed of four quarter circles with the
same radius of 1.43 m"; its shape is not given in the text. [`ArcPath`][twip.paths.ArcPath]
describes
any chain of tangent arcs by a radius and a sequence of turns; the default is the
S-like bump *left, right, right, left* from the origin heading along +x:

```text
y                 (2r, 2r)
^            .---->----.
|          /  right  right \
|   (r, r) ^               v (3r, r)
|   left  /                 \  left
+--->----'                   '---->---  x
(0, 0)                             (4r, 0)
```

The heading goes 0 → π/2 → 0 → −π/2 → 0, so the yaw reference of Fig. 6 is a bump,
and the yaw-rate reference jumps between ±v/r at each junction (the "sudden changes
in the reference" the paper mentions). A constant-curvature arc of curvature
$\kappa$ from the pose $(x_0, y_0, h_0)$ reaches, after an arc length
$\sigma$,

$$
h = h_0 + \kappa\sigma, \quad
x = x_0 + \frac{\sin h - \sin h_0}{\kappa}, \quad
y = y_0 - \frac{\cos h - \cos h_0}{\kappa}.
$$

Two references are built from a path:

- [`build_yaw_rate_reference`][twip.paths.build_yaw_rate_reference]: the paper's open-loop
  conversion: a constant
  forward speed from a start time and the yaw rate $\pm v/r$ of each arc in
  turn (a [`CommandReference`][twip.references.CommandReference]); no position feedback.
- [`PurePursuitReference`][twip.paths.PurePursuitReference]: a feedback
  [`ReferenceGenerator`][twip.references.ReferenceGenerator]
  that steers toward a point ``lookahead`` metres ahead on the path from the robot's
  measured position (pure pursuit, curvature $2\sin\alpha / l_d$).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.config_io import record_from_dict, record_to_dict
from twip.exceptions import ParameterError
from twip.model import State
from twip.references import Body, CommandReference, Profile, RobotScales

FloatArray = NDArray[np.float64]

#: Turn names and their curvature signs (left = counter-clockwise seen from above).
TURN_SIGNS: dict[str, float] = {"left": 1.0, "right": -1.0, "straight": 0.0}

#: Spacing of the polyline used for the closest-point search, in [m].
POLYLINE_SPACING: float = 0.01


@dataclass(frozen=True)
class ArcPath:
    """A chain of tangent circular arcs of one radius.

    Attributes:
        radius: Radius of every arc in [m] (the paper's 1.43 m).
        turns: Direction of each arc: ``"left"``, ``"right"`` or ``"straight"`` (a
            straight segment as long as one arc).
        turn_angle: Angle turned by each arc in [rad] (π/2: quarter circles).
        start: Start point ``(x, y)`` in [m].
        heading: Start heading in [rad] (0: along +x).
    """

    radius: float = 1.43
    turns: tuple[str, ...] = ("left", "right", "right", "left")
    turn_angle: float = math.pi / 2.0
    start: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0

    def __post_init__(self) -> None:
        for name in ("radius", "turn_angle", "heading"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"path.{name}", value, "a real number")
            if not math.isfinite(value):
                raise ParameterError(f"path.{name}", value, "a finite number")
            object.__setattr__(self, name, float(value))
        if self.radius <= 0.0:
            raise ParameterError("path.radius", self.radius, "a radius > 0 m")
        if self.turn_angle <= 0.0:
            raise ParameterError("path.turn_angle", self.turn_angle, "an angle > 0 rad")
        turns = tuple(self.turns)
        if not turns or any(t not in TURN_SIGNS for t in turns):
            raise ParameterError(
                "path.turns", self.turns, f"a non-empty sequence of {', '.join(TURN_SIGNS)}"
            )
        object.__setattr__(self, "turns", turns)
        try:
            start = tuple(float(v) for v in self.start)
        except (TypeError, ValueError):
            raise ParameterError("path.start", self.start, "two numbers (x, y) in m") from None
        if len(start) != 2 or not all(math.isfinite(v) for v in start):
            raise ParameterError("path.start", self.start, "two finite numbers (x, y) in m")
        object.__setattr__(self, "start", start)
        # segment table: start arc length, curvature, start pose
        length = self.radius * self.turn_angle
        curvatures = np.array([TURN_SIGNS[t] / self.radius for t in turns])
        s0 = length * np.arange(len(turns))
        poses = np.zeros((len(turns) + 1, 3))
        poses[0] = (*start, self.heading)
        for i, kappa in enumerate(curvatures):
            poses[i + 1] = _advance(poses[i], kappa, length)
        object.__setattr__(self, "_segment_length", length)
        object.__setattr__(self, "_curvatures", curvatures)
        object.__setattr__(self, "_segment_start", s0)
        object.__setattr__(self, "_poses", poses)
        spacing_count = max(2, math.ceil(self.length / POLYLINE_SPACING) + 1)
        s_grid = np.linspace(0.0, self.length, spacing_count)
        x, y, _ = self.pose(s_grid)
        object.__setattr__(self, "_grid_s", s_grid)
        object.__setattr__(self, "_grid_xy", np.column_stack([x, y]))

    # --- geometry ----------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Total arc length in [m]."""
        return self._segment_length * len(self.turns)  # type: ignore[attr-defined]

    @property
    def curvatures(self) -> FloatArray:
        """Signed curvature of each segment in [1/m] (positive turns left)."""
        return self._curvatures.copy()  # type: ignore[attr-defined]

    @property
    def junctions(self) -> FloatArray:
        """Arc length at the start of each segment and at the end, in [m]."""
        return np.append(self._segment_start, self.length)  # type: ignore[attr-defined]

    @property
    def end_pose(self) -> tuple[float, float, float]:
        """End point ``(x, y)`` in [m] and end heading in [rad]."""
        x, y, h = self._poses[-1]  # type: ignore[attr-defined]
        return float(x), float(y), float(h)

    def pose(self, s: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return ``(x, y, heading)`` at arc lengths ``s`` in [m].

        Beyond the ends the path continues straight along its end headings, so that a
        lookahead point past the end is still defined.

        Args:
            s: Arc lengths in [m], any shape.

        Returns:
            x and y in [m] and heading in [rad], each of the shape of ``s``.
        """
        s = np.asarray(s, dtype=np.float64)
        L = self._segment_length  # type: ignore[attr-defined]
        poses = self._poses  # type: ignore[attr-defined]
        count = len(self.turns)
        index = np.clip(np.floor(s / L).astype(int), 0, count - 1)
        sigma = s - index * L
        before = s < 0.0
        after = s > self.length
        sigma = np.where(before, 0.0, np.where(after, L, sigma))
        x0, y0, h0 = poses[index, 0], poses[index, 1], poses[index, 2]
        kappa = self._curvatures[index]  # type: ignore[attr-defined]
        h = h0 + kappa * sigma
        turning = np.abs(kappa) > 0.0
        safe = np.where(turning, kappa, 1.0)
        x = np.where(turning, x0 + (np.sin(h) - np.sin(h0)) / safe, x0 + sigma * np.cos(h0))
        y = np.where(turning, y0 - (np.cos(h) - np.cos(h0)) / safe, y0 + sigma * np.sin(h0))
        # straight extensions past the ends
        extra = np.where(before, s, np.where(after, s - self.length, 0.0))
        x = x + extra * np.cos(h)
        y = y + extra * np.sin(h)
        return x, y, h

    def curvature(self, s: Any) -> FloatArray:
        """Return the signed curvature in [1/m] at arc lengths ``s`` in [m] (0 past the ends)."""
        s = np.asarray(s, dtype=np.float64)
        L = self._segment_length  # type: ignore[attr-defined]
        index = np.clip(np.floor(s / L).astype(int), 0, len(self.turns) - 1)
        inside = (s >= 0.0) & (s <= self.length)
        return np.where(inside, self._curvatures[index], 0.0)  # type: ignore[attr-defined]

    def polyline(self, spacing: float = POLYLINE_SPACING) -> FloatArray:
        """Return (n, 2) points ``[x, y]`` in [m] along the path, at most ``spacing`` apart."""
        count = max(2, math.ceil(self.length / spacing) + 1)
        x, y, _ = self.pose(np.linspace(0.0, self.length, count))
        return np.column_stack([x, y])

    def closest_point(
        self, x: float, y: float, window: tuple[float, float] | None = None
    ) -> tuple[float, float, float, float]:
        """Return the point of the path closest to ``(x, y)``.

        Args:
            x: Query point x in [m].
            y: Query point y in [m].
            window: Optional ``(s_min, s_max)`` in [m] to restrict the search to.

        Returns:
            ``(s, x_c, y_c, distance)``: arc length of the closest point in [m], its
            coordinates in [m] and its distance to the query point in [m].
        """
        s_grid = self._grid_s  # type: ignore[attr-defined]
        points = self._grid_xy  # type: ignore[attr-defined]
        if window is not None:
            first = int(np.searchsorted(s_grid, window[0]))
            last = int(np.searchsorted(s_grid, window[1]))
            lo = min(max(first - 1, 0), len(s_grid) - 2)
            hi = min(max(last + 1, lo + 2), len(s_grid))
            s_grid, points = s_grid[lo:hi], points[lo:hi]
        a, b = points[:-1], points[1:]
        ab = b - a
        ap = np.array([x, y]) - a
        denom = np.einsum("ij,ij->i", ab, ab)
        frac = np.clip(np.einsum("ij,ij->i", ap, ab) / np.where(denom > 0, denom, 1.0), 0.0, 1.0)
        foot = a + frac[:, None] * ab
        d2 = np.einsum("ij,ij->i", foot - (x, y), foot - (x, y))
        i = int(np.argmin(d2))
        s = float(s_grid[i] + frac[i] * (s_grid[i + 1] - s_grid[i]))
        return s, float(foot[i, 0]), float(foot[i, 1]), float(math.sqrt(d2[i]))

    # --- files ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Return the path as a plain dict."""
        return record_to_dict(self)

    @classmethod
    def from_dict(cls, mapping: dict[str, Any]) -> ArcPath:
        """Build a path from a dict; missing keys take the defaults."""
        return record_from_dict(cls, mapping, where="[path]")


def _advance(pose: FloatArray, kappa: float, length: float) -> FloatArray:
    x0, y0, h0 = pose
    if kappa == 0.0:
        return np.array([x0 + length * math.cos(h0), y0 + length * math.sin(h0), h0])
    h = h0 + kappa * length
    return np.array(
        [x0 + (math.sin(h) - math.sin(h0)) / kappa, y0 - (math.cos(h) - math.cos(h0)) / kappa, h]
    )


def _check_speed(speed: float, start_time: float) -> None:
    if not (math.isfinite(speed) and speed > 0.0):
        raise ParameterError("speed", speed, "a forward speed > 0 m/s")
    if not (math.isfinite(start_time) and start_time >= 0.0):
        raise ParameterError("start_time", start_time, "a start time >= 0 s")


def build_speed_profile(path: ArcPath, speed: float, start_time: float) -> Profile:
    """Return the forward-velocity command: ``speed`` in [m/s] while on the path, else 0.

    The robot is commanded from ``start_time`` in [s] for ``path.length / speed``
    seconds, then to stop.
    """
    _check_speed(speed, start_time)
    end = start_time + path.length / speed
    return Profile((0.0, start_time, start_time, end, end), (0.0, 0.0, speed, speed, 0.0))


def build_yaw_rate_reference(
    path: ArcPath, params: RobotScales, speed: float = 0.5, start_time: float = 1.0,
) -> CommandReference:
    r"""Return the paper's open-loop conversion of a path into commands.

    The forward velocity is ``speed`` from ``start_time`` until the path's length is
    covered; the yaw rate is $\kappa_i v$ on arc i (±v/r), so that the yaw
    reference (its integral plus the path's start heading) is the path's heading at
    the distance a robot moving exactly at the commanded speed would have covered.

    Args:
        path: The path.
        params: The robot's [`RobotParams`][twip.params.RobotParams] (its L and R, see
            [`CommandReference.for_robot`][twip.references.CommandReference.for_robot]).
        speed: Forward speed in [m/s] (the paper's 0.5).
        start_time: Time the robot sets off in [s] (the paper's 1 s).
    """
    velocity = build_speed_profile(path, speed, start_time)
    junction_times = start_time + path.junctions / speed
    times: list[float] = [0.0, start_time]
    values: list[float] = [0.0, 0.0]
    for t0, t1, kappa in zip(
        junction_times[:-1], junction_times[1:], path.curvatures, strict=True
    ):
        times += [float(t0), float(t1)]
        values += [float(kappa * speed)] * 2
    times.append(float(junction_times[-1]))
    values.append(0.0)
    return CommandReference.for_robot(params, velocity, Profile(tuple(times), tuple(values)),
                                      initial_yaw=path.heading)


class PurePursuitReference:
    r"""Feedback path following: pure pursuit on the measured position.

    Implements [`twip.references.ReferenceGenerator`][twip.references.ReferenceGenerator]. Until
    ``start_time`` the
    robot stands still; then the forward velocity follows the measured progress along
    the path: ``speed``, reduced near the end to ``stop_gain`` times the arc length
    left, so that the robot stops at the path's end wherever it is at that time. The
    yaw rate steers toward the point ``lookahead`` metres of arc length
    ahead of the robot's closest point on the path:

    $$
    \kappa = \frac{2\sin\alpha}{l_d}, \qquad \dot\psi^{ref}_k = \kappa\,\dot s^{ref}_k,
    $$

    with $\alpha$ the angle from the heading to the lookahead point and
    $l_d$ its distance. The yaw reference starts at the measured yaw and
    integrates that rate over the horizon, so the yaw loop acts on the rate. The
    closest-point search is restricted to a window around the last progress, so that
    a path that comes back near itself is not short-cut;
    [`reset`][twip.paths.PurePursuitReference.reset] forgets it.

    Args:
        path: The path to follow.
        speed: Forward speed in [m/s].
        start_time: Time the robot sets off in [s].
        lookahead: Lookahead arc length in [m].
        com_height: Body CoM height reference in [m]: the robot's axle-to-CoM distance
            L (``params.axle_to_com``). Required: no default robot is assumed.
        stop_gain: Speed per metre of arc length left near the end, in [1/s].
    """

    def __init__(
        self,
        path: ArcPath,
        speed: float = 0.5,
        start_time: float = 1.0,
        lookahead: float = 0.4,
        com_height: float | None = None,
        stop_gain: float = 1.0,
    ) -> None:
        _check_speed(speed, start_time)
        if com_height is None:
            raise ParameterError("PurePursuitReference.com_height", None,
                                 "the robot's axle-to-CoM distance L in [m] "
                                 "(params.axle_to_com): no default robot is assumed")
        if not (math.isfinite(stop_gain) and stop_gain > 0.0):
            raise ParameterError("stop_gain", stop_gain, "a gain > 0 1/s")
        if not (math.isfinite(lookahead) and lookahead > 0.0):
            raise ParameterError("lookahead", lookahead, "a lookahead distance > 0 m")
        self.path = path
        self.speed = float(speed)
        self.start_time = float(start_time)
        self.lookahead = float(lookahead)
        self.com_height = float(com_height)
        self.velocity = build_speed_profile(path, speed, start_time)
        self.stop_gain = float(stop_gain)
        self._progress = 0.0

    def reset(self) -> None:
        """Forget the progress along the path."""
        self._progress = 0.0

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        """Return the (len(times), 8) body reference at ``times`` in [s] for ``state`` (9,)."""
        times = np.asarray(times, dtype=np.float64)
        out = np.zeros((len(times), len(Body)))
        out[:, Body.Z] = self.com_height
        x, y, psi = state[State.X], state[State.Y], state[State.PSI]
        if times[0] < self.start_time:
            velocity = self.velocity(times)
            out[:, Body.S] = self.velocity.integral(times)
            out[:, Body.DS] = velocity
            out[:, Body.PSI] = self.path.heading
            return out
        window = (self._progress - 0.2, self._progress + 2.0 * self.lookahead + 0.5)
        s, _, _, _ = self.path.closest_point(x, y, window)
        self._progress = max(self._progress, s)
        # the speed follows the measured progress, not the clock: cruise at `speed`, then
        # slow down in proportion to the arc length left, to stop at the path's end
        remaining = self.path.length - self._progress - self.speed * (times - times[0])
        velocity = np.minimum(self.speed, self.stop_gain * np.maximum(remaining, 0.0))
        out[:, Body.DS] = velocity
        steps = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(times)
        out[:, Body.S] = self._progress + np.concatenate([[0.0], np.cumsum(steps)])
        lx, ly, _ = self.path.pose(self._progress + self.lookahead)
        dx, dy = float(lx) - x, float(ly) - y
        distance = math.hypot(dx, dy)
        alpha = math.atan2(dy, dx) - psi
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        kappa = 2.0 * math.sin(alpha) / max(distance, 1e-6)
        rate = kappa * velocity
        out[:, Body.DPSI] = rate
        increments = 0.5 * (rate[1:] + rate[:-1]) * np.diff(times)
        out[:, Body.PSI] = psi + np.concatenate([[0.0], np.cumsum(increments)])
        return out
