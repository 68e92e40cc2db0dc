"""Tests of the generated family's feasibility rule (twip.zoo) and the table's split counts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.closed_loop import FALL_PITCH
from twip.params import RobotParams
from twip.scenarios import get_scenario
from twip.tuning import default_tuning
from twip.zoo import (
    FAMILY_SIZE,
    HOLDING_LEAN_FRACTION,
    STEADY_PUSH_FORCE,
    body_floor_lean,
    body_floor_leans,
    can_hold_the_steady_push,
    generate_family,
    holding_lean,
    is_feasible,
    steady_push_lean,
)


def test_the_steady_push_is_the_station_keeping_scenarios() -> None:
    """The rule's push is the scenario's constant push (the one longer than 0.2 s)."""
    steady = [p for p in get_scenario("station-keeping").pushes if p.duration > 0.2]
    assert len(steady) == 1 and steady[0].force == STEADY_PUSH_FORCE
    assert steady[0].height is None  # at the top of the body, 2L, as the rule assumes


def test_the_holding_lean_balances_the_moments_about_the_contact_line() -> None:
    """F (R + 2L cos φ) = m_b g L sin φ at the returned lean; inf where none holds it."""
    rng = np.random.default_rng(7)
    for robot in generate_family(12, seed=5, feasible_only=False):
        p = robot.params
        for force in rng.uniform(0.0, 0.9, 4) * p.body_mass * p.gravity:
            lean = holding_lean(p, force)
            if not math.isfinite(lean):
                assert force * p.wheel_radius >= p.body_mass * p.gravity * p.axle_to_com
                continue
            assert 0.0 <= lean < 0.5 * math.pi
            push = force * (p.wheel_radius + 2.0 * p.axle_to_com * math.cos(lean))
            gravity = p.body_mass * p.gravity * p.axle_to_com * math.sin(lean)
            assert push == pytest.approx(gravity, rel=1e-12, abs=1e-12)
            assert holding_lean(p, -force) == lean  # the magnitude, either direction
    p = RobotParams()
    assert holding_lean(p, 0.0) == 0.0
    flat = p.body_mass * p.gravity * p.axle_to_com / p.wheel_radius
    assert holding_lean(p, flat) == math.inf and holding_lean(p, 0.99 * flat) < 0.5 * math.pi


def test_the_steady_push_lean_uses_the_scaled_push() -> None:
    """The lean is the one holding 25 N × push_force_scale (the weight ratio)."""
    paper = RobotParams()
    assert default_tuning(paper).push_force_scale == 1.0
    assert steady_push_lean(paper) == holding_lean(paper, STEADY_PUSH_FORCE)
    assert can_hold_the_steady_push(paper)
    for robot in generate_family(6, feasible_only=False):
        p = robot.params
        scale = p.total_mass * p.gravity / (paper.total_mass * paper.gravity)
        assert steady_push_lean(p) == pytest.approx(holding_lean(p, STEADY_PUSH_FORCE * scale))


def test_every_robot_of_the_family_can_hold_the_steady_push() -> None:
    """Within 3/4 of the fall limit, for the zoo's seed and others."""
    assert HOLDING_LEAN_FRACTION * FALL_PITCH == pytest.approx(0.9)
    for seed in (0, 1, 2, 3):
        for robot in generate_family(FAMILY_SIZE, seed):
            assert can_hold_the_steady_push(robot.params), (seed, robot.name)
            assert steady_push_lean(robot.params) <= 0.9


def test_the_redraw_leaves_every_other_robot_as_it_was() -> None:
    """Only the infeasible draws change (zoo-06, zoo-16 of seed 0); the rest bit for bit."""
    redrawn = []
    for seed in (0, 1, 7, 28):  # seed 28 redraws three robots or more
        family = generate_family(FAMILY_SIZE, seed)
        raw = generate_family(FAMILY_SIZE, seed, feasible_only=False)
        for robot, drawn in zip(family, raw, strict=True):
            assert robot.name == drawn.name
            if is_feasible(drawn):
                assert robot == drawn and robot.redraws == 0
            else:
                assert robot != drawn and robot.redraws >= 1
                redrawn.append((seed, robot.name))
        # a shorter family is the longer one's beginning (the draws are in order)
        assert generate_family(10, seed) == family[:10]
    # zoo-06: its body meets the floor (0.26 rad) before its holding lean (0.36 rad)
    assert [name for seed, name in redrawn if seed == 0] == ["zoo-06", "zoo-16"]
    assert len([name for seed, name in redrawn if seed == 28]) >= 3
    zoo16 = generate_family(FAMILY_SIZE, 0, feasible_only=False)[16]
    assert steady_push_lean(zoo16.params) == pytest.approx(1.115, abs=5e-4)
    assert generate_family(FAMILY_SIZE, 0)[16] == generate_family(FAMILY_SIZE, 0)[16]


def test_the_table_counts_the_tuning_set_and_the_held_out_robots_apart() -> None:
    """Odd-numbered generated robots are held out; even, named and the paper's tune."""
    from twip.zoo_bench import PAPER_ROBOT, ZooResult, format_zoo_table, held_out

    assert [held_out(n) for n in ("zoo-01", "zoo-16", "zoo-23", "zoo-00")] == [
        True, False, True, False]
    assert not any(held_out(n) for n in (PAPER_ROBOT, "upkie", "cookie", "balance-bot",
                                         "zoo", "zoo-x1"))
    results = [ZooResult("zoo-00", stands=True, envelope_ratio=1.0),
               ZooResult("zoo-01", stands=True, envelope_ratio=0.5),
               ZooResult("zoo-03", stands=False, envelope_ratio=0.95),
               ZooResult(PAPER_ROBOT, stands=False)]
    table = format_zoo_table(results)
    assert "tuning set (even-numbered, named, paper): 1 of 2 stand, envelope rule 1 of 1" \
        in table
    assert "held out (odd-numbered): 1 of 2 stand, envelope rule 1 of 2" in table


def _lowest_corner(model, data, pitch: float) -> float:
    """Height in [m] of the written box's lowest corner with the body pitched by ``pitch``."""
    import itertools

    import mujoco

    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "body")
    model.body_quat[body] = [math.cos(0.5 * pitch), 0.0, math.sin(0.5 * pitch), 0.0]
    mujoco.mj_kinematics(model, data)
    geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "chassis")
    centre, frame = data.geom_xpos[geom], data.geom_xmat[geom].reshape(3, 3)
    half = model.geom_size[geom]
    return min(float((centre + frame @ (np.array(c) * half))[2])
               for c in itertools.product((-1.0, 1.0), repeat=3))


def _floor_pitch_in_mujoco(robot, sign: float) -> float:
    """The body pitch (either sign) at which the written MJCF's box first meets the floor.

    Independent of the closed form: MuJoCo's kinematics of the robot's own MJCF, the body
    pitched about the axle (+y: + leans forward), a scan at 0.01 rad and a bisection.
    """
    import mujoco

    model = mujoco.MjModel.from_xml_string(robot.to_mjcf())
    data = mujoco.MjData(model)
    below = 0.0
    for step in range(1, 158):
        pitch = min(step * 0.01, 0.5 * math.pi - 1e-9)
        if _lowest_corner(model, data, sign * pitch) <= 0.0:
            above = pitch
            for _ in range(40):
                middle = 0.5 * (below + above)
                if _lowest_corner(model, data, sign * middle) <= 0.0:
                    above = middle
                else:
                    below = middle
            return above
        below = pitch
    return math.inf


def test_the_body_floor_leans_are_where_mujoco_puts_a_corner_of_the_box_on_the_floor() -> None:
    """The closed form against MuJoCo's kinematics of each written MJCF, both ways."""
    pytest.importorskip("mujoco")
    for robot in generate_family(FAMILY_SIZE, 0, feasible_only=False):
        forward, back = body_floor_leans(robot)
        for sign, found in ((1.0, forward), (-1.0, back)):
            search = _floor_pitch_in_mujoco(robot, sign)
            if math.isinf(search):
                assert math.isinf(found), (robot.name, sign)
            else:
                assert found == pytest.approx(search, abs=1e-6), (robot.name, sign)
        assert body_floor_lean(robot) == min(forward, back)


def test_a_body_that_meets_the_floor_before_its_holding_lean_is_redrawn() -> None:
    """The family's first zoo-06 (a 1.7 m box on 9.5 cm wheels) could not hold its push."""
    raw = generate_family(FAMILY_SIZE, 0, feasible_only=False)[6]
    assert body_floor_lean(raw) == pytest.approx(0.258, abs=2e-3)
    assert steady_push_lean(raw.params) == pytest.approx(0.361, abs=2e-3)
    assert can_hold_the_steady_push(raw.params) and not is_feasible(raw)
    for seed in (0, 1, 2, 3):
        for robot in generate_family(FAMILY_SIZE, seed):
            assert is_feasible(robot), (seed, robot.name)
            body_pitch = steady_push_lean(robot.params) + robot.params.com_pitch_offset
            assert abs(body_pitch) <= HOLDING_LEAN_FRACTION * body_floor_leans(robot)[1]


def test_the_floor_margin_takes_the_body_pitch_not_the_com_line() -> None:
    """The push is held leaning back: the body frame at −(hold + δ), against the rear corner.

    Seed 4's first zoo-21 (δ = −0.012 rad) holds its push with the CoM line at 0.328 rad,
    its body at 0.316 rad, within 3/4 of its rear corner's 0.423 rad: feasible (the CoM
    line's lean against the box's pitch would have refused it).
    """
    raw = generate_family(FAMILY_SIZE, 4, feasible_only=False)[21]
    hold, delta = steady_push_lean(raw.params), raw.params.com_pitch_offset
    back = body_floor_leans(raw)[1]
    assert delta < 0.0
    assert abs(hold + delta) <= HOLDING_LEAN_FRACTION * back < hold
    assert is_feasible(raw)
