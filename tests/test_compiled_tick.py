"""The compiled tick (kernel + DAQP's C solve + clip in one call) against today's path.

The torques of every controller on a recorded closed loop are compared with those the
code gave before the compiled tick (benchmarks/data/closed_loop_torques_main.npz,
recorded by benchmarks/record_torques.py on main), and DAQP's C call with
``daqp.solve`` on the same QPs.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from twip._jit import ENABLED
from twip.bench_tick import recording_from_arrays, replay_controllers, step_tail
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.template import MPCTemplate

RECORDING = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / (
    "closed_loop_torques_main.npz")

compiled = pytest.mark.skipif(not ENABLED, reason="the compiled tick needs numba")


@pytest.fixture(scope="module")
def saved() -> dict[str, np.ndarray]:
    with np.load(RECORDING) as data:
        return {name: data[name] for name in data.files}


@pytest.fixture(scope="module")
def recording(saved):
    return recording_from_arrays(saved["time"], saved["states"], saved["x_ref"])


def test_torques_equal_the_recorded_ones(saved, recording):
    torques = replay_controllers(recording)
    for name, values in torques.items():
        assert values.shape == saved[name].shape, name
        np.testing.assert_allclose(values, saved[name], rtol=0.0, atol=1e-9, err_msg=name)


@compiled
def test_the_default_controller_takes_the_compiled_tick():
    assert DMDMPC()._daqp_call is not None
    assert DMDMPC(config=MPCConfig(solver="quadprog"))._daqp_call is None


@compiled
def test_daqp_c_call_equals_daqp_solve(recording):
    import daqp

    controller = DMDMPC()
    qp, views, call = controller.qp, controller._workspace.views, controller._daqp_call
    rng = np.random.default_rng(7)
    checked = 0
    for i in range(0, len(recording), 5):
        q = recording.q[i] + rng.normal(0.0, 0.05, 3)
        dq = recording.dq[i] + rng.normal(0.0, 0.5, 3)
        controller.step(q, dq, recording.x_ref[i], recording.yaw[i])
        x, _, exitflag, info = daqp.solve(qp.H, qp.g, qp.C, views["daqp_upper"],
                                          views["daqp_lower"], controller._sense,
                                          primal_tol=controller.solver.primal_tol)
        assert call.solve() == exitflag
        assert call.iterations == info["iterations"]
        np.testing.assert_array_equal(call.x, x)
        checked += 1
    assert checked >= 200


@compiled
def test_compiled_record_equals_the_template_record(recording):
    fast, slow = DMDMPC(), DMDMPC()
    for i in range(0, 400, 7):
        args = (recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
        tau_fast = fast.step(*args)
        tau_slow = MPCTemplate.step(slow, *args)
        np.testing.assert_array_equal(tau_fast, tau_slow)
        a, b = fast.last, slow.last
        assert (a.status, a.success, a.fallback, a.iterations) == (
            b.status, b.success, b.fallback, b.iterations)
        np.testing.assert_array_equal(a.pitch_reference, b.pitch_reference)
        np.testing.assert_array_equal(a.inputs, b.inputs)
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.torque, b.torque)
    assert fast.step_count == slow.step_count


@compiled
def test_a_record_stays_valid_after_later_ticks(recording):
    controller = DMDMPC()
    controller.step(recording.q[10], recording.dq[10], recording.x_ref[10], recording.yaw[10])
    first = controller.last
    for i in range(11, 20):
        controller.step(recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
    again = DMDMPC()
    again.step(recording.q[10], recording.dq[10], recording.x_ref[10], recording.yaw[10])
    np.testing.assert_array_equal(first.inputs, again.last.inputs)
    np.testing.assert_array_equal(first.states, again.last.states)


@compiled
def test_strided_and_list_inputs_give_the_same_torques(recording):
    a, b = DMDMPC(), DMDMPC()
    states = np.asfortranarray(recording.states)  # rows of a Fortran array are strided
    for i in range(0, 200, 9):
        x_ref = np.asfortranarray(recording.x_ref[i])
        tau_a = a.step(states[i, 3:6], states[i, 6:9], x_ref, states[i, 2])
        tau_b = b.step(list(recording.q[i]), list(recording.dq[i]), recording.x_ref[i].tolist(),
                       float(recording.yaw[i]))
        np.testing.assert_array_equal(tau_a, tau_b)


@compiled
def test_a_non_finite_input_still_falls_back(recording):
    controller = DMDMPC()
    controller.step(recording.q[0], recording.dq[0], recording.x_ref[0], recording.yaw[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        tau = controller.step([np.nan, 0.0, 0.0], recording.dq[1], recording.x_ref[1], 0.0)
    assert np.all(np.isfinite(tau))
    assert controller.last.fallback and not controller.last.success
    assert controller.failure_count == 1


@compiled
def test_wholebody_compiled_tick_equals_the_template(recording):
    from twip.controllers.wholebody_mpc import WholeBodyMPC

    fast, slow = WholeBodyMPC(), WholeBodyMPC()
    assert fast._compiled_tick is not None
    for i in range(0, 300, 7):
        args = (recording.q[i], recording.dq[i], recording.x_ref[i], recording.yaw[i])
        tau_fast = fast.step(*args)
        tau_slow = MPCTemplate.step(slow, *args)
        slow._previous_torque[:] = tau_slow
        np.testing.assert_array_equal(tau_fast, tau_slow)
        a, b = fast.last, slow.last
        assert (a.status, a.success, a.iterations) == (b.status, b.success, b.iterations)
        for name in ("pitch_reference", "inputs", "states", "body_states", "torque"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_step_tail_reads_the_tail_from_the_ticks():
    """The tail's figures: per-tick minima over replays, and the tail's share of QP work."""
    rng = np.random.default_rng(3)
    ticks, repeats = 200, 3
    iterations = np.ones(ticks, dtype=np.int64)
    iterations[::40] = 7  # five ticks of real QP work
    work = np.where(iterations > 1, 50e-6, 20e-6)
    seconds = np.concatenate([work + rng.uniform(0.0, 1e-6, ticks) for _ in range(repeats)])
    seconds[5] = 5e-3  # one preemption in the first replay
    tail = step_tail(seconds, np.tile(iterations, repeats), repeats, {"step": 0, "lqr": 1})
    assert tail["p99_over_median_of_tick_minima"] == pytest.approx(2.5, rel=0.05)
    assert tail["share_above_one_iteration"] == pytest.approx(5 / ticks)
    assert tail["tail_share_above_one_iteration"] > 0.5  # the preempted tick is the rest
    assert tail["gc_passes"] == {"step": 0, "lqr": 1}
