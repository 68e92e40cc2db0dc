"""The relative/absolute position choice lives in the reference generator, not the MPC."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.controllers.wholebody_mpc import WholeBodyMPCConfig
from twip.disturbances import Push
from twip.exceptions import ConfigError, ParameterError
from twip.model import State
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.paths import ArcPath, PurePursuitReference
from twip.references import (
    _STATE_PHI,
    _STATE_THETA_L,
    _STATE_THETA_R,
    Body,
    CommandReference,
    Profile,
    RelativePositions,
)
from twip.scenarios import ReferenceSpec
from twip.simulation import TWIPPlant, make_state

PARAMS = RobotParams()
L, R = PARAMS.axle_to_com, PARAMS.wheel_radius
VELOCITY = Profile((0.0, 1.0, 1.0, 3.0, 4.0), (0.0, 0.0, 0.4, 0.4, -0.2))
YAW_RATE = Profile((0.0, 2.0, 2.5), (0.0, 0.3, -0.1))


def test_state_indices_match_the_model() -> None:
    """The references module's φ, θ_r, θ_l indices are twip.model.State's."""
    assert (_STATE_PHI, _STATE_THETA_R, _STATE_THETA_L) == (State.PHI, State.THETA_R,
                                                            State.THETA_L)


@pytest.mark.parametrize("start", [-0.5, 0.0, 0.37, 1.0, 2.95, 5.0])
def test_absolute_reference_is_the_profiles_and_their_integrals(start: float) -> None:
    """Absolute mode: S, DS, PSI, DPSI are the profiles' integrals and values (numpy path)."""
    ref = CommandReference(VELOCITY, YAW_RATE, initial_yaw=0.2, com_height=L,
                           position_reference="absolute", wheel_radius=R)
    times = start + 0.1 * np.arange(6)
    out = ref.body_reference(times, make_state(0.1))
    v, s = VELOCITY.value_and_integral(times)
    w, yaw = YAW_RATE.value_and_integral(times)
    np.testing.assert_array_equal(out[:, Body.S], s)
    np.testing.assert_array_equal(out[:, Body.DS], v)
    np.testing.assert_array_equal(out[:, Body.PSI], 0.2 + yaw)
    np.testing.assert_array_equal(out[:, Body.DPSI], w)
    np.testing.assert_array_equal(out[:, Body.Z], L)
    assert np.all(out[:, [Body.PHI, Body.DZ, Body.DPHI]] == 0.0)


def test_relative_reference_starts_at_the_measured_body_position() -> None:
    """Relative mode: s_ref[k] = s_b (4c) + commanded increments from now."""
    state = make_state(0.07, theta=(3.0, 2.0))
    times = 1.3 + 0.1 * np.arange(6)
    rel = CommandReference(VELOCITY, com_height=L, wheel_radius=R).body_reference(times, state)
    absolute = CommandReference(VELOCITY, com_height=L, position_reference="absolute",
                                wheel_radius=R)
    s = absolute.body_reference(times, state)[:, Body.S]
    s_b = R / 2 * (3.0 + 2.0) + L * math.sin(0.07)
    np.testing.assert_allclose(rel[:, Body.S], s_b + s - s[0], rtol=0, atol=1e-14)


def test_bad_position_reference_is_rejected() -> None:
    """An unknown mode raises ParameterError naming the choices."""
    with pytest.raises(ParameterError, match="relative, absolute"):
        CommandReference(position_reference="global", com_height=L, wheel_radius=R)
    with pytest.raises(ParameterError, match="relative, absolute"):
        ReferenceSpec(position_reference="global")


@pytest.mark.parametrize("table", [MPCConfig, WholeBodyMPCConfig])
def test_old_controller_setting_says_where_it_moved(table) -> None:
    """position_reference in the controller settings is a ConfigError naming its new home."""
    with pytest.raises(ConfigError, match=r"moved to \[scenario.reference\] position_reference"):
        table.from_dict({"position_reference": "relative"})


def test_reference_spec_passes_the_mode_on() -> None:
    """ReferenceSpec builds a CommandReference with the mode and the robot's R; paths wrap."""
    spec = ReferenceSpec(position_reference="absolute")
    built = spec.build(PARAMS)
    assert built.position_reference == "absolute" and built.wheel_radius == R
    assert ReferenceSpec().build(PARAMS).position_reference == "relative"
    assert ReferenceSpec.from_dict(spec.to_dict()) == spec
    assert isinstance(ReferenceSpec(kind="path-feedback").build(PARAMS), RelativePositions)
    feedback = ReferenceSpec(kind="path-feedback", position_reference="absolute")
    assert isinstance(feedback.build(PARAMS), PurePursuitReference)


def test_relative_wrapper_shifts_any_generator() -> None:
    """RelativePositions keeps a generator's increments and starts them at s_b."""
    inner = PurePursuitReference(ArcPath(), 0.5, 0.0, 0.4, L)
    wrapped = RelativePositions(PurePursuitReference(ArcPath(), 0.5, 0.0, 0.4, L), R, L)
    state = make_state(0.02, theta=(1.0, 1.2))
    times = 0.5 + 0.1 * np.arange(6)
    a, b = inner.body_reference(times, state), wrapped.body_reference(times, state)
    s_b = R / 2 * 2.2 + L * math.sin(0.02)
    np.testing.assert_allclose(b[:, Body.S], a[:, Body.S] - a[0, Body.S] + s_b, atol=1e-14)
    np.testing.assert_array_equal(b[:, 1:], a[:, 1:])


def shift_like_the_old_controller(x_ref: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The former in-controller relative rewrite: s_ref += s_b − s_ref[1]."""
    out = x_ref.copy()
    s_b = 0.5 * R * (state[State.THETA_R] + state[State.THETA_L]) + L * np.sin(
        state[State.PHI])
    out[:, Body.S] += s_b - x_ref[0, Body.S]
    return out


def test_relative_reference_gives_the_old_torques_on_a_recorded_run() -> None:
    """A pushed closed loop: torques on the relative reference = the old rewrite's, to 1e-9."""
    ctrl, old = DMDMPC(PARAMS), DMDMPC(PARAMS)
    relative = CommandReference(VELOCITY, YAW_RATE, com_height=L, wheel_radius=R)
    absolute = CommandReference(VELOCITY, YAW_RATE, com_height=L, position_reference="absolute",
                                wheel_radius=R)
    plant = TWIPPlant(PARAMS, method="RK45-compiled")
    pushes = [Push((120.0, 0.0, 0.0), (0.0, 0.02, 2 * L), 1.0, 0.1)]
    obs = plant.reset(make_state(0.1))
    worst = 0.0
    for _ in range(300):
        times = obs.time + ctrl._elapsed
        tau = ctrl.step(obs.q, obs.dq, relative.body_reference(times, obs.state), obs.psi)
        x_old = shift_like_the_old_controller(absolute.body_reference(times, obs.state),
                                              obs.state)
        tau_old = old.step(obs.q, obs.dq, x_old, obs.psi)
        worst = max(worst, float(np.max(np.abs(tau - tau_old))))
        obs = plant.step(tau, ctrl.control_period, pushes)
    assert worst <= 1e-9
