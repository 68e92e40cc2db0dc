"""Tests of the MuJoCo plant :class:`twip.plants.mujoco.MujocoPlant` against the built-in plant.

Tolerances. MuJoCo's contacts are soft: a wheel sinks and its friction yields a little,
so the MuJoCo plant is the rolling model plus an error that goes to zero with the
contact time constant (1 ms here): over the 0.5 s open-loop runs below it measured, at
most, 4e-7 rad in φ and 2e-6 rad in θ_j when falling straight, and 6e-7 rad in φ,
4.5e-5 rad in θ_j, 1.7e-5 rad in ψ and 1.3e-5 m in x, y when falling while turning
(the turning robot's lateral and yaw errors come from the velocity-product terms that
MuJoCo's constraints leave out). The bounds below are those numbers with a margin of
about 3–5, and :func:`test_turning_error_shrinks_with_contact_time_constant` checks
that the difference is the contact's and not a modelling error.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

from twip import (
    ConfigError,
    ParameterError,
    Plant,
    Push,
    RobotParams,
    ShapeError,
    State,
    TwipError,
    TWIPPlant,
    make_state,
)

mujoco_plant = pytest.importorskip(
    "twip.plants.mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'"
)
MujocoPlant = mujoco_plant.MujocoPlant
RenderError = mujoco_plant.RenderError

PARAMS = RobotParams()
PERIOD: float = 0.01  # [s]
DURATION: float = 0.5  # [s]
#: Falling straight: leaning forward, no torque.
FALLING = (make_state(0.1), (0.0, 0.0))
#: Falling while turning left: unequal wheel rates and small opposite torques.
TURNING = (make_state(0.1, dtheta=(3.0, -1.0)), (0.5, -0.5))


def reference_plant() -> TWIPPlant:
    """Return the built-in plant with tight tolerances."""
    return TWIPPlant(PARAMS, rtol=1e-10, atol=1e-12)


def trajectory(plant: Plant, state: np.ndarray, tau, steps: int, pushes=()) -> np.ndarray:
    """Return the states (steps + 1, 9) of ``plant`` from ``state`` under constant torques."""
    states = [plant.reset(state).state]
    for _ in range(steps):
        states.append(plant.step(tau, PERIOD, pushes).state)
    return np.array(states)


def max_differences(
    state: np.ndarray, tau, steps: int = round(DURATION / PERIOD), pushes=(), **settings
) -> np.ndarray:
    """Return the largest |MuJoCo − built-in| of each state component over the run."""
    reference = trajectory(reference_plant(), state, tau, steps, pushes)
    simulated = trajectory(MujocoPlant(PARAMS, **settings), state, tau, steps, pushes)
    return np.max(np.abs(simulated - reference), axis=0)


@pytest.fixture(scope="module")
def plant() -> MujocoPlant:
    """Return one MuJoCo plant for the tests that reset it first."""
    return MujocoPlant(PARAMS)


# --- the protocol and the model ----------------------------------------------------------------


def test_satisfies_plant_protocol(plant: MujocoPlant) -> None:
    """MujocoPlant is a Plant: params, time, reset, step, observe."""
    assert isinstance(plant, Plant)
    observation = plant.reset(make_state(0.0), time=2.0)
    assert plant.time == observation.time == 2.0
    observation = plant.step((0.0, 0.0), PERIOD)
    assert plant.time == pytest.approx(2.0 + PERIOD, abs=1e-15)
    assert plant.observe().time == observation.time


def test_mjcf_has_the_parameters_masses_and_inertias(plant: MujocoPlant) -> None:
    """The generated model has m_b, (I_xx, I_yy, I_zz) at height L, and wheels at ±W/2."""
    model = plant.model
    body = model.body(mujoco_plant.BODY_NAME)
    np.testing.assert_allclose(body.mass, [PARAMS.body_mass])
    np.testing.assert_allclose(body.ipos, [0.0, 0.0, PARAMS.axle_to_com])
    np.testing.assert_allclose(
        body.inertia, [PARAMS.body_inertia_xx, PARAMS.body_inertia_yy, PARAMS.body_inertia_zz]
    )
    for name, side in zip(mujoco_plant.WHEEL_NAMES, (-1.0, 1.0), strict=True):
        wheel = model.body(name)
        np.testing.assert_allclose(wheel.mass, [PARAMS.wheel_mass])
        np.testing.assert_allclose(wheel.pos, [0.0, side * PARAMS.wheel_distance / 2.0, 0.0])
        np.testing.assert_allclose(
            wheel.inertia,
            [PARAMS.wheel_diametral_inertia, PARAMS.wheel_inertia, PARAMS.wheel_diametral_inertia],
        )
    for name in mujoco_plant.HINGE_NAMES:
        np.testing.assert_allclose(model.joint(name).damping, [PARAMS.motor_viscous_friction])
    assert model.opt.integrator == 1  # mjINT_RK4


def test_reset_state_is_observed_back(plant: MujocoPlant) -> None:
    """Resetting to a tilted, turning, displaced state observes that same state."""
    state = make_state(0.3, x=1.5, y=-2.0, psi=4.0, theta=(0.7, -12.0), dphi=0.5, dtheta=(6.0, 2.0))
    observation = plant.reset(state)
    np.testing.assert_allclose(observation.state, state, rtol=0, atol=1e-9)


# --- open loop against the built-in plant ------------------------------------------------------


def test_falling_matches_builtin_plant() -> None:
    """Falling forward for 0.5 s without torque: MuJoCo follows the built-in model."""
    error = max_differences(*FALLING)
    assert error[State.PHI] < 2e-6  # measured 4e-7 rad
    assert max(error[State.THETA_R], error[State.THETA_L]) < 1e-5  # measured 1.6e-6 rad
    assert error[State.X] < 2e-6  # measured 2.7e-7 m
    assert max(error[State.Y], error[State.PSI]) < 1e-9  # symmetric: no turning at all
    assert error[State.DPHI] < 1e-5


def test_falling_while_turning_matches_builtin_plant() -> None:
    """Falling while turning left for 0.5 s: MuJoCo follows the built-in model."""
    error = max_differences(*TURNING)
    assert error[State.PHI] < 3e-6  # measured 6.3e-7 rad
    assert max(error[State.THETA_R], error[State.THETA_L]) < 2e-4  # measured 4.5e-5 rad
    assert error[State.PSI] < 1e-4  # measured 1.7e-5 rad
    assert max(error[State.X], error[State.Y]) < 6e-5  # measured 1.3e-5 m


def test_turning_error_shrinks_with_contact_time_constant() -> None:
    """Halving the contact time constant about halves the difference: it is the contact's."""
    stiff = max_differences(*TURNING, timestep=0.00025, solref=(0.0005, 1.0))
    default = max_differences(*TURNING)
    for index in (State.PSI, State.THETA_R, State.THETA_L, State.Y):
        assert stiff[index] < 0.7 * default[index]


def test_positive_torque_pitches_body_forward_and_wheels_backward() -> None:
    """τ_j > 0 acts on the body: φ grows, the wheels turn backwards, as in the built-in plant."""
    state, tau = make_state(0.0), (2.0, 2.0)
    reference = trajectory(reference_plant(), state, tau, 10)
    simulated = trajectory(MujocoPlant(PARAMS), state, tau, 10)
    assert simulated[-1, State.PHI] > 0.02
    assert simulated[-1, State.DTHETA_R] < -3.0 and simulated[-1, State.DTHETA_L] < -3.0
    assert simulated[-1, State.X] < 0.0
    np.testing.assert_allclose(simulated, reference, rtol=0, atol=1e-4)


@pytest.mark.parametrize(
    ("force", "point"),
    [
        ((50.0, 0.0, 0.0), (0.0, 0.0, PARAMS.axle_to_com)),  # forward, through the CoM
        ((50.0, 0.0, 0.0), (0.0, 0.0, 2.0 * PARAMS.axle_to_com)),  # forward, top of the body
        ((20.0, 10.0, -30.0), (0.05, 0.1, 0.8)),  # oblique, off the axes
    ],
)
def test_push_matches_builtin_plant(force, point) -> None:
    """A 100 ms push starting mid-period moves both plants alike."""
    push = Push(force=force, point=point, start=0.015, duration=0.1)
    state = make_state(0.0, dtheta=(2.0, 1.0))
    error = max_differences(state, (0.0, 0.0), steps=30, pushes=[push])
    assert np.max(error[: State.DPHI]) < 2e-4  # angles [rad] and positions [m]
    assert np.max(error[State.DPHI :]) < 1e-3  # rates [rad/s]


@pytest.mark.parametrize("start", [0.015, 0.0137])
def test_push_lasts_exactly_its_duration(start: float) -> None:
    """A 100 ms couple on a robot spinning in place changes ψ̇ by exactly M·0.1/I_ψ.

    A lateral push at a forward offset d on the axle line neither pitches nor drives
    the robot; only it changes the yaw momentum. A push cut to whole substeps (0.5 ms)
    or to whole periods would be off by up to 0.5 % or 10 %.
    """
    p = PARAMS.replace(motor_viscous_friction=0.0, rolling_resistance_viscous=0.0,
                       rolling_resistance_coefficient=0.0)
    yaw_rate, offset, lateral, duration = 0.3, 0.2, 40.0, 0.1
    wheel_rate = yaw_rate * p.wheel_distance / (2.0 * p.wheel_radius)
    plant = MujocoPlant(p)
    plant.reset(make_state(0.0, dtheta=(wheel_rate, -wheel_rate)))
    push = Push(force=(0.0, lateral, 0.0), point=(offset, 0.0, 0.0), start=start, duration=duration)
    for _ in range(25):
        observation = plant.step((0.0, 0.0), PERIOD, [push])
    yaw_inertia = (
        p.body_inertia_zz
        + 2.0 * p.wheel_mass * (p.wheel_distance / 2.0) ** 2
        + 2.0 * p.wheel_diametral_inertia
        + 2.0 * p.wheel_inertia * (p.wheel_distance / (2.0 * p.wheel_radius)) ** 2
    )
    dtheta = observation.dq[1:]
    final_rate = p.wheel_radius / p.wheel_distance * (dtheta[0] - dtheta[1])
    change = offset * lateral * duration / yaw_inertia
    assert final_rate - yaw_rate == pytest.approx(change, rel=1e-3)


# --- ground forces and slip ---------------------------------------------------------------------


def test_ground_forces_at_rest(plant: MujocoPlant) -> None:
    """Upright at rest each wheel carries n_j = (m_b/2 + m_w)·g, with no tangential force."""
    observation = plant.reset(make_state(0.0))
    for _ in range(3):
        observation = plant.step((0.0, 0.0), PERIOD)
    load = (PARAMS.body_mass / 2.0 + PARAMS.wheel_mass) * PARAMS.gravity
    np.testing.assert_allclose(observation.ground.normal, [load, load], rtol=1e-6)
    np.testing.assert_allclose(observation.ground.tangential, [0.0, 0.0], atol=1e-6)
    assert abs(observation.ground.lateral) < 1e-6
    np.testing.assert_allclose(observation.slip, [0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize(
    ("state", "tau"),
    [
        (make_state(0.0), (3.0, 3.0)),  # accelerating straight
        (make_state(0.05, dphi=0.3, dtheta=(4.0, -2.0)), (3.0, -1.0)),  # accelerating in a turn
    ],
)
def test_ground_forces_match_builtin_model(state, tau) -> None:
    """While accelerating, the contact forces equal the built-in model's ground_forces."""
    reference, simulated = reference_plant(), MujocoPlant(PARAMS)
    reference.reset(state)
    simulated.reset(state)
    for _ in range(5):
        expected = reference.step(tau, PERIOD)
        observed = simulated.step(tau, PERIOD)
    np.testing.assert_allclose(observed.ground.tangential, expected.ground.tangential, atol=0.01)
    np.testing.assert_allclose(observed.ground.normal, expected.ground.normal, atol=0.05)
    assert observed.ground.lateral == pytest.approx(expected.ground.lateral, abs=0.05)
    assert np.all(observed.slip < 1e-4)  # rolling: the no-slip solver holds the contacts


def test_wheels_slip_on_a_slippery_floor() -> None:
    """With μ_s = 0.05 a large torque spins the wheels: slip is reported, |f_j| ≤ μ_s·n_j.

    (MuJoCo's convex contact model pushes sliding surfaces apart, so the sliding wheels
    also hop: the forces are zero while a wheel is in the air.)
    """
    mu = 0.05
    slippery = MujocoPlant(PARAMS.replace(friction_coefficient=mu))
    slippery.reset(make_state(0.0))
    largest_slip = 0.0
    for _ in range(50):
        observation = slippery.step((10.0, 10.0), 0.0005)
        largest_slip = max(largest_slip, float(np.max(observation.slip)))
        ground = observation.ground
        assert np.all(np.abs(ground.tangential) <= mu * ground.normal * (1.0 + 1e-6) + 1e-9)
    assert largest_slip > 0.05


def test_torque_is_saturated(plant: MujocoPlant) -> None:
    """Torques beyond ±max_torque are clipped, and applied_torque reports the clipped values."""
    plant.reset(make_state(0.0))
    observation = plant.step((100.0, -100.0), PERIOD)
    np.testing.assert_allclose(observation.applied_torque, [PARAMS.max_torque, -PARAMS.max_torque])


# --- conventions -------------------------------------------------------------------------------


def test_positive_pitch_leans_the_com_forward(plant: MujocoPlant) -> None:
    """φ > 0 puts the body CoM ahead of the axle along the heading."""
    plant.reset(make_state(0.2, psi=0.7))
    data = plant.data
    body = plant.model.body(mujoco_plant.BODY_NAME).id
    offset = data.xipos[body] - data.xpos[body]
    heading = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    assert offset @ heading == pytest.approx(PARAMS.axle_to_com * np.sin(0.2))


def test_faster_right_wheel_turns_left(plant: MujocoPlant) -> None:
    """θ̇_r > θ̇_l turns counter-clockwise (ψ grows) and moves the robot to +y."""
    plant.reset(make_state(0.0, dtheta=(6.0, 4.0)))
    for _ in range(20):
        observation = plant.step((0.0, 0.0), PERIOD)
    assert observation.psi > 0.05  # ψ̇ = R(θ̇_r − θ̇_l)/W = 0.4 rad/s
    assert observation.position[0] > 0.0 and observation.position[1] > 0.0


def test_wheel_angle_is_relative_to_the_vertical(plant: MujocoPlant) -> None:
    """θ_j = motor (hinge) angle + φ, so a wheel rolling a distance d turns d/R."""
    plant.reset(make_state(0.0, dtheta=(5.0, 5.0)))
    for _ in range(10):
        observation = plant.step((0.0, 0.0), PERIOD)
    hinge = plant.data.qpos[plant.model.joint(mujoco_plant.HINGE_NAMES[0]).qposadr[0]]
    assert observation.state[State.THETA_R] == pytest.approx(hinge + observation.phi, abs=1e-12)
    distance = observation.position[0]
    assert observation.state[State.THETA_R] * PARAMS.wheel_radius == pytest.approx(
        distance, rel=1e-4
    )


# --- errors and the registry ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"integrator": "Verlet"}, "integrator"),
        ({"timestep": 0.0}, "timestep"),
        ({"solref": (0.0005, 1.0)}, "2 × timestep"),
        ({"noslip_iterations": -1}, "noslip_iterations"),
    ],
)
def test_invalid_settings_raise(settings, match) -> None:
    """Invalid constructor arguments raise ParameterError naming the argument."""
    with pytest.raises(ParameterError, match=match):
        MujocoPlant(PARAMS, **settings)


def test_invalid_torque_and_duration_raise(plant: MujocoPlant) -> None:
    """Torques that are not two finite numbers, or a non-positive duration, raise."""
    plant.reset(make_state(0.0))
    with pytest.raises(ShapeError, match="2 finite numbers"):
        plant.step((1.0, 2.0, 3.0), PERIOD)
    with pytest.raises(ShapeError, match="2 finite numbers"):
        plant.step((np.nan, 0.0), PERIOD)
    with pytest.raises(ParameterError, match="duration"):
        plant.step((0.0, 0.0), 0.0)
    with pytest.raises(ShapeError, match="state size"):
        plant.reset(np.zeros(6))


def test_divergence_raises_integration_error(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """A blown-up state (MuJoCo warns and resets its data) raises IntegrationError."""
    from twip.simulation import IntegrationError

    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    diverging = MujocoPlant(PARAMS)
    diverging.reset(make_state(0.0))
    diverging.data.qvel[0] = 1e30
    with pytest.raises(IntegrationError, match="diverged"):
        diverging.step((0.0, 0.0), PERIOD)


def test_build_plant_by_name() -> None:
    """build_plant('mujoco') builds a MujocoPlant; unknown names and settings raise."""
    from twip.plants import build_plant

    built = build_plant("mujoco", PARAMS, {"timestep": 0.001})
    assert isinstance(built, MujocoPlant) and built.timestep == 0.001
    assert isinstance(build_plant("builtin", PARAMS), TWIPPlant)
    with pytest.raises(ConfigError, match="valid choices are: builtin, mujoco"):
        build_plant("gazebo", PARAMS)
    with pytest.raises(ConfigError, match="invalid settings"):
        build_plant("mujoco", PARAMS, {"rtol": 1e-6})


def test_missing_mujoco_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without MuJoCo, importing the plant raises an ImportError naming the pip install."""
    monkeypatch.setitem(sys.modules, "mujoco", None)
    monkeypatch.delitem(sys.modules, "twip.plants.mujoco")
    with pytest.raises(ImportError, match=r'pip install "twip-mpc\[mujoco\]"'):
        importlib.import_module("twip.plants.mujoco")


# --- rendering ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def render_plant() -> MujocoPlant:
    """Return a plant whose model renders, or skip when no OpenGL backend is available."""
    render_plant = MujocoPlant(PARAMS)
    try:
        render_plant.render(width=32, height=32)
    except RenderError as exc:
        pytest.skip(f"no OpenGL backend for offscreen rendering: {exc}")
    return render_plant


def test_recorder_takes_frames_at_its_rate(render_plant: MujocoPlant) -> None:
    """Recording at 50 fps for 0.2 s gives 11 frames, one per 20 ms, showing the scene."""
    render_plant.reset(make_state(0.1))
    recorder = render_plant.record(fps=50.0, width=96, height=64, shadows=False)
    for _ in range(20):
        render_plant.step((0.0, 0.0), PERIOD)
    render_plant.stop_recording()
    assert len(recorder.frames) == 11
    np.testing.assert_allclose(recorder.times, np.arange(11) * 0.02, atol=1e-9)
    first = recorder.frames[0]
    assert first.shape == (64, 96, 3) and first.dtype == np.uint8
    assert first.std() > 10.0  # not a blank image: sky, floor and robot
    assert np.abs(recorder.frames[-1].astype(int) - first.astype(int)).mean() > 0.1  # it moved


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_save_video_writes_a_file(render_plant: MujocoPlant, tmp_path, suffix: str) -> None:
    """The recorded frames are written as a GIF (Pillow) or an MP4 (imageio-ffmpeg)."""
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg", reason="MP4 needs imageio-ffmpeg")
    render_plant.reset(make_state(0.1))
    recorder = render_plant.record(fps=25.0, width=64, height=48, shadows=False)
    for _ in range(8):
        render_plant.step((0.0, 0.0), PERIOD)
    render_plant.stop_recording()
    path = recorder.save(tmp_path / f"robot{suffix}")
    assert path.exists() and path.stat().st_size > 500


def test_render_and_save_errors(render_plant: MujocoPlant, tmp_path) -> None:
    """Unknown cameras, bad sizes, empty videos and unknown suffixes raise ParameterError."""
    with pytest.raises(ParameterError, match="camera"):
        render_plant.render(camera="overhead")
    with pytest.raises(ParameterError, match="width"):
        render_plant.render(width=4000)
    with pytest.raises(ParameterError, match="at least one frame"):
        mujoco_plant.save_video(tmp_path / "empty.gif", [], 30.0)
    with pytest.raises(ParameterError, match=r"\.mp4 or \.gif"):
        mujoco_plant.save_video(tmp_path / "robot.avi", [np.zeros((8, 8, 3), np.uint8)], 30.0)
    assert issubclass(RenderError, TwipError)


# --- the compiled substeps (issue 22) ---------------------------------------------------------

RECORDED = Path(__file__).parent / "data" / "mujoco_pushes_before_issue22.npz"


def _recorded_loop(plant, pushes, rows: int) -> np.ndarray:
    """Run the recorded feedback law on ``plant``; return rows [tau, state, f, n] per tick."""
    out = []
    observation = plant.reset(make_state(0.1, psi=0.3))
    for _ in range(rows):
        s = observation.state
        tau = np.clip((30.0 * s[3] + 3.0 * s[6]) * np.ones(2) + np.array([0.5, -0.5]) * s[2],
                      -12, 12)
        observation = plant.step(tau, 0.01, pushes)
        ground = observation.ground
        out.append(np.concatenate([tau, observation.state, ground.tangential, ground.normal]))
    return np.array(out)


def _recorded_pushes():
    from twip.disturbances import PushSchedule

    return PushSchedule([
        Push(force=(120.0, 0.0, 0.0), point=(0.0, 0.03, 0.4), start=0.05, duration=0.1),
        Push(force=(-40.0, 10.0, 0.0), point=(0.01, -0.03, 0.3), start=0.0737, duration=0.15),
    ])


def test_pushes_and_rolling_resistance_follow_the_recorded_per_substep_python_path() -> None:
    """Pushes and rolling couples set by the compiled kernels give the earlier trajectory.

    Recorded with the Python per-substep code before issue 22 (flat and 0.08 rad
    floors, two overlapping pushes, one starting mid-tick); the kernels compute the same
    wrenches, so the trajectories agree to rounding, amplified by 0.3 s of soft contact.
    """
    import mujoco

    recorded = np.load(RECORDED)
    if str(recorded["mujoco"]) != mujoco.__version__:
        pytest.skip(f"recorded with MuJoCo {recorded['mujoco']}, not {mujoco.__version__}")
    rows = recorded["rows"]
    half = len(rows) // 2
    got = np.vstack([_recorded_loop(MujocoPlant(incline=incline), _recorded_pushes(), half)
                     for incline in (0.0, 0.08)])
    np.testing.assert_allclose(got[:, :11], rows[:, :11], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got[:, 11:], rows[:, 11:], rtol=1e-6, atol=1e-5)


def test_compiled_substep_loop_equals_the_python_loop() -> None:
    """The compiled plant step (C mj_step, mj_forward, the compiled observation) is Python's.

    The same C integration either way; the observations differ only by the order of
    a few sums (see the next test), so the closed loops agree to rounding.
    """
    compiled = MujocoPlant()
    if not compiled._compiled_loop:
        pytest.skip("MuJoCo's C library was not found (or TWIP_NO_NUMBA): no compiled loop")
    python = MujocoPlant()
    python._compiled_loop = False
    a = _recorded_loop(compiled, _recorded_pushes(), 20)
    b = _recorded_loop(python, _recorded_pushes(), 20)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    assert np.any(a != 0.0)


def _observations(plant) -> tuple:
    """Return the plant's observation by the compiled path and by the Python path."""
    compiled = plant.observe()
    plant._compiled_loop = False
    try:
        python = plant.observe()
    finally:
        plant._compiled_loop = True
    return compiled, python


@pytest.mark.parametrize("incline", [0.0, 0.08])
def test_compiled_observation_equals_the_python_observation(incline: float) -> None:
    """Every field of the compiled observation equals the Python methods' to rounding.

    Along a pushed, turning run on a flat and a sloped floor (both wheels touching,
    then sliding and lifting under the 120 N push), at each tick.
    """
    plant = MujocoPlant(incline=incline)
    if not plant._compiled_loop:
        pytest.skip("MuJoCo's C library was not found (or TWIP_NO_NUMBA)")
    observation = plant.reset(make_state(0.1, psi=0.3, dtheta=(2.0, -1.0)))
    pushes = _recorded_pushes()
    touching = 0
    for _ in range(25):
        s = observation.state
        tau = np.clip((30.0 * s[3] + 3.0 * s[6]) * np.ones(2) + np.array([0.5, -0.5]) * s[2],
                      -12, 12)
        plant.step(tau, 0.01, pushes)
        compiled, python = _observations(plant)
        for name in ("state", "slip", "contact", "body_velocity", "applied_torque"):
            np.testing.assert_allclose(getattr(compiled, name), getattr(python, name),
                                       rtol=1e-12, atol=1e-12, err_msg=name)
        for name in ("tangential", "normal"):
            np.testing.assert_allclose(getattr(compiled.ground, name),
                                       getattr(python.ground, name), rtol=1e-12, atol=1e-9,
                                       err_msg=name)
        assert compiled.ground.lateral == pytest.approx(python.ground.lateral, rel=1e-12,
                                                        abs=1e-9)
        assert compiled.time == python.time
        touching += int(np.all(python.contact == 1.0) and np.all(python.ground.normal > 1.0))
        observation = compiled
    assert touching >= 5  # the forces compared were real contact forces


def test_a_deep_copied_plant_steps_its_own_data() -> None:
    """A copy of a plant steps its own MuJoCo data (the compiled loop holds raw addresses)."""
    import copy

    plant = MujocoPlant()
    plant.reset(make_state(0.05))
    twin = copy.deepcopy(plant)
    a = plant.step([0.2, 0.1], 0.01, _recorded_pushes())
    b = twin.step([0.2, 0.1], 0.01, _recorded_pushes())
    np.testing.assert_array_equal(a.state, b.state)
    assert twin.data.time == pytest.approx(0.01) and plant.data.time == pytest.approx(0.01)


def test_the_compiled_kernels_compile_once_whatever_the_contacts() -> None:
    """Two, one and no wheel contacts give the kernels one argument layout, not three.

    MuJoCo's contact views are strided with two contacts and contiguous with one or
    none; passed as they are, a kernel would compile again when the wheels leave the
    floor (mid-run, for seconds on a cold cache).
    """
    from twip.plants.mujoco import forces, observation, tick

    plant = MujocoPlant()
    if not plant._compiled_loop:
        pytest.skip("MuJoCo's C library was not found (or TWIP_NO_NUMBA)")
    counts = set()
    observation_ = plant.reset(make_state(0.1, psi=0.3))
    for _ in range(45):  # the recorded loop falls over: both wheels leave the floor
        s = observation_.state
        tau = np.clip((30.0 * s[3] + 3.0 * s[6]) * np.ones(2) + np.array([0.5, -0.5]) * s[2],
                      -12, 12)
        observation_ = plant.step(tau, 0.01, _recorded_pushes())
        counts.add(int(plant.data.ncon))
    assert {0, 2} <= counts  # the layouts that differ were both met
    for kernel in (forces.step_with_wrenches, forces.forward_with_wrenches,
                   observation.observe_arrays, tick.tick_arrays):
        assert len(kernel.signatures) == 1, kernel.signatures


def _fused_and_interval_loops(ticks: int, incline: float = 0.0, capacity: int = 64
                              ) -> tuple[list, list, MujocoPlant]:
    """Run the recorded feedback law on a plant stepping fused and on one stepping by intervals.

    ``capacity``: the contacts the fused step's scratch holds (fewer than MuJoCo finds
    send the step, or its end, back to Python).
    """
    fused, intervals = MujocoPlant(incline=incline), MujocoPlant(incline=incline)
    if not fused._fused:
        pytest.skip("MuJoCo's C library was not found (or TWIP_NO_NUMBA): no fused step")
    intervals._fused = False
    fused._contact_scratch = tuple(a[:capacity] for a in fused._contact_scratch)
    runs: list[list] = []
    for plant in (fused, intervals):
        observation = plant.reset(make_state(0.1, psi=0.3, dtheta=(2.0, -1.0)))
        pushes = _recorded_pushes()  # one schedule for the run, as the closed loop passes
        seen = []
        for _ in range(ticks):
            s = observation.state
            tau = np.clip((30.0 * s[3] + 3.0 * s[6]) * np.ones(2)
                          + np.array([0.5, -0.5]) * s[2], -12, 12)
            observation = plant.step(tau, 0.01, pushes)
            seen.append(observation)
        runs.append(seen)
    return runs[0], runs[1], fused


@pytest.mark.parametrize(("incline", "capacity"), [(0.0, 64), (0.08, 64), (0.0, 1)])
def test_the_fused_step_equals_the_step_by_intervals(incline: float, capacity: int) -> None:
    """One compiled call per step gives exactly the numbers of the three calls from Python.

    The same kernels on the same arrays in the same order: every field of every
    observation is equal, along a pushed run whose wheels slide, lift and fall (ticks with
    a push edge inside take the interval path in both plants). With room for one
    contact only, the steps with two go back to Python, before, during or after.
    """
    fused_run, interval_run, fused = _fused_and_interval_loops(45, incline, capacity)
    assert fused._layout is not None  # the fused step ran
    contacts = set()
    for a, b in zip(fused_run, interval_run, strict=True):
        assert a.time == b.time
        for name in ("state", "slip", "contact", "body_velocity", "applied_torque"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        for name in ("tangential", "normal"):
            np.testing.assert_array_equal(getattr(a.ground, name), getattr(b.ground, name))
        assert a.ground.lateral == b.ground.lateral
        contacts.add(int(a.contact.sum()))
    assert {0, 2} <= contacts  # grounded and airborne ticks were both compared


def test_the_fused_steps_layout_reads_what_the_bindings_read() -> None:
    """The probed addresses hold MuJoCo's ncon, time, contact array and timestep."""
    import ctypes

    from twip.plants.mujoco import tick

    _, _, plant = _fused_and_interval_loops(30)
    layout = plant._layout
    assert layout is not None
    m, d = plant.model, plant.data
    for _ in range(3):
        assert ctypes.c_int.from_address(int(layout[tick.L_NCON])).value == d.ncon
        assert ctypes.c_double.from_address(int(layout[tick.L_TIME])).value == d.time
        assert ctypes.c_double.from_address(int(layout[tick.L_TIMESTEP])).value == m.opt.timestep
        if d.ncon:
            pointer = ctypes.c_uint64.from_address(int(layout[tick.L_CONTACT])).value
            assert pointer == d.contact.dist.ctypes.data
        plant.step([3.0, -3.0], 0.01)
    pairs, positions, frames = (np.zeros((64, 2), dtype=np.int32), np.zeros((64, 3)),
                                np.zeros((64, 9)))
    count = tick.read_contacts(layout, pairs, positions, frames)
    assert count == d.ncon
    np.testing.assert_array_equal(pairs[:count], d.contact.geom)
    np.testing.assert_array_equal(frames[:count], d.contact.frame)


def test_a_pickled_plant_finds_its_own_layout() -> None:
    """A copy drops the fused step's raw addresses and steps its own data as the original."""
    import pickle

    plant = MujocoPlant()
    plant.reset(make_state(0.05))
    plant.step([0.2, 0.1], 0.01)
    twin = pickle.loads(pickle.dumps(plant))
    a = plant.step([0.2, 0.1], 0.01)
    b = twin.step([0.2, 0.1], 0.01)
    np.testing.assert_array_equal(a.state, b.state)
    if plant._layout is not None:
        assert twin._layout is not None and int(twin._layout[0]) == int(twin.model._address)
        assert int(twin._layout[1]) == int(twin.data._address)


def test_steady_push_rows_are_the_rows_at_every_time_of_the_step() -> None:
    """Between two push edges the cached rows are push_rows' at the step's start, middle, end.

    A step with an edge in (t0, t1] gets None (the plant then cuts it at the edges).
    """
    from twip.disturbances import push_rows

    plant = MujocoPlant()
    pushes = _recorded_pushes()
    edges = sorted({e for p in pushes for e in (p.start, p.end)})
    rng = np.random.default_rng(3)
    starts = np.concatenate([rng.uniform(-0.05, 0.3, 300), np.array(edges) - 0.01,
                             np.array(edges)])
    found = 0
    for t0 in np.round(starts, 4):
        t1 = t0 + 0.01
        rows = plant._steady_rows(pushes, float(t0), float(t1))
        inside = any(t0 < e <= t1 for e in edges)
        assert (rows is None) == inside, (t0, t1)
        if rows is not None:
            found += 1
            for t in (t0, 0.5 * (t0 + t1), t1):
                np.testing.assert_array_equal(rows, push_rows(pushes, t))
    assert found > 200
    assert plant._steady_rows(list(pushes), 0.2, 0.21) is None  # a list may change


def test_plants_in_threads_probe_once_and_step_as_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """Plants built and stepped in four threads at once: one probe, each run as alone.

    The layout probe writes sentinel values into a plant's own model and data and caches
    what it finds per process; with the cache emptied, four threads that reach it at once
    must leave one entry, and every plant steps exactly as a plant alone does.
    """
    import threading

    from twip.plants.mujoco import tick

    alone = _recorded_loop(MujocoPlant(), _recorded_pushes(), 20)
    monkeypatch.setattr(tick, "_OFFSETS", [])
    start, inside, runs = threading.Barrier(4), threading.Barrier(4), [None] * 4
    probe = tick._probe_data

    def probe_together(data):  # holds a probing thread until all four are in (unguarded)
        try:
            inside.wait(timeout=2.0)
        except threading.BrokenBarrierError:  # guarded: the others wait outside
            pass
        return probe(data)

    monkeypatch.setattr(tick, "_probe_data", probe_together)

    def run(k: int) -> None:
        plant = MujocoPlant()
        start.wait()
        runs[k] = _recorded_loop(plant, _recorded_pushes(), 20)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(tick._OFFSETS) == 1
    for k in range(4):
        np.testing.assert_array_equal(runs[k], alone)
