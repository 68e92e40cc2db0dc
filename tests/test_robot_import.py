"""Tests of the robot importer (twip.robot_import), the adapter and the imported plant."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twip.adapter import RobotAdapter, warn_if_default_controller
from twip.exceptions import ParameterError, RobotImportError
from twip.model import State
from twip.params import RobotParams

mujoco = pytest.importorskip("mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

from twip.robot_import import import_robot, prepare_robot, read_conventions  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"

#: Known parameters with a CoM offset: the round trip must give them back.
KNOWN = RobotParams(
    body_mass=3.7,
    wheel_mass=0.45,
    body_inertia_xx=0.061,
    body_inertia_yy=0.052,
    body_inertia_zz=0.017,
    wheel_inertia=0.0021,
    wheel_diametral_inertia=0.0013,
    wheel_distance=0.31,
    axle_to_com=0.23,
    wheel_radius=0.07,
    gravity=9.79,
    motor_viscous_friction=0.013,
    friction_coefficient=0.7,
    max_torque=3.5,
    max_motor_speed=55.0,
    com_pitch_offset=-0.087,
)


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def robot_mjcf(
    p: RobotParams,
    *,
    axle: tuple[float, float, float] = (0.01, 0.0, -0.12),
    signs: tuple[float, float] = (1.0, -1.0),
    left_first: bool = True,
    arm: bool = False,
) -> str:
    """Return a standalone MJCF robot built from ``p`` (body frame not on the axle).

    The CoM lies on the line turned by ``p.com_pitch_offset`` from the body's z axis,
    and the body inertia is ``p``'s diagonal in that CoM-line frame. With ``arm`` a
    massive arm on a hinge (to be locked) is added to the body.
    """
    delta, L = p.com_pitch_offset, p.axle_to_com
    rot = _rot_y(delta)
    com = [float(v) for v in np.array(axle) + L * rot[:, 2]]
    inertia = rot @ np.diag([p.body_inertia_xx, p.body_inertia_yy, p.body_inertia_zz]) @ rot.T
    full = " ".join(
        repr(float(v))
        for v in (
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        )
    )
    wheels = {}
    diag = f"{p.wheel_diametral_inertia!r} {p.wheel_inertia!r} {p.wheel_diametral_inertia!r}"
    for name, side, sign in (("right", -1.0, signs[0]), ("left", 1.0, signs[1])):
        pos = [
            float(v) for v in np.array(axle) + np.array([0.0, side * p.wheel_distance / 2.0, 0.0])
        ]
        wheels[name] = f"""
      <body name="{name}_wheel_link" pos="{pos[0]!r} {pos[1]!r} {pos[2]!r}">
        <joint name="{name}_wheel" type="hinge" axis="0 {sign!r} 0"
               damping="{p.motor_viscous_friction!r}"/>
        <inertial pos="0 0 0" mass="{p.wheel_mass!r}" diaginertia="{diag}"/>
        <geom type="cylinder" size="{p.wheel_radius!r} 0.01" zaxis="0 1 0" mass="0"
              friction="{p.friction_coefficient!r} 0.005 0.0001"/>
      </body>"""
    order = ("left", "right") if left_first else ("right", "left")
    arm_text = (
        """
      <body name="arm" pos="0 0 0.2">
        <joint name="shoulder" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.02" mass="0.6"
              contype="0" conaffinity="0"/>
      </body>"""
        if arm
        else ""
    )
    motors = "\n".join(
        f'    <motor name="{n}_motor" joint="{n}_wheel" gear="2" ctrlrange="{-p.max_torque / 2!r} '
        f'{p.max_torque / 2!r}"/>'
        for n in order
    )
    return f"""<mujoco model="known">
  <option gravity="0 0 {-p.gravity!r}"/>
  <worldbody>
    <body name="base" pos="0 0 0.5">
      <inertial pos="{com[0]!r} {com[1]!r} {com[2]!r}" mass="{p.body_mass!r}" fullinertia="{full}"/>
      <geom type="box" size="0.05 0.05 0.05" mass="0" contype="0" conaffinity="0"/>
      {wheels[order[0]]}{wheels[order[1]]}{arm_text}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def _write(tmp_path: Path, text: str, name: str = "robot.xml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_round_trip_recovers_known_parameters(tmp_path: Path) -> None:
    """A model generated from known RobotParams imports back to them (1e-9)."""
    path = _write(tmp_path, robot_mjcf(KNOWN))
    imported = import_robot(path, max_motor_speed=KNOWN.max_motor_speed)
    got, want = imported.params.to_dict(), KNOWN.to_dict()
    # a model file without rolling friction holds no rolling resistance: the import says 0
    for name in ("rolling_resistance_viscous", "rolling_resistance_coefficient"):
        assert got.pop(name) == 0.0
        assert "not in the model file" in imported.sources[name]
    for name, value in want.items():
        if name in ("rolling_resistance_viscous", "rolling_resistance_coefficient"):
            continue
        assert got[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name
    c = imported.conventions
    assert c.wheel_joints == ("right_wheel", "left_wheel")
    assert c.wheel_order == (1, 0)  # the file lists the left wheel first
    assert c.axis_sign == (1.0, -1.0)
    assert np.allclose(c.axle_in_body, (0.01, 0.0, -0.12), atol=1e-12)
    assert imported.dropped == ["removed 2 actuator(s) of the model file"]
    assert "gear" in imported.sources["max_torque"]
    assert set(imported.sources) == set(want)


def test_written_toml_is_a_complete_robot_table(tmp_path: Path) -> None:
    """The written file is read back by RobotParams.from_toml and read_conventions."""
    path = _write(tmp_path, robot_mjcf(KNOWN))
    imported = import_robot(path, max_motor_speed=KNOWN.max_motor_speed)
    target = imported.to_toml(tmp_path / "robot.toml")
    assert RobotParams.from_toml(target) == imported.params
    assert read_conventions(target) == imported.conventions
    assert "body_mass" in imported.report() and "<-" in imported.report()


def _whole_inertia_about(path: Path, posture: dict[str, float], point, axis) -> float:
    """Return MuJoCo's own inertia of the locked robot about a line (mass matrix entry)."""
    prepared = prepare_robot(path, posture=posture)
    spec = prepared.spec
    spec.body(prepared.body).add_joint(
        name="probe", type=mujoco.mjtJoint.mjJNT_HINGE, pos=list(point), axis=list(axis)
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    dense = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, dense)
    probe = model.joint("probe").dofadr[0]
    return float(dense[probe, probe])


@pytest.mark.parametrize("posture", [0.0, 0.4])
def test_inertia_frame_and_com_offset_match_mujoco(tmp_path: Path, posture: float) -> None:
    """The imported inertias, L and δ agree with MuJoCo's mass matrix about three lines.

    A locked arm (at two postures) breaks the symmetry: the products of inertia it adds
    are reported as dropped, and the moments about the CoM-line axes through the axle
    midpoint are m_b·d² + I (body) plus the wheels' share, as MuJoCo computes them.
    """
    path = _write(tmp_path, robot_mjcf(KNOWN, arm=True))
    imported = import_robot(
        path, posture={"shoulder": posture}, max_motor_speed=KNOWN.max_motor_speed
    )
    p, c = imported.params, imported.conventions
    assert imported.locked == ["shoulder"]
    axle = np.array(c.axle_in_body)
    frame = np.array(c.upright_in_body) @ _rot_y(p.com_pitch_offset)  # CoM-line axes
    half = p.wheel_distance / 2.0
    wheels_roll = 2.0 * (p.wheel_diametral_inertia + p.wheel_mass * half**2)
    expected = {
        0: p.body_inertia_xx + p.body_mass * p.axle_to_com**2 + wheels_roll,
        1: p.body_inertia_yy + p.body_mass * p.axle_to_com**2 + 2.0 * p.wheel_inertia,
        2: p.body_inertia_zz + wheels_roll,
    }
    for index, value in expected.items():
        got = _whole_inertia_about(path, {"shoulder": posture}, axle, frame[:, index])
        assert got == pytest.approx(value, rel=1e-9)
    # the axle-to-CoM line: MuJoCo's subtree CoM of the body lies on it at distance L
    prepared = prepare_robot(path, posture={"shoulder": posture})
    model = prepared.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body(prepared.body).id
    rot = data.xmat[body].reshape(3, 3)
    wheel_mass = 2 * p.wheel_mass
    com_all = data.subtree_com[body]
    axle_world = data.xpos[body] + rot @ axle
    com_body = ((p.body_mass + wheel_mass) * com_all - wheel_mass * axle_world) / p.body_mass
    assert np.allclose(com_body, axle_world + p.axle_to_com * (rot @ frame[:, 2]), atol=1e-12)
    assert any("I_xz" in item for item in imported.dropped)


def test_urdf_example_imports_with_locked_knees() -> None:
    """The URDF example: left wheel first, mirrored motor, CoM 2 cm behind the axle."""
    imported = import_robot(EXAMPLES / "wheeled-biped.urdf")
    p, c = imported.params, imported.conventions
    assert sorted(imported.locked) == ["left_knee", "right_knee"]
    assert c.wheel_order == (1, 0) and c.axis_sign == (1.0, -1.0)
    assert p.axle_to_com * math.sin(p.com_pitch_offset) == pytest.approx(-0.02, abs=5e-4)
    assert p.total_mass == pytest.approx(5.0)
    assert p.max_torque == 4.0 and p.max_motor_speed == 30.0
    assert p.wheel_radius == pytest.approx(0.08)


# --- refusals -------------------------------------------------------------------------------------


def _mjcf(body: str, actuator: str = "", option: str = "") -> str:
    return f"<mujoco>{option}<worldbody>{body}</worldbody><actuator>{actuator}</actuator></mujoco>"


WHEEL = (
    '<body name="{n}_link" pos="0 {y} 0"><joint name="{n}" type="hinge" axis="0 1 0"/>'
    '<geom type="cylinder" size="0.05 0.01" zaxis="0 1 0" mass="0.2"/></body>'
)
GOOD_WHEELS = WHEEL.format(n="right_wheel", y=-0.1) + WHEEL.format(n="left_wheel", y=0.1)
MOTORS = '<motor joint="right_wheel" ctrlrange="-1 1"/><motor joint="left_wheel" ctrlrange="-1 1"/>'


def _robot(inner: str = GOOD_WHEELS, mass: str = 'mass="1"') -> str:
    box = f'<geom type="box" size="0.05 0.05 0.1" pos="0 0 0.1" {mass}/>'
    return f'<body name="base">{box}{inner}</body>'


@pytest.mark.parametrize(
    ("text", "options", "match"),
    [
        (
            _mjcf(
                _robot(WHEEL.format(n="a", y=-0.1) + WHEEL.format(n="b", y=0.1)),
                MOTORS.replace("right_wheel", "a").replace("left_wheel", "b"),
            ),
            {},
            "--wheels",
        ),
        (_mjcf(_robot(), MOTORS), {"wheels": ("right_wheel", "nope")}, "fix --wheels"),
        (_mjcf(_robot(), MOTORS), {"body": "nobody"}, "fix --body"),
        (_mjcf(_robot(), MOTORS), {"body": "right_wheel_link"}, "--body"),
        (_mjcf(_robot()), {"max_motor_speed": 10.0}, "--max-torque"),
        (_mjcf(_robot(), MOTORS), {}, "--max-motor-speed"),
        (
            _mjcf(
                _robot(GOOD_WHEELS.replace('mass="0.2"', 'mass="0.2" contype="0" conaffinity="0"')),
                MOTORS,
            ),
            {"max_motor_speed": 10.0},
            "--wheel-radius",
        ),
        (
            _mjcf(_robot(GOOD_WHEELS.replace('axis="0 1 0"', 'axis="0 1 0.2"', 1)), MOTORS),
            {"max_motor_speed": 10.0},
            "camber",
        ),
        (_mjcf(_robot(), MOTORS), {"max_motor_speed": 10.0, "posture": {"x": 1.0}}, "--posture"),
        (_mjcf(_robot(mass='mass="0"'), MOTORS), {"max_motor_speed": 10.0}, "no mass"),
        (
            _mjcf(_robot(), MOTORS, '<option gravity="0 0 0"/>'),
            {"max_motor_speed": 10.0},
            "no gravity",
        ),
        (
            _mjcf(f'<body name="stand"><geom size="0.01" mass="1"/>{_robot()}</body>', MOTORS),
            {"max_motor_speed": 10.0, "body": "base"},
            "not a child of the world",
        ),
        (
            _mjcf(
                _robot() + '<body name="ball"><freejoint/><geom size="0.1" mass="1"/></body>',
                MOTORS,
            ),
            {"max_motor_speed": 10.0},
            "not part of the robot",
        ),
        (
            _mjcf(
                _robot().replace('<body name="base">', '<body name="base"><joint type="slide"/>'),
                MOTORS,
            ),
            {"max_motor_speed": 10.0},
            "not free",
        ),
    ],
)
def test_refusals_name_the_missing_element_and_option(
    tmp_path: Path, text: str, options: dict, match: str
) -> None:
    """Every value that cannot be derived is refused with the option that supplies it."""
    path = _write(tmp_path, text)
    with pytest.raises(RobotImportError, match=match):
        import_robot(path, **options)


def test_refuses_a_missing_or_unreadable_file(tmp_path: Path) -> None:
    """A missing file and one MuJoCo cannot parse are RobotImportErrors."""
    with pytest.raises(RobotImportError, match="does not exist"):
        import_robot(tmp_path / "none.urdf")
    with pytest.raises(RobotImportError, match="cannot read"):
        import_robot(_write(tmp_path, "<mujoco><worldbody><body></mujoco>"))


def test_the_good_refusal_fixture_imports(tmp_path: Path) -> None:
    """The refusal fixture itself imports once the speed limit is given (no false refusal)."""
    imported = import_robot(_write(tmp_path, _mjcf(_robot(), MOTORS)), max_motor_speed=10.0)
    assert imported.params.wheel_radius == pytest.approx(0.05)
    assert imported.params.max_torque == 1.0


# --- the adapter ----------------------------------------------------------------------------------


def test_adapter_round_trips_and_orders() -> None:
    """state() and raw() are inverse; commands() and torques() are inverse."""
    adapter = RobotAdapter(wheel_order=(1, 0), axis_sign=(1.0, -1.0), com_pitch_offset=-0.06)
    state = adapter.state(
        body_pitch=0.1,
        body_pitch_rate=0.3,
        encoders=(2.0, 5.0),
        encoder_rates=(-1.0, 4.0),
        yaw=0.2,
        position=(1.0, 2.0),
    )
    # raw order is [left, right]: the right wheel is raw 1 (sign +1), the left raw 0 (sign -1)
    assert state[State.PHI] == pytest.approx(0.1 - 0.06)
    assert state[State.THETA_R] == pytest.approx(0.1 + 5.0)
    assert state[State.THETA_L] == pytest.approx(0.1 - 2.0)
    assert state[State.DTHETA_R] == pytest.approx(0.3 + 4.0)
    assert state[State.DTHETA_L] == pytest.approx(0.3 + 1.0)
    raw = adapter.raw(state)
    assert np.allclose(raw["encoders"], (2.0, 5.0)) and np.allclose(raw["encoder_rates"], (-1, 4))
    assert raw["body_pitch"] == pytest.approx(0.1)
    commands = adapter.commands([1.5, -0.5])
    # right (raw 1, sign +1) gets -1.5; left (raw 0, sign -1) gets -(-1)(-0.5) = -0.5
    assert np.allclose(commands, (-0.5, -1.5))
    assert np.allclose(adapter.torques(commands), (1.5, -0.5))


def _imported_plant(path: Path, **options):
    from twip.plants.mujoco.imported import ImportedMujocoPlant

    return ImportedMujocoPlant(model=path, **options)


@pytest.mark.parametrize("wheel", [0, 1])
@pytest.mark.parametrize(
    ("params", "axle", "tolerance"),
    [
        # body frame on the axle, no CoM offset: the same multibody in the same coordinates
        (KNOWN.replace(com_pitch_offset=0.0), (0.0, 0.0, 0.0), 1e-9),
        # offset body frame and CoM: MuJoCo's soft-contact regularization uses the bodies'
        # inverse weights, which depend on the coordinates, so agreement is to ~1e-5
        (KNOWN, (0.01, 0.0, -0.12), 1e-4),
    ],
)
def test_driving_one_wheel_matches_the_twip_built_model(
    tmp_path: Path, wheel: int, params: RobotParams, axle: tuple, tolerance: float
) -> None:
    """One wheel driven at a time: the imported plant moves as twip's own model.

    The file lists the left wheel first and mirrors its axis; the adapter must undo both.
    """
    from twip.plants.mujoco import MujocoPlant

    # the imported plant applies no rolling resistance (see its docstring): compare without
    params = params.replace(rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0)
    path = _write(tmp_path, robot_mjcf(params, axle=axle))
    # twip's point contact on both: contact spheres with the twip-built plant's softness
    imported = _imported_plant(path, params=params, contact="spheres")
    reference = MujocoPlant(params)
    tau = np.zeros(2)
    tau[wheel] = 0.2
    for plant in (imported, reference):
        plant.reset(np.zeros(9))
    for _ in range(10):
        a = imported.step(tau, 0.01)
        b = reference.step(tau, 0.01)
    assert np.allclose(a.state, b.state, rtol=0.0, atol=tolerance * np.max(np.abs(b.state)))
    # the body's own motion at the axle midpoint, wherever the file puts the body frame
    assert a.body_velocity is not None and b.body_velocity is not None
    assert np.allclose(a.body_velocity, b.body_velocity, rtol=0.0,
                       atol=tolerance * np.max(np.abs(b.state)))
    # the driven wheel turns backwards relative to the body; the body leans forward
    relative = a.state[[State.DTHETA_R, State.DTHETA_L]] - a.state[State.DPHI]
    assert relative[wheel] < 0 < a.state[State.DPHI]
    # the driven wheel's side goes back: right driven -> clockwise (psi < 0), left -> psi > 0
    assert np.sign(a.state[State.PSI]) == (-1.0 if wheel == 0 else 1.0)
    assert np.allclose(a.contact, (1.0, 1.0))


def test_imported_plant_rests_upright_on_the_com_line(tmp_path: Path) -> None:
    """At φ = 0 (CoM over the axle) the imported robot is in balance: nothing moves."""
    path = _write(tmp_path, robot_mjcf(KNOWN))
    plant = _imported_plant(path, params=KNOWN)
    assert any("floor" in item for item in plant.added)
    assert any("free joint" in item for item in plant.added)
    for _ in range(50):
        observation = plant.step((0.0, 0.0), 0.01)
    assert np.max(np.abs(observation.state)) < 1e-9
    assert observation.ground.normal == pytest.approx(
        [0.5 * KNOWN.total_mass * KNOWN.gravity] * 2, rel=1e-6
    )


def test_mass_mismatch_warns_once() -> None:
    """A default-parameter controller on another robot warns loudly, once."""
    small = RobotParams(body_mass=4.0, wheel_mass=0.5)
    with pytest.warns(UserWarning, match="DEFAULT ROBOT"):
        message = warn_if_default_controller(RobotParams(), small)
    assert message is not None
    assert warn_if_default_controller(small, small) is None
    assert warn_if_default_controller(RobotParams(), RobotParams(body_mass=15.2)) is None


def test_com_offset_through_the_adapter_stops_the_creep() -> None:
    """The biped (CoM 2 cm behind the axle) stands still when the adapter adds δ.

    Fed the body-frame pitch as φ instead, it balances but creeps backwards.
    """
    from twip.closed_loop import run_closed_loop
    from twip.controllers import DEFAULT_CONTROLLER
    from twip.scenarios import ReferenceSpec, get_scenario

    model = EXAMPLES / "wheeled-biped.urdf"
    imported = import_robot(model)
    p, adapter = imported.params, None
    scenario = get_scenario("station-keeping").replace(
        robot=p.to_dict(),
        pushes=(),
        initial_pitch=0.0,
        controller_settings={DEFAULT_CONTROLLER: {"sampling_period": 0.08}},
        reference=ReferenceSpec(),  # relative: no position memory to hide the creep
    )
    speeds = []
    for offset in (None, 0.0):
        plant = _imported_plant(model, params=p)
        if offset is not None:
            adapter = plant.adapter
            plant.adapter = RobotAdapter(adapter.wheel_order, adapter.axis_sign, offset)
        log = run_closed_loop(
            plant,
            scenario.build_controller(),
            scenario.build_reference(),
            4.0,
            initial_state=scenario.initial_state(),
        )
        speeds.append(float(np.mean(log["v"][log["t"] > 3.0])))
    assert abs(speeds[0]) < 1e-3
    assert speeds[1] < -0.1


def test_imported_plant_keeps_the_files_contact_by_default(tmp_path: Path) -> None:
    """Default: the file's geoms touch the floor (not each other) with MuJoCo's softness.

    ``contact="spheres"`` switches them off for a sphere per wheel with twip's contact.
    """
    from twip.plants.mujoco.imported import IMPORTED_CONTACT_NAMES, IMPORTED_FLOOR_NAME

    path = _write(tmp_path, robot_mjcf(KNOWN))
    plant = _imported_plant(path, params=KNOWN)
    m = plant.model
    floor = m.geom(IMPORTED_FLOOR_NAME).id
    assert np.allclose(m.geom_solref[floor], mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='1'/></worldbody></mujoco>").geom_solref[0])
    robot = [g for g in range(m.ngeom) if g != floor and m.geom_bodyid[g] != 0]
    tyres = [g for g in robot if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER]
    assert len(tyres) == 2 and all(m.geom_contype[g] == 1 for g in tyres)
    assert all(m.geom_conaffinity[g] == 0 for g in robot)  # no self-collision
    assert all(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) < 0
               for n in IMPORTED_CONTACT_NAMES)
    observation = plant.reset(np.zeros(9))
    assert np.allclose(observation.contact, (1.0, 1.0))
    spheres = _imported_plant(path, params=KNOWN, contact="spheres")
    s = spheres.model
    cylinders = [g for g in range(s.ngeom) if s.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER]
    assert len(cylinders) == 2 and all(s.geom_contype[g] == 0 for g in cylinders)
    assert all(mujoco.mj_name2id(s, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0
               for n in IMPORTED_CONTACT_NAMES)
    assert spheres.static_sink < plant.static_sink  # twip's stiff contact sinks less
    with pytest.raises(ParameterError, match="contact"):
        _imported_plant(path, params=KNOWN, contact="tyres")
