"""benchmarks/catch_feasibility.py: its planar dynamics are eq. (2)'s, its optimum replays.

The dynamics against [`TWIPModel`][twip.model.TWIPModel] at random states (accelerations,
the summed tangential and normal ground forces, to 1e-9) and against the cone's load
[`normal_load`][twip.ground_aware.normal_load]; the optimal catch (CasADi, skipped
without it) replayed on the full model.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from twip.ground_aware import normal_load
from twip.model import TWIPModel
from twip.params import RobotParams

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "catch_feasibility.py"


def _script():
    spec = importlib.util.spec_from_file_location("catch_feasibility", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("catch_feasibility", module)
    spec.loader.exec_module(module)
    return module


cf = _script()

#: A spread robot (every spread field off nominal) with rolling resistance on.
SPREAD = RobotParams().replace(body_mass=12.3, body_inertia_yy=1.3, axle_to_com=0.44,
                               wheel_radius=0.095, wheel_mass=2.6, motor_viscous_friction=0.07)


@pytest.mark.parametrize("seed", range(5))
def test_planar_dynamics_are_the_models(seed: int) -> None:
    """At random states and pushes the planar terms are TWIPModel's and the cone's load."""
    rng = np.random.default_rng(seed)
    model = TWIPModel(SPREAD)
    R = SPREAD.wheel_radius
    for _ in range(40):
        phi, dphi = rng.uniform(-1.2, 1.2), rng.uniform(-4.0, 4.0)
        v, tau = rng.uniform(-3.5, 3.5), rng.uniform(-12.0, 12.0)
        force = rng.uniform(-150.0, 150.0, 3)
        point = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05),
                          rng.uniform(0.0, 1.2)])
        q, dq = [phi, 0.0, 0.0], [dphi, v / R, v / R]
        qdd = model.accelerations(q, dq, [tau, tau], force, point)
        ground = model.ground_forces(q, dq, [tau, tau], force, point)
        dv, ddphi, f, n = cf.planar_dynamics(SPREAD, phi, dphi, v, tau,
                                             (force[0], force[2], point[0], point[2]))
        assert ddphi == pytest.approx(qdd[0], abs=1e-9)
        assert dv == pytest.approx(0.5 * R * (qdd[1] + qdd[2]), abs=1e-9)
        # the lateral offset yaws the robot and splits the forces, not their sums
        assert 2.0 * f == pytest.approx(float(ground.tangential.sum()), abs=1e-9)
        assert n == pytest.approx(float(ground.normal.sum()), abs=1e-9)
        assert n == pytest.approx(normal_load(SPREAD, phi, dphi, ddphi, force[2]), abs=1e-9)


def test_failing_push_is_the_first_unrecovered() -> None:
    """A failing trial's push is its first unrecovered one; a passing trial has none."""
    assert cf.failing_push({"success": True, "recovered": [True] * 4}) is None
    assert cf.failing_push({"success": False, "recovered": [True, True, False, False]}) == 2
    assert cf.failing_push(None) is None


def test_best_catch_replays_on_the_full_model() -> None:
    """The optimum keeps its bounds, replays on the full model, and a longer catch needs less."""
    pytest.importorskip("casadi")
    params = RobotParams()
    push = cf.PlanarPush(forward=60.0, up=-20.0, point_forward=0.0,
                         point_up=2.0 * params.axle_to_com, start=0.0, duration=0.1)
    state = [0.0, 0.0, 0.0]
    best = cf.least_friction_catch(params, push, state, horizon=1.0, step=0.02)
    assert best.ratio is not None, best.status
    assert best.motor <= params.max_motor_speed + 1e-6
    assert best.torque <= params.max_torque + 1e-6
    ratio, end = cf.replay(params, push, state, best.torques, step=0.02)
    assert ratio == pytest.approx(best.ratio, rel=2e-2)
    assert abs(end[0]) < 2.0 * cf.REST_PITCH and abs(end[2]) < 2.0 * cf.REST_SPEED
    # a longer catch can only need less friction: the same catch, then rest, is one of them
    longer = cf.least_friction_catch(params, push, state, horizon=1.5, step=0.02)
    assert longer.ratio is not None and longer.ratio <= best.ratio + 1e-6
