"""Tests of the Gymnasium environments: API, seeding, rewards, wrappers and policies."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import twip.envs  # noqa: E402
from twip.envs import ENV_IDS, ControllerPolicy, run_episode  # noqa: E402
from twip.envs.policy import _HeldCommand  # noqa: E402
from twip.exceptions import ConfigError, ParameterError, ShapeError  # noqa: E402
from twip.params import RobotParams  # noqa: E402
from twip.references import Body, CommandReference, Profile  # noqa: E402

HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
PLANTS = ["builtin", pytest.param("mujoco", marks=pytest.mark.skipif(
    not HAS_MUJOCO, reason="MuJoCo not installed: pip install 'twip-mpc[mujoco]'"))]


class RandomPolicy:
    """Uniform random torques, seeded."""

    def __init__(self, env, seed: int = 0) -> None:
        self.space = env.action_space
        self.space.seed(seed)

    def __call__(self, observation):
        """Return a random action."""
        return self.space.sample()


@pytest.mark.filterwarnings("ignore:.*(symmetric and normalized|infinity).*")
@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_env_checker_passes(env_id, plant):
    """Gymnasium's env checker accepts every registered env on every plant."""
    env = gymnasium.make(env_id, plant=plant)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_spaces_are_physical(env_id):
    """Actions are the torques at ±τ_max; the observation starts with the 9 states."""
    params = RobotParams(max_torque=7.5)
    env = gymnasium.make(env_id, robot=params)
    np.testing.assert_array_equal(env.action_space.high, [7.5, 7.5])
    np.testing.assert_array_equal(env.action_space.low, [-7.5, -7.5])
    size = 11 if "Tracking" in env_id else 9
    assert env.observation_space.shape == (size,)
    assert env.observation_space.high[3] == pytest.approx(np.pi)  # pitch
    env.close()


def test_robot_from_toml(tmp_path):
    """The robot can be given as the path of a robot.toml."""
    path = tmp_path / "robot.toml"
    RobotParams(body_mass=11.0, max_torque=9.0).to_toml(path)
    env = gymnasium.make("twip/Balance-v0", robot=str(path))
    assert env.unwrapped.params.body_mass == 11.0
    assert env.action_space.high[0] == 9.0
    env.close()


def test_bad_arguments():
    """An unknown plant or robot, or a bad duration, is a clear TwipError."""
    with pytest.raises(ConfigError, match="plant = 'gazebo'"):
        gymnasium.make("twip/Balance-v0", plant="gazebo")
    with pytest.raises(ConfigError, match="robot = 3"):
        gymnasium.make("twip/Balance-v0", robot=3)
    with pytest.raises(ParameterError, match="duration"):
        gymnasium.make("twip/Balance-v0", duration=-1.0)
    env = gymnasium.make("twip/Balance-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ShapeError, match=r"expected the torques"):
        env.step(np.zeros(3))
    assert env.metadata["render_fps"] == 100  # one frame per 10 ms step


def _episode(env, seed, steps=60):
    policy = RandomPolicy(env, seed=seed)
    observation, _ = env.reset(seed=seed)
    rows, rewards = [observation], []
    for _ in range(steps):
        observation, reward, terminated, truncated, _ = env.step(policy(observation))
        rows.append(observation)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(rows), np.array(rewards)


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_same_seed_same_episode(env_id, plant):
    """Two resets with one seed give identical episodes; another seed differs."""
    env = gymnasium.make(env_id, plant=plant)
    first = _episode(env, seed=3)
    _episode(env, seed=8)  # something in between, to show the reset forgets it
    second = _episode(env, seed=3)
    other = _episode(env, seed=4)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert not np.array_equal(first[0][0], other[0][0])
    env.close()


def test_seed_draws_the_pushes():
    """The pushes follow the seed: same seed, same pushes; within the force range."""
    env = gymnasium.make("twip/Balance-v0").unwrapped
    env.reset(seed=5)
    pushes = env.pushes
    env.reset(seed=6)
    assert env.pushes != pushes
    env.reset(seed=5)
    assert env.pushes == pushes
    assert [p.start for p in pushes] == [2.0, 4.0, 6.0, 8.0]
    low, high = env.push_force
    assert all(low <= abs(p.force[0]) <= high for p in pushes)


def test_dmd_mpc_balances_and_random_actions_fall():
    """The DMD-MPC survives a pushed episode; uniform random torques fall."""
    env = gymnasium.make("twip/Balance-v0", duration=4.5)
    mpc = run_episode(env, ControllerPolicy("dmd-mpc", env), seed=1)
    assert mpc["truncated"] and not mpc["terminated"] and mpc["steps"] == 450
    random = run_episode(env, RandomPolicy(env), seed=1)
    assert random["terminated"] and random["steps"] < 450
    assert mpc["return"] > random["return"]
    env.close()


def test_dmd_mpc_tracks_the_commands():
    """On the tracking task the DMD-MPC follows the commanded speed after the transient."""
    env = gymnasium.make("twip/Tracking-v0", duration=4.0, command_interval=2.0).unwrapped
    policy = ControllerPolicy("dmd-mpc", env)
    observation, _ = env.reset(seed=2)
    policy.reset()
    errors = []
    for _ in range(400):
        observation, _, terminated, truncated, info = env.step(policy(observation))
        assert not terminated
        v_ref, _ = info["command"]
        if 3.5 < info["time"] < 3.995:  # 1.5 s after the command step at 2 s, before 4 s
            errors.append(info["forward_velocity"] - v_ref)
    assert truncated
    assert abs(env.commands[1, 0]) > 0.1  # a real step was commanded
    assert np.sqrt(np.mean(np.square(errors))) < 0.1


@pytest.mark.parametrize("name", ["lqr", "wholebody-mpc"])
def test_baselines_drive_the_env(name):
    """The baselines run on an env through the same policy wrapper."""
    env = gymnasium.make("twip/Balance-v0", duration=1.0, push_interval=0.0)
    result = run_episode(env, ControllerPolicy(name, env), seed=0)
    assert result["truncated"]
    env.close()


def test_policy_period_must_match():
    """A controller whose period differs from the env's is rejected with the fix."""
    env = gymnasium.make("twip/Balance-v0", control_period=0.02)
    with pytest.raises(ConfigError, match="differs from the env's control period"):
        ControllerPolicy("lqr", env)


def test_held_command_integrates_like_command_reference():
    """The policy's reference equals CommandReference of the same piecewise-constant commands."""
    period = 0.01
    values = [(0.0, 0.0)] * 50 + [(0.6, 0.3)] * 70 + [(-0.4, -0.2)] * 30
    held = _HeldCommand(0.5)
    times = np.array([1.2, 1.3])
    for k, (v, r) in enumerate(values):
        if k == 0:
            held.velocity, held.yaw_rate = v, r
        else:
            held.advance(v, r, period)
    t_now = (len(values) - 1) * period  # 1.49 s
    # the same commands as steps: value v_j on [j T, (j+1) T)
    knots_t = [0.0, 0.5, 0.5, 1.2, 1.2]
    speed = Profile(tuple(knots_t), (0.0, 0.0, 0.6, 0.6, -0.4))
    yaw = Profile(tuple(knots_t), (0.0, 0.0, 0.3, 0.3, -0.2))
    expected = CommandReference(speed, yaw, position_reference="absolute",
                                com_height=0.5, wheel_radius=0.1).body_reference(
        t_now + times - times[0], np.zeros(9))
    got = held.body_reference(t_now + times - times[0], np.zeros(9))
    for column in (Body.S, Body.PSI, Body.DS, Body.DPSI):
        np.testing.assert_allclose(got[:, column], expected[:, column], atol=1e-12)


def test_record_episode_statistics():
    """RecordEpisodeStatistics reports the episode's return and length."""
    env = gymnasium.wrappers.RecordEpisodeStatistics(
        gymnasium.make("twip/Balance-v0", duration=0.5))
    rewards = []
    env.reset(seed=0)
    env.action_space.seed(0)
    while True:
        _, reward, terminated, truncated, info = env.step(np.zeros(2))
        rewards.append(reward)
        if terminated or truncated:
            break
    assert info["episode"]["l"] == len(rewards)
    assert info["episode"]["r"] == pytest.approx(sum(rewards))


@pytest.mark.parametrize("plant", PLANTS)
def test_record_video(tmp_path, plant):
    """RecordVideo writes a video of an episode from the rgb_array frames."""
    pytest.importorskip("moviepy")
    env = gymnasium.make("twip/Balance-v0", plant=plant, duration=0.3, render_mode="rgb_array",
                         width=160, height=120)
    try:
        frame = env.unwrapped.render()
    except Exception as exc:  # no OpenGL for MuJoCo's offscreen renderer
        pytest.skip(f"rendering unavailable: {exc}")
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path / "videos"),
                                         episode_trigger=lambda e: True,
                                         disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0


def test_drawing_follows_the_state():
    """The matplotlib drawing of the built-in plant changes with the pitch."""
    env = gymnasium.make("twip/Balance-v0", render_mode="rgb_array", width=200, height=150)
    env.reset(seed=0, options={"state": np.zeros(9)})
    upright = env.render()
    state = np.zeros(9)
    state[3] = 0.6
    env.reset(seed=0, options={"state": state})
    leaning = env.render()
    assert upright.shape == leaning.shape == (150, 200, 3)
    assert np.any(upright != leaning)
    env.close()


def test_human_render_without_display(monkeypatch):
    """render_mode='human' without a display raises a one-line DisplayError."""
    from twip.live import DisplayError

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gymnasium.make("twip/Balance-v0", render_mode="human")
    with pytest.raises(DisplayError, match=r"needs a display.*xvfb-run"):
        env.reset(seed=0)


def test_registration_is_idempotent():
    """Importing twip.envs again or registering again keeps one entry per id."""
    twip.envs.register_envs()
    for env_id in ENV_IDS:
        assert env_id in gymnasium.registry
