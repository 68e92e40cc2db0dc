"""The PyBullet plant: conventions against the built-in plant, pushes, symmetry, energy.

PyBullet integrates with a first-order method, so the plant's difference from the
built-in plant (RK45 at tight tolerances) shrinks in proportion to the timestep; the
tests check that convergence rather than a tolerance tuned to one timestep.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

pytest.importorskip("pybullet")

from twip.disturbances import Push
from twip.exceptions import ParameterError, ShapeError
from twip.model import DQ_SLICE, Q_SLICE, STATE_SIZE, State, TWIPModel
from twip.params import RobotParams
from twip.plants import build_plant
from twip.plants.pybullet import PybulletPlant
from twip.scenarios import plant_name
from twip.simulation import Plant, TWIPPlant, make_state

PERIOD = 0.01  # [s]
#: The robot without the friction the linearization and the energy leave out.
FRICTIONLESS = RobotParams().replace(motor_viscous_friction=0.0, rolling_resistance_viscous=0.0,
                                     rolling_resistance_coefficient=0.0)


def trajectory(plant: Plant, state: np.ndarray, torques, pushes=()) -> np.ndarray:
    """Return the states (n + 1, 9) after reset and after each step of ``PERIOD``."""
    out = [plant.reset(state).state]
    for tau in torques:
        out.append(plant.step(tau, PERIOD, pushes).state)
    return np.array(out)


@pytest.fixture
def plant():
    plant = PybulletPlant()
    yield plant
    plant.close()


def test_satisfies_protocol_and_observation_shapes(plant: PybulletPlant) -> None:
    assert isinstance(plant, Plant)
    first = plant.reset(make_state(0.05))
    assert first.ground is None  # Bullet solves the contact forces only when it steps
    np.testing.assert_array_equal(first.contact, [1.0, 1.0])
    obs = plant.step([0.5, -0.2], PERIOD)
    assert obs.time == pytest.approx(PERIOD)
    assert obs.state.shape == (STATE_SIZE,) and np.all(np.isfinite(obs.state))
    for field in (obs.slip, obs.applied_torque, obs.contact, obs.body_velocity,
                  obs.ground.tangential, obs.ground.normal):
        assert field.shape == (2,) and np.all(np.isfinite(field))
    assert math.isfinite(obs.ground.lateral)
    # the wheels carry the robot's weight
    p = plant.params
    assert obs.ground.normal.sum() == pytest.approx(p.total_mass * p.gravity, rel=0.05)


def test_reset_state_is_observed_back(plant: PybulletPlant) -> None:
    state = make_state(0.2, x=0.3, y=-0.4, psi=1.1, theta=(0.5, -0.7), dphi=0.3,
                       dtheta=(1.5, 1.0))
    np.testing.assert_allclose(plant.reset(state).state, state, atol=1e-9)
    v = plant.params.wheel_radius * 0.5 * (1.5 + 1.0)
    yaw_rate = plant.params.wheel_radius / plant.params.wheel_distance * (1.5 - 1.0)
    np.testing.assert_allclose(plant.observe().body_velocity, [v, yaw_rate], atol=1e-9)


@pytest.mark.parametrize("state", [make_state(0.05), make_state(0.05, psi=0.7,
                                                                  dtheta=(1.0, -1.0))])
def test_falling_converges_to_the_builtin_plant(state) -> None:
    """Open loop, no torque: the difference halves with the timestep (first order)."""
    builtin = trajectory(TWIPPlant(), state, [[0.0, 0.0]] * 50)
    errors = []
    for timestep in (0.001, 0.0005):
        bullet = PybulletPlant(timestep=timestep)
        errors.append(np.max(np.abs(trajectory(bullet, state, [[0.0, 0.0]] * 50) - builtin)))
        bullet.close()
    assert errors[1] < 0.6 * errors[0]
    assert errors[1] < 0.01  # against a motion of ~0.7 rad over the 0.5 s


def test_torque_pulse_agrees_with_the_linearization() -> None:
    """A small open-loop pulse: every plant follows the zero-order-hold linear model."""
    A, B = TWIPModel(FRICTIONLESS).linearize()
    block = expm(np.block([[A, B], [np.zeros((2, 8))]]) * PERIOD)
    Ad, Bd = block[:6, :6], block[:6, 6:]
    torques = [[0.3, 0.3]] * 10 + [[0.0, 0.0]] * 10
    x, linear = np.zeros(6), [np.zeros(6)]
    for tau in torques:
        x = Ad @ x + Bd @ np.array(tau)
        linear.append(x)
    expected = np.array(linear)
    scale = np.max(np.abs(expected), axis=0)
    plants: list[Plant] = [TWIPPlant(FRICTIONLESS), PybulletPlant(FRICTIONLESS)]
    try:
        from twip.plants.mujoco import MujocoPlant

        plants.append(MujocoPlant(FRICTIONLESS))
    except ImportError:  # the third engine is optional here
        pass
    for plant in plants:
        states = trajectory(plant, make_state(0.0), torques)
        got = np.column_stack([states[:, Q_SLICE], states[:, DQ_SLICE]])
        assert np.all(np.max(np.abs(got - expected), axis=0) < 0.01 * scale)


def test_energy_is_conserved_without_friction() -> None:
    """No torque, no friction: the released pendulum's energy drifts by O(timestep) only."""
    model = TWIPModel(FRICTIONLESS)
    drifts = []
    for timestep in (0.001, 0.0005):
        plant = PybulletPlant(FRICTIONLESS, timestep=timestep)
        states = trajectory(plant, make_state(0.1), [[0.0, 0.0]] * 50)
        energy = np.array([model.energy(s[Q_SLICE], s[DQ_SLICE]) for s in states])
        drifts.append(float(np.max(np.abs(energy - energy[0]))))
        plant.close()
        assert states[-1, State.PHI] > 0.5  # it did fall: kinetic energy ~ potential lost
    assert drifts[1] < 0.6 * drifts[0]
    assert drifts[1] < 1e-3 * model.energy([0.1, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_equal_torques_do_not_turn(plant: PybulletPlant) -> None:
    states = trajectory(plant, make_state(0.0), [[2.0, 2.0]] * 30)
    assert abs(states[-1, State.DTHETA_R]) > 1.0  # it moved
    assert np.max(np.abs(states[:, [State.Y, State.PSI]])) < 1e-9
    np.testing.assert_allclose(states[:, State.THETA_R], states[:, State.THETA_L], atol=1e-9)


def test_positive_torque_pitches_forward_wheels_backward(plant: PybulletPlant) -> None:
    states = trajectory(plant, make_state(0.0), [[1.0, 1.0]] * 10)
    assert states[-1, State.PHI] > 0.0 and states[-1, State.DTHETA_R] < 0.0
    assert states[-1, State.X] < 0.0


def test_faster_right_wheel_turns_left(plant: PybulletPlant) -> None:
    states = trajectory(plant, make_state(0.0), [[-1.0, 1.0]] * 20)
    assert states[-1, State.DTHETA_R] > states[-1, State.DTHETA_L]
    assert states[-1, State.PSI] > 0.0


@pytest.mark.parametrize("force, point", [((60.0, 0.0, 0.0), (0.0, 0.0, 0.5)),
                                          ((-60.0, 0.0, 0.0), (0.0, 0.03, 1.0)),
                                          ((0.0, 40.0, -20.0), (0.05, 0.0, 1.0))])
def test_push_matches_the_builtin_plant(force, point) -> None:
    """A push acts in the heading frame at a body point (also while the robot is turned)."""
    state = make_state(0.0, psi=0.8)
    push = Push(force=force, point=point, start=0.05, duration=0.1)
    builtin = trajectory(TWIPPlant(), state, [[0.0, 0.0]] * 30, (push,))
    bullet = trajectory(PybulletPlant(), state, [[0.0, 0.0]] * 30, (push,))
    unpushed = trajectory(PybulletPlant(), state, [[0.0, 0.0]] * 30)
    effect = np.max(np.abs(builtin - trajectory(TWIPPlant(), state, [[0.0, 0.0]] * 30)))
    assert effect > 0.05  # the push did something
    assert np.max(np.abs(bullet - builtin)) < 0.01 * effect
    assert np.max(np.abs(bullet - unpushed)) > 0.5 * effect


def test_forward_push_accelerates_the_body_forward(plant: PybulletPlant) -> None:
    push = Push(force=(60.0, 0.0, 0.0), point=(0.0, 0.0, 0.5), start=0.0, duration=0.1)
    plant.reset(make_state(0.0, psi=2.0))
    obs = plant.step([0.0, 0.0], 0.1, (push,))
    assert obs.body_velocity[0] > 0.05  # 6 N·s on 20 kg, part of it into the wheels
    heading = np.array([math.cos(2.0), math.sin(2.0)])
    assert float(heading @ obs.position) > 0.0


def test_push_acts_over_exactly_its_window(plant: PybulletPlant) -> None:
    """A push cut by step edges gives the same motion as one step over it."""
    push = Push(force=(50.0, 0.0, 0.0), point=(0.0, 0.0, 1.0), start=0.013, duration=0.021)
    plant.reset(make_state(0.0))
    whole = plant.step([0.0, 0.0], 0.05, (push,)).state
    plant.reset(make_state(0.0))
    for _ in range(5):
        parts = plant.step([0.0, 0.0], 0.01, (push,)).state
    np.testing.assert_allclose(parts, whole, atol=1e-6)


def test_incline_matches_the_builtin_plant() -> None:
    builtin = trajectory(TWIPPlant(incline=0.1), make_state(0.0), [[0.0, 0.0]] * 30)
    bullet = trajectory(PybulletPlant(incline=0.1), make_state(0.0), [[0.0, 0.0]] * 30)
    assert builtin[-1, State.X] < -0.01  # rolled downhill
    assert np.max(np.abs(bullet - builtin)) < 0.01 * np.max(np.abs(builtin))


def test_closed_loop_agrees_with_the_builtin_plant() -> None:
    """The study's controller from its release state, unpushed for 2 s, on both plants."""
    from twip.closed_loop import run_closed_loop
    from twip.robustness import STUDY_TASK, build_study_controller, build_study_reference

    params = STUDY_TASK.build_params()
    phis = []
    for plant in (TWIPPlant(params), PybulletPlant(params)):
        log = run_closed_loop(plant, build_study_controller("dmd-mpc-adaptive", params, None),
                              build_study_reference("dmd-mpc-adaptive", params), 2.0,
                              pushes=(), initial_state=STUDY_TASK.initial_state())
        phis.append(np.asarray(log["phi"]))
    assert np.max(np.abs(phis[0])) > 0.05  # it balanced from 0.1 rad
    assert np.max(np.abs(phis[1] - phis[0])) < 5e-3 * np.max(np.abs(phis[0]))


def test_wheels_slip_on_a_slippery_floor() -> None:
    plant = PybulletPlant(RobotParams(friction_coefficient=0.05))
    plant.reset(make_state(0.0))
    obs = plant.step([10.0, 10.0], 0.1)
    assert np.all(obs.slip > 0.1)
    # the floor's force stays in the friction cone
    assert np.all(np.abs(obs.ground.tangential) <= 0.05 * obs.ground.normal * 1.01 + 1e-9)
    plant.close()


def test_torque_is_saturated(plant: PybulletPlant) -> None:
    obs = plant.step([50.0, -50.0], PERIOD)
    limit = plant.params.max_torque
    np.testing.assert_array_equal(obs.applied_torque, [limit, -limit])


@pytest.mark.parametrize("settings, match", [({"timestep": 0.0}, "timestep"),
                                             ({"solver_iterations": 0}, "solver_iterations"),
                                             ({"incline": 2.0}, "incline")])
def test_invalid_settings_raise(settings, match) -> None:
    with pytest.raises(ParameterError, match=match):
        PybulletPlant(**settings)


def test_invalid_torque_and_duration_raise(plant: PybulletPlant) -> None:
    with pytest.raises(ShapeError):
        plant.step([1.0], PERIOD)
    with pytest.raises(ShapeError):
        plant.step([math.nan, 0.0], PERIOD)
    with pytest.raises(ParameterError, match="duration"):
        plant.step([0.0, 0.0], 0.0)


def test_build_plant_by_name_and_close() -> None:
    plant = build_plant("pybullet", RobotParams(), {"timestep": 0.001})
    assert isinstance(plant, PybulletPlant) and plant.timestep == 0.001
    assert plant_name(plant) == "pybullet"
    plant.close()
    plant.close()  # idempotent
    assert plant.client == -1


def test_engine_disagreement_pairs_trials_by_index() -> None:
    from twip.robustness import engine_disagreement, format_disagreement

    def record(plant: str, trial: int, success: bool, speed: float, fell: bool = False):
        return {"plant": plant, "condition": "nominal", "controller": "dmd-mpc", "trial": trial,
                "success": success, "fell": fell, "constant_push_speed": speed}

    records = [record("builtin", 0, True, 0.10), record("pybullet", 0, False, 0.30),
               record("builtin", 1, True, 0.05), record("pybullet", 1, True, 0.15),
               record("builtin", 2, True, 0.05), record("pybullet", 2, False, math.inf, True),
               record("pybullet", 3, False, 0.5)]  # unpaired: not counted
    (row,) = engine_disagreement(records)
    assert row["plants"] == ("builtin", "pybullet") and row["paired"] == 3
    assert row["outcome_differs"] == 2 and row["fall_differs"] == 1
    assert row["median_speed_difference"] == pytest.approx(0.15)  # of +0.2 and +0.1
    assert "builtin / pybullet" in format_disagreement([row])


# --- the user's URDF (twip run --plant pybullet --model FILE.urdf) ---------------------------


def write_urdf(path, params: RobotParams, wheel: str = "sphere", tail: float = 0.0):
    """Write ``params`` as a URDF: a body link, two continuous wheel joints, a locked tail.

    The wheels touch through a sphere (the twip-built plant's contact) or a cylinder of
    radius R; ``tail`` in [kg] hangs on a revolute "tail" joint on the body's long axis
    (at the axle: it adds mass but moves neither the CoM line nor the products of inertia;
    the importer locks it, as the plant must). Returns ``path``.
    """
    p, L, R, W = params, params.axle_to_com, params.wheel_radius, params.wheel_distance
    geometry = (f'<sphere radius="{R!r}"/>' if wheel == "sphere"
                else f'<cylinder radius="{R!r}" length="0.02"/>')
    turn = "" if wheel == "sphere" else ' rpy="1.5707963267948966 0 0"'

    def wheel_link(side: str, y: float) -> str:
        return f"""
  <link name="{side}_wheel"><inertial><mass value="{p.wheel_mass!r}"/>
    <inertia ixx="{p.wheel_diametral_inertia!r}" iyy="{p.wheel_inertia!r}"
      izz="{p.wheel_diametral_inertia!r}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin{turn}/><geometry>{geometry}</geometry></collision></link>
  <joint name="{side}_wheel_joint" type="continuous">
    <parent link="body"/><child link="{side}_wheel"/><origin xyz="0 {y!r} 0"/>
    <axis xyz="0 1 0"/><limit effort="{p.max_torque!r}" velocity="{p.max_motor_speed!r}"/>
    <dynamics damping="{p.motor_viscous_friction!r}"/></joint>"""

    tail_links = "" if not tail else f"""
  <link name="tail"><inertial><mass value="{tail!r}"/>
    <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="tail_joint" type="revolute"><parent link="body"/><child link="tail"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"""
    path.write_text(f"""<?xml version="1.0"?>
<robot name="round-trip">
  <link name="body"><inertial><origin xyz="0 0 {L!r}"/><mass value="{p.body_mass!r}"/>
    <inertia ixx="{p.body_inertia_xx!r}" iyy="{p.body_inertia_yy!r}"
      izz="{p.body_inertia_zz!r}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  {wheel_link("right", -W / 2)}{wheel_link("left", W / 2)}{tail_links}
</robot>
""")
    return path


def _lqr_push_run(plant, params, duration: float = 3.0):
    """The LQR from 0.1 rad, a 60 N push at 1 s (scaled to the robot): pitch, yaw (n,)."""
    from twip.closed_loop import run_closed_loop
    from twip.controllers import build_controller
    from twip.references import CommandReference

    scale = params.total_mass / RobotParams().total_mass
    push = Push((60.0 * scale, 0.0, 0.0), (0.0, 0.02, 2.0 * params.axle_to_com), 1.0, 0.1)
    log = run_closed_loop(plant, build_controller("lqr", params),
                          CommandReference.for_robot(params), duration, pushes=(push,),
                          initial_state=make_state(0.1))
    assert not log.fell and log.error is None
    return np.asarray(log["phi"]), np.asarray(log["psi"])


@pytest.mark.parametrize("wheel", ["sphere", "cylinder"])
def test_a_urdf_written_from_params_runs_as_the_params_built_plant(tmp_path, wheel) -> None:
    """Round trip: params → URDF → import → PyBullet from the URDF = PyBullet from the params.

    The imported wheel values are the written ones; the tail joint is locked; the LQR's
    release and push agree in pitch and yaw (the push is off-centre) within 1e-5 of the
    pitch's range (measured 2.4e-7 rad of 0.18 rad: the locked tail is a link of its own
    in Bullet's multibody). The file's cylinder wheels touch through the plant's spheres
    (``contact="spheres"``), so both files give the same run.
    """
    from twip.plants.pybullet.imported import ImportedPybulletPlant

    params = RobotParams()
    path = write_urdf(tmp_path / "robot.urdf", params, wheel, tail=1.0)
    given = params.replace(friction_coefficient=0.8)  # a URDF has no friction
    plant = ImportedPybulletPlant(given, model=path)
    imported = plant.params
    assert plant.locked == ["tail_joint"] and plant_name(plant) == "pybullet"
    for field in ("wheel_mass", "wheel_inertia", "wheel_diametral_inertia", "wheel_distance",
                  "wheel_radius", "max_torque", "motor_viscous_friction"):
        assert getattr(imported, field) == pytest.approx(getattr(params, field), rel=1e-9)
    assert imported.body_mass == pytest.approx(params.body_mass + 1.0)
    built = PybulletPlant(imported)
    phi_urdf, psi_urdf = _lqr_push_run(plant, imported)
    phi_params, psi_params = _lqr_push_run(built, imported)
    plant.close()
    built.close()
    scale = np.max(np.abs(phi_params))
    assert scale > 0.05 and np.max(np.abs(psi_params)) > 1e-3  # it balanced and turned
    assert np.max(np.abs(phi_urdf - phi_params)) < 1e-5 * scale
    assert np.max(np.abs(psi_urdf - psi_params)) < 1e-5 * scale


def test_the_example_urdf_with_locked_knees_balances_on_pybullet(tmp_path) -> None:
    """The wheeled biped's conventions hold on PyBullet, and it runs as its imported parameters.

    Left wheel first, a mirrored motor, the CoM behind the axle, locked knees: the same
    LQR run agrees with the twip-built PyBullet plant of its imported parameters within
    1e-4 of the pitch's range (measured 1.9e-6 rad of 0.20 rad; the import drops the
    torso's small product of inertia).
    """
    from twip.plants.pybullet.imported import ImportedPybulletPlant

    model = Path(__file__).resolve().parents[1] / "examples" / "robots" / "wheeled-biped.urdf"
    plant = ImportedPybulletPlant(model=model)
    assert sorted(plant.locked) == ["left_knee", "right_knee"]
    first = plant.reset(make_state(0.0))
    np.testing.assert_array_equal(first.contact, [1.0, 1.0])
    np.testing.assert_allclose(first.state, make_state(0.0), atol=1e-7)
    # a positive torque on the body pitches it forward and rolls both wheels backward
    after = trajectory(plant, make_state(0.0), [[0.5, 0.5]] * 10)[-1]
    assert after[State.PHI] > 0.0 and after[State.DTHETA_R] < 0.0 and after[State.DTHETA_L] < 0.0
    assert abs(after[State.DTHETA_R] - after[State.DTHETA_L]) < 1e-3 * abs(after[State.DTHETA_R])
    built = PybulletPlant(plant.params)
    phi_urdf, _ = _lqr_push_run(plant, plant.params)
    phi_params, _ = _lqr_push_run(built, plant.params)
    plant.close()
    built.close()
    assert np.max(np.abs(phi_urdf - phi_params)) < 1e-4 * np.max(np.abs(phi_params))


def test_twip_run_on_pybullet_from_the_users_urdf(tmp_path, capsys) -> None:
    """`twip run station-keeping --robot robot.toml --plant pybullet --model FILE.urdf` runs."""
    import json

    from twip.cli import main

    model = Path(__file__).resolve().parents[1] / "examples" / "robots" / "wheeled-biped.urdf"
    robot = tmp_path / "robot.toml"
    assert main(["import-robot", str(model), "--out", str(robot)]) == 0
    out = tmp_path / "run"
    code = main(["run", "station-keeping", "--robot", str(robot), "--plant", "pybullet",
                 "--model", str(model), "--duration", "2.5", "--no-plots", "--quiet",
                 "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot_model"] == str(model) and summary["plant"] == "pybullet"
    assert not summary["metrics"]["fell"]


def test_an_mjcf_model_is_refused_naming_the_mujoco_plant() -> None:
    """PyBullet runs URDF files only: an MJCF model gets a ParameterError naming --plant mujoco."""
    from twip.plants.pybullet.imported import ImportedPybulletPlant

    model = Path(__file__).resolve().parents[1] / "examples" / "robots" / "balance-bot.xml"
    with pytest.raises(ParameterError, match=r"model = '<mujoco>' is invalid: .*--plant mujoco"):
        ImportedPybulletPlant(RobotParams(), model=model)
