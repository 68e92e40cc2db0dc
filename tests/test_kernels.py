"""The numba-compiled kernels equal the same source run as plain numpy."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

import twip._jit as jit
from twip import Push, RobotParams, TWIPModel, make_state
from twip.decomposition import StackedModel
from twip.disturbances import breakpoints, push_rows
from twip.model import advance_plant, ground_reaction, integrate_dopri, state_rate
from twip.mpc import DMDMPC, CondensedQP, MPCConfig
from twip.mpc.horizon import fill_tick
from twip.references import command_reference_horizon

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="kernels are not compiled (TWIP_NO_NUMBA)")


def _python(function):
    """The plain-Python function behind a numba dispatcher."""
    return getattr(function, "py_func", function)


def random_tick(rng: np.random.Generator, controller: DMDMPC):
    q = np.array([rng.uniform(-0.4, 0.4), *rng.uniform(-5.0, 5.0, 2)])
    dq = rng.uniform(-3.0, 3.0, 3)
    x_ref = command_reference_horizon(rng.uniform(-1, 1), rng.uniform(-1, 1),
                                      controller.config.horizon, 0.1, com_height=0.5)
    return controller._tick(q, dq, x_ref, float(rng.uniform(-1, 1)))


@pytest.mark.parametrize("switches", [{}, {"couple_body_wheels": False},
                                      {"kinematics_form": "position"},
                                      {"friction_cone": False, "motor_speed_limit": False}])
def test_condensed_update_compiled_equals_numpy(switches) -> None:
    """The compiled condensed update gives the numpy source's H, g, C and bounds to 1e-12."""
    params, config = RobotParams(), MPCConfig(**switches)
    controller = DMDMPC(params, config)
    model = StackedModel(params, config.sampling_period, config.couple_body_wheels)
    compiled = CondensedQP(model, params, config, compiled=True)
    plain = CondensedQP(model, params, config, compiled=False)
    rng = np.random.default_rng(3)
    for _ in range(5):
        tick = random_tick(rng, controller)
        compiled.update(tick)
        plain.update(tick)
        for name in ("H", "g", "C", "lower", "upper", "N", "u_bar"):
            np.testing.assert_allclose(getattr(compiled, name), getattr(plain, name),
                                       rtol=1e-12, atol=1e-12, err_msg=name)


def test_tick_preparation_compiled_equals_numpy() -> None:
    """fill_tick compiled and as Python fill the same state, reference and matrices."""
    controller = DMDMPC()
    rng = np.random.default_rng(4)
    b = controller._buffers
    for _ in range(5):
        q = np.array([rng.uniform(-0.4, 0.4), *rng.uniform(-5.0, 5.0, 2)])
        dq = rng.uniform(-3.0, 3.0, 3)
        x_ref = command_reference_horizon(0.5, 0.2, 6, 0.1, com_height=0.5)
        args = (q, dq, 0.3, True, x_ref, controller._geometry, controller._pitch_settings,
                controller._elapsed, controller.model.acceleration_template,
                controller.model.kinematics_template)
        outputs_a = [np.zeros_like(b[k]) for k in ("state", "reference", "acceleration",
                                                   "kinematics")]
        outputs_b = [np.zeros_like(o) for o in outputs_a]
        gains_a = fill_tick(*args, *outputs_a)
        gains_b = _python(fill_tick)(*args, *outputs_b)
        np.testing.assert_allclose(gains_a, gains_b, rtol=1e-14)
        for a, c in zip(outputs_a, outputs_b, strict=True):
            np.testing.assert_allclose(a, c, rtol=1e-14, atol=1e-15)


def test_state_rate_compiled_equals_numpy() -> None:
    """The plant's compiled right-hand side equals its Python source, pushes included."""
    model = TWIPModel()
    state = make_state(0.3, psi=0.2, dphi=-0.4, dtheta=(3.0, -1.0))
    pushes = np.array([[30.0, -5.0, 2.0, 0.02, 0.03, 1.0]])
    tau = np.array([1.5, -0.5])
    np.testing.assert_allclose(state_rate(model.constants, state, tau, pushes),
                               _python(state_rate)(model.constants, state, tau, pushes),
                               rtol=1e-14, atol=1e-14)


def test_small_linear_algebra_kernels() -> None:
    """The loop matmul, matvec and pivoting solve equal numpy's; a singular system is NaN."""
    rng = np.random.default_rng(5)
    A, B, x = rng.normal(size=(7, 7)), rng.normal(size=(7, 4)), rng.normal(size=7)
    np.testing.assert_allclose(jit.matmul(A, B), A @ B, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(jit.matvec(A, x), A @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(jit.solve(A, B), np.linalg.solve(A, B), rtol=1e-10, atol=1e-12)
    singular = A.copy()
    singular[3] = singular[1]
    assert np.all(np.isnan(jit.solve(singular, B)))


def test_ground_reaction_compiled_equals_numpy() -> None:
    """The compiled ground forces equal their Python source, with pushes and on an incline."""
    state = make_state(0.3, psi=0.7, dphi=-0.4, dtheta=(3.0, -1.0))
    pushes = np.array([[30.0, -5.0, 2.0, 0.02, 0.03, 1.0], [-3.0, 8.0, 0.0, 0.0, -0.1, 0.4]])
    tau = np.array([1.5, -0.5])
    for incline in (0.0, 0.1):
        k = TWIPModel(incline=incline).constants
        np.testing.assert_allclose(ground_reaction(k, state, tau, pushes),
                                   _python(ground_reaction)(k, state, tau, pushes),
                                   rtol=1e-13, atol=1e-12)


def test_one_call_plant_step_is_the_pieces_between_push_edges() -> None:
    """advance_plant integrates piece by piece between the push edges, then the ground forces.

    The same as integrating each piece with integrate_dopri under the pushes active on
    it (breakpoints and push_rows, the plant's earlier path), bit for bit.
    """
    pushes = [Push(force=(40.0, 0.0, 0.0), point=(0.0, 0.02, 0.4), start=0.013, duration=0.004),
              Push(force=(0.0, 9.0, 0.0), point=(0.1, 0.0, 0.2), start=0.015, duration=0.1)]
    table = np.array([(p.start, p.end, *p.force, *p.point) for p in pushes])
    model = TWIPModel()
    k, y0, tau = model.constants, make_state(0.2, dphi=0.5), np.array([0.3, -0.2])
    y, step, ok, _, _, ground = advance_plant(k, y0, 0.01, 0.02, tau, table, 1e-6, 1e-8, 0.0)
    assert ok
    expected, size = y0, 0.0
    edges = breakpoints(pushes, 0.01, 0.02)
    assert len(edges) == 5  # three push edges inside the step
    for a, b in pairwise(edges):
        first = size if size > 0.0 else min(1e-3, b - a)
        expected, size, piece_ok = integrate_dopri(k, expected, a, b, tau,
                                                   push_rows(pushes, 0.5 * (a + b)), 1e-6, 1e-8,
                                                   first)
        assert piece_ok
    np.testing.assert_array_equal(y, expected)
    assert step == size
    np.testing.assert_array_equal(ground, ground_reaction(k, y, tau, push_rows(pushes, 0.02)))
