"""Tests of the path geometry and the path references."""

import math

import numpy as np
import pytest

from twip import ParameterError, RobotParams, make_state
from twip.paths import ArcPath, PurePursuitReference, build_yaw_rate_reference
from twip.references import Body

RADIUS = 1.43


@pytest.fixture
def path():
    return ArcPath()


def test_default_path_is_four_quarter_circles(path):
    """The default path is left, right, right, left quarter circles of radius 1.43 m."""
    assert path.turns == ("left", "right", "right", "left")
    np.testing.assert_allclose(path.curvatures, [1 / RADIUS, -1 / RADIUS, -1 / RADIUS, 1 / RADIUS])
    assert path.length == pytest.approx(4 * math.pi / 2 * RADIUS)
    assert path.end_pose == pytest.approx((4 * RADIUS, 0.0, 0.0), abs=1e-12)


def test_path_is_continuous_at_junctions(path):
    """Position and heading are continuous across every junction."""
    eps = 1e-7
    for s in path.junctions[1:-1]:
        x0, y0, h0 = path.pose(s - eps)
        x1, y1, h1 = path.pose(s + eps)
        assert math.hypot(x1 - x0, y1 - y0) < 10 * eps
        assert abs(h1 - h0) < 10 * eps


def test_heading_is_tangent(path):
    """The heading is the direction of the path's derivative."""
    s = np.linspace(0.01, path.length - 0.01, 50)
    eps = 1e-6
    x0, y0, h = path.pose(s)
    x1, y1, _ = path.pose(s + eps)
    np.testing.assert_allclose(np.arctan2(y1 - y0, x1 - x0), h, atol=1e-5)


def test_arcs_have_the_right_radius(path):
    """Every point of arc i is at distance r from that arc's centre."""
    for start, kappa in zip(path.junctions[:-1], path.curvatures, strict=True):
        x0, y0, h0 = (float(v) for v in path.pose(start))
        sign = math.copysign(1.0, kappa)
        centre = np.array([x0 - sign * RADIUS * math.sin(h0), y0 + sign * RADIUS * math.cos(h0)])
        x, y, _ = path.pose(np.linspace(start, start + math.pi / 2 * RADIUS, 20))
        np.testing.assert_allclose(np.hypot(x - centre[0], y - centre[1]), RADIUS, atol=1e-12)


def test_path_extends_straight_past_the_end(path):
    """Past the end the path goes straight on along the end heading."""
    x, y, h = path.pose(path.length + 0.5)
    assert (float(x), float(y), float(h)) == pytest.approx((4 * RADIUS + 0.5, 0.0, 0.0), abs=1e-12)


def test_closest_point(path):
    """A point 0.1 m off the path is 0.1 m from its closest point, which lies on the path."""
    s = 3.0
    x, y, h = (float(v) for v in path.pose(s))
    qx, qy = x - 0.1 * math.sin(h), y + 0.1 * math.cos(h)
    s_c, x_c, y_c, distance = path.closest_point(qx, qy)
    assert distance == pytest.approx(0.1, abs=1e-4)
    assert s_c == pytest.approx(s, abs=0.01)
    assert math.hypot(x_c - x, y_c - y) < 0.01


def test_polyline_spacing(path):
    """The polyline starts and ends at the path's ends with points at most 1 cm apart."""
    points = path.polyline(0.01)
    assert np.max(np.hypot(*np.diff(points, axis=0).T)) <= 0.01 + 1e-12
    np.testing.assert_allclose(points[-1], path.end_pose[:2], atol=1e-12)


def test_yaw_rate_reference(path):
    """The open-loop reference turns at ±v/r on each arc and its yaw is the path heading."""
    reference = build_yaw_rate_reference(path, RobotParams(), speed=0.5, start_time=1.0)
    arc_time = math.pi / 2 * RADIUS / 0.5
    mid = 1.0 + arc_time * (np.arange(4) + 0.5)
    rows = reference.body_reference(mid, make_state())
    np.testing.assert_allclose(rows[:, Body.DPSI], 0.5 / RADIUS * np.array([1, -1, -1, 1]))
    np.testing.assert_allclose(rows[:, Body.DS], 0.5)
    ends = 1.0 + arc_time * np.arange(5)
    _, _, headings = path.pose(path.junctions)
    np.testing.assert_allclose(reference.body_reference(ends, make_state())[:, Body.PSI], headings,
                               atol=1e-9)
    after = reference.body_reference(np.array([0.5, ends[-1] + 1.0]), make_state())
    np.testing.assert_allclose(after[:, Body.DS], 0.0)
    assert after[1, Body.S] == pytest.approx(path.length)


def test_pure_pursuit_turns_toward_the_path():
    """A robot right of a straight path, heading along it, is told to turn left."""
    straight = ArcPath(radius=5.0, turns=("straight",))
    reference = PurePursuitReference(straight, speed=0.5, start_time=0.0, lookahead=0.5,
                                     com_height=RobotParams().axle_to_com)
    rows = reference.body_reference(np.array([1.0, 1.1]), make_state(x=1.0, y=-0.2))
    assert np.all(rows[:, Body.DPSI] > 0.0)
    assert rows[1, Body.PSI] > rows[0, Body.PSI] == 0.0


def test_pure_pursuit_on_an_arc_matches_curvature(path):
    """On the first arc, aligned with it, the yaw-rate command is close to v/r."""
    reference = PurePursuitReference(path, speed=0.5, start_time=0.0, lookahead=0.4,
                                     com_height=RobotParams().axle_to_com)
    x, y, h = (float(v) for v in path.pose(1.0))
    reference._progress = 0.9
    rows = reference.body_reference(np.array([2.0]), make_state(x=x, y=y, psi=h))
    assert rows[0, Body.DPSI] == pytest.approx(0.5 / RADIUS, rel=0.02)


def test_pure_pursuit_before_start_holds():
    """Before the start time the reference is at rest with the start heading."""
    reference = PurePursuitReference(ArcPath(heading=0.3), start_time=1.0,
                                     com_height=RobotParams().axle_to_com)
    row = reference.body_reference(np.array([0.5]), make_state(psi=0.3))[0]
    assert row[Body.DS] == 0.0
    assert row[Body.DPSI] == 0.0
    assert row[Body.PSI] == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"radius": 0.0}, "path.radius"),
        ({"turns": ("up",)}, "path.turns"),
        ({"turns": ()}, "path.turns"),
        ({"turn_angle": -1.0}, "path.turn_angle"),
        ({"start": (0.0,)}, "path.start"),
    ],
)
def test_invalid_path_raises(changes, field):
    """Invalid path parameters raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=field):
        ArcPath(**changes)


def test_invalid_speed_raises(path):
    """A non-positive path speed raises ParameterError."""
    with pytest.raises(ParameterError, match="speed"):
        build_yaw_rate_reference(path, RobotParams(), speed=0.0)


def test_path_dict_round_trip(path):
    """A path survives to_dict and from_dict."""
    assert ArcPath.from_dict(path.to_dict()) == path
