"""Tests of the Gymnasium environments: API, seeding, rewards, wrappers and policies."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import twip.envs  # noqa: E402
from twip.envs import ENV_IDS, ControllerPolicy, run_episode  # noqa: E402
from twip.envs.core import MAX_EPISODE_STEPS  # noqa: E402
from twip.envs.policy import _HeldCommand  # noqa: E402
from twip.exceptions import ConfigError, ParameterError, ShapeError  # noqa: E402
from twip.model import State  # noqa: E402
from twip.params import RobotParams  # noqa: E402
from twip.plants import build_plant  # noqa: E402
from twip.references import Body, CommandReference, Profile  # noqa: E402
from twip.simulation import Observation, make_state  # noqa: E402

HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
HAS_SB3 = importlib.util.find_spec("stable_baselines3") is not None
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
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


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_env_checker_passes(env_id, plant):
    """Gymnasium's env checker accepts every registered env on every plant, no warning."""
    env = gymnasium.make(env_id, plant=plant)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.skipif(not HAS_SB3, reason="Stable-Baselines3 not installed: pip install "
                    "'twip-mpc[rl]'")
@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_sb3_env_checker_passes(env_id):
    """Stable-Baselines3's env checker accepts every registered env, no warning."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(env_id)
    sb3_check_env(env, warn=True)
    env.close()


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_spaces_are_float32_and_normalised(env_id):
    """Actions are a float32 Box in [-1, 1]; observations are float32, state first."""
    params = RobotParams(max_torque=7.5)
    env = gymnasium.make(env_id, robot=params)
    assert env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.high, [1.0, 1.0])
    np.testing.assert_array_equal(env.action_space.low, [-1.0, -1.0])
    assert env.unwrapped.torque_scale == 7.5
    size = 11 if "Tracking" in env_id else 9
    assert env.observation_space.shape == (size,)
    assert env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    assert env.observation_space.high[3] == pytest.approx(np.pi)  # pitch
    observation, _ = env.reset(seed=0)
    assert observation.dtype == np.float32 and observation in env.observation_space
    observation, *_ = env.step(env.action_space.sample())
    assert observation.dtype == np.float32 and observation in env.observation_space
    env.close()


def test_action_scaling_round_trip():
    """An action a applies tau_max * clip(a, -1, 1) N·m, as the plant stepped directly does."""
    params = RobotParams(max_torque=7.5)
    env = gymnasium.make("twip/Balance-v0", robot=params, push_interval=0.0).unwrapped
    torques = np.array([[7.5, -7.5], [3.0, -1.5], [0.0, 0.0], [-7.5, 2.25]])
    for torque in torques:
        action = env.action_from_torque(torque)
        assert action.dtype == np.float32 and action in env.action_space
        np.testing.assert_allclose(env.torque(action), torque, rtol=1e-6)
    np.testing.assert_array_equal(env.torque([2.0, -3.0]), [7.5, -7.5])  # clipped
    np.testing.assert_array_equal(env.action_from_torque([20.0, -20.0]), [1.0, -1.0])
    start = make_state(0.05)
    plant = build_plant("builtin", params, {"method": "RK45-compiled"})
    plant.reset(start, 0.0)
    env.reset(seed=0, options={"state": start})
    for action in ([0.4, -0.2], [1.0, 1.0], [-0.7, 0.3]):
        observation, _, _, _, info = env.step(np.array(action, dtype=np.float32))
        expected = plant.step(7.5 * np.array(action, dtype=np.float32).astype(np.float64),
                              env.control_period, ())
        np.testing.assert_allclose(info["torque"], 7.5 * np.asarray(action), rtol=1e-6)
        np.testing.assert_allclose(observation, expected.state.astype(np.float32), rtol=1e-6)


def test_max_episode_steps_on_the_spec():
    """The specs carry max_episode_steps; an episode is truncated at that many steps."""
    for env_id in ENV_IDS:
        assert gymnasium.spec(env_id).max_episode_steps == MAX_EPISODE_STEPS
    env = gymnasium.make("twip/Balance-v0")
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS
    # the env's own default duration is the same 1000 steps of 10 ms
    assert env.unwrapped.max_steps == MAX_EPISODE_STEPS
    assert env.unwrapped.duration == pytest.approx(MAX_EPISODE_STEPS * 0.01)
    short = gymnasium.make("twip/Balance-v0", max_episode_steps=30, push_interval=0.0)
    short.reset(seed=0, options={"state": np.zeros(9)})  # upright: no fall under zero torque
    for step in range(1, 31):
        _, _, terminated, truncated, info = short.step(np.zeros(2, dtype=np.float32))
        assert not terminated
        assert truncated == (step == 30)
    assert info["time"] == pytest.approx(0.3)


def test_duration_or_step_limit_whichever_first():
    """A duration shorter than the step limit ends the episode; a longer one needs both."""
    def length(env):
        env.reset(seed=0, options={"state": np.zeros(9)})
        steps = 0
        while True:
            _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
            steps += 1
            if terminated or truncated:
                return steps, truncated

    assert length(gymnasium.make("twip/Balance-v0", duration=0.2, push_interval=0.0)) \
        == (20, True)
    assert length(gymnasium.make("twip/Balance-v0", duration=0.5, push_interval=0.0,
                                 max_episode_steps=25)) == (25, True)
    assert length(gymnasium.make("twip/Balance-v0", duration=0.5, push_interval=0.0,
                                 max_episode_steps=80)) == (50, True)


def test_reward_and_termination_keep_their_meaning():
    """The reward is r_balance of the applied torques; a fall (|phi| > 1.2, lift-off) ends it."""
    env = gymnasium.make("twip/Balance-v0", push_interval=0.0).unwrapped
    params = env.params
    env.reset(seed=4)
    env.action_space.seed(4)
    fell = False
    for _ in range(400):
        action = env.action_space.sample()
        _, reward, terminated, _, info = env.step(action)
        state = env.observation.state
        v = params.wheel_radius * 0.5 * (state[State.DTHETA_R] + state[State.DTHETA_L])
        effort = 0.5 * np.sum((info["torque"] / params.max_torque) ** 2)
        expected = 1.0 - (state[State.PHI] / 1.2) ** 2 - 0.1 * v**2 - 0.01 * effort
        assert reward == pytest.approx(expected, rel=1e-12)
        assert np.allclose(info["torque"], params.max_torque * action)
        ground = env.observation.ground
        lifted = ground is not None and float(np.min(ground.normal)) < 0.0
        assert terminated == (abs(state[State.PHI]) > 1.2 or lifted)
        if terminated:
            fell = True
            break
    assert fell  # random torques knock the robot over


def test_robot_from_toml(tmp_path):
    """The robot can be given as the path of a robot.toml."""
    path = tmp_path / "robot.toml"
    RobotParams(body_mass=11.0, max_torque=9.0).to_toml(path)
    env = gymnasium.make("twip/Balance-v0", robot=str(path))
    assert env.unwrapped.params.body_mass == 11.0
    assert env.unwrapped.torque_scale == 9.0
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
    with pytest.raises(ShapeError, match=r"expected the normalised torques"):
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


def test_controller_policy_acts_in_normalised_torques():
    """ControllerPolicy returns the controller's torques divided by max_torque."""
    env = gymnasium.make("twip/Balance-v0", push_interval=0.0).unwrapped
    policy = ControllerPolicy("lqr", env)
    state = make_state(0.08)
    observation, _ = env.reset(seed=0, options={"state": state})
    policy.reset()
    action = policy(observation)
    assert action.dtype == np.float32 and action in env.action_space
    reference = ControllerPolicy("lqr", env)
    reference.reset()
    torque = reference.controller.control(Observation(time=0.0, state=state),
                                          reference._relative)
    np.testing.assert_allclose(action, np.clip(torque / env.torque_scale, -1, 1), rtol=1e-5)
    assert np.any(np.abs(action) > 1e-3)  # a leaning robot is pushed back


@pytest.mark.skipif(not HAS_SB3, reason="Stable-Baselines3 not installed: pip install "
                    "'twip-mpc[rl]'")
def test_ppo_example_runs(capsys, monkeypatch):
    """examples/ppo_balance.py trains for a few hundred steps and evaluates (no learning)."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    sys.modules.pop("ppo_balance", None)
    import ppo_balance

    assert ppo_balance.main(["--steps", "300", "--eval-episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "episode 0: return" in out
    assert "episodes balanced for 250 steps (5 s) after 300 steps" in out
    env = ppo_balance.make_env()
    observation, _ = env.reset(seed=0)
    assert observation.shape == (4,) and observation.dtype == np.float32
    pitch = env.unwrapped.observation.state[State.PHI]
    assert observation[0] == pytest.approx(pitch / 0.2, rel=1e-6)
    assert env.spec.max_episode_steps == 250
    assert env.unwrapped.max_steps == 250  # the env's duration agrees with the limit
    assert math.isclose(env.unwrapped.control_period, 0.02)


def test_gymnasium_page_prints_what_it_shows(capsys):
    """The first example of docs/gymnasium.md prints exactly its Output block."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "gymnasium.md").read_text()
    section = page.split("## Fifteen lines", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    shown = section.split("```text\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "docs/gymnasium.md", "exec"), {"__name__": "docs_example"})
    assert capsys.readouterr().out == shown
