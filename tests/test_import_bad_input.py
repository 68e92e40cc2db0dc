"""Bad input to the robot importer is refused naming the field, link or value (issue 23).

And a skewed axle is aligned within the tolerances, refused beyond them (issue 20).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twip.exceptions import ConfigError, RobotImportError

mujoco = pytest.importorskip("mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

from twip.cli import main  # noqa: E402
from twip.robot_import import (  # noqa: E402
    AXLE_ANGLE_TOLERANCE,
    AXLE_OFFSET_TOLERANCE,
    check_output_path,
    import_robot,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"
BIPED = EXAMPLES / "wheeled-biped.urdf"
LEFT_WHEEL_INERTIAL = '<link name="left_wheel_link">\n    <inertial><mass value="0.3"/>'


def _urdf(tmp_path: Path, old: str, new: str) -> Path:
    text = BIPED.read_text()
    assert old in text
    path = tmp_path / "bad.urdf"
    path.write_text(text.replace(old, new, 1))
    return path


def run_cli(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def test_out_under_a_file_is_refused(tmp_path: Path, capsys) -> None:
    """--out afile.txt/robot.toml: a ConfigError naming the file in the way (no traceback)."""
    blocker = tmp_path / "afile.txt"
    blocker.write_text("x")
    with pytest.raises(ConfigError, match=r"afile\.txt.*is a file, not a directory"):
        check_output_path(blocker / "robot.toml")
    with pytest.raises(ConfigError, match="does not exist"):
        check_output_path(tmp_path / "missing" / "robot.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        check_output_path(tmp_path)
    code, err = run_cli(capsys, "import-robot", BIPED, "--out", blocker / "robot.toml")
    assert code == 2
    assert "is a file, not a directory" in err and "Traceback" not in err


def test_non_finite_posture_names_the_joint(tmp_path: Path, capsys) -> None:
    """--posture left_knee=nan names the joint and the value, not the wheel's geometry."""
    with pytest.raises(RobotImportError, match=r"left_knee=nan.*finite angle"):
        import_robot(BIPED, posture={"left_knee": math.nan})
    code, err = run_cli(capsys, "import-robot", BIPED, "--posture", "left_knee=nan",
                        "--out", tmp_path / "robot.toml")
    assert code == 2 and "left_knee" in err and "collision" not in err


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        (LEFT_WHEEL_INERTIAL, LEFT_WHEEL_INERTIAL.replace('"0.3"', '"0"'),
         r"link 'left_wheel_link'.*mass > 0 kg"),
        (LEFT_WHEEL_INERTIAL, LEFT_WHEEL_INERTIAL.replace('"0.3"', '"-0.3"'),
         r"link 'left_wheel_link' has mass = -0\.3.*>= 0 kg"),
        ('ixx="0.00055" iyy="0.00096"', 'ixx="-0.00055" iyy="0.00096"',
         r"link 'left_wheel_link'.*negative principal moment"),
        ('<cylinder radius="0.08" length="0.03"/>', '<cylinder radius="0" length="0.03"/>',
         r"link 'left_wheel_link': collision cylinder radius = 0 m: expected .* > 0 m"),
        ('<cylinder radius="0.08" length="0.03"/>', '<cylinder radius="0.08" length="0"/>',
         r"link 'left_wheel_link': collision cylinder half-length .* = 0 m"),
    ],
)
def test_bad_link_values_name_the_link_and_field(tmp_path: Path, old: str, new: str,
                                                 match: str) -> None:
    """Zero or negative masses and inertias, zero sizes: the link, the field, the expectation."""
    with pytest.raises(RobotImportError, match=match):
        import_robot(_urdf(tmp_path, old, new))


def test_a_toml_given_to_the_importer_says_so(tmp_path: Path, capsys) -> None:
    """A robot TOML given as the model: 'looks like a TOML file', with what to do instead."""
    toml = EXAMPLES / "wheeled-biped.toml"
    with pytest.raises(RobotImportError, match=r"not a URDF or MJCF.*TOML.*twip run --robot"):
        import_robot(toml)
    code, err = run_cli(capsys, "import-robot", toml, "--out", tmp_path / "robot.toml")
    assert code == 2 and "TOML" in err


@pytest.mark.parametrize(("option", "value"), [("wheel_radius", math.nan),
                                               ("max_torque", -1.0),
                                               ("max_motor_speed", math.inf),
                                               ("friction_coefficient", 0.0)])
def test_given_values_must_be_finite_and_positive(option: str, value: float) -> None:
    """An option given as nan, inf or <= 0 names itself and its flag before any work."""
    with pytest.raises(RobotImportError, match=rf"{option} \(--"):
        import_robot(EXAMPLES / "no-such-file.urdf", **{option: value})


# --- the axle ----------------------------------------------------------------------------


def _skewed(tmp_path: Path, forward: float = 0.0, up: float = 0.0, turn: float = 0.0) -> Path:
    """The biped with its right wheel moved (forward, up) in [m] and turned by ``turn``.

    ``turn`` in [rad] rotates the right wheel (its link, tyre and hinge axis) about the
    vertical (toe-in).
    """
    old = ('<joint name="right_wheel_joint" type="continuous">\n'
           '    <parent link="right_shin"/><child link="right_wheel_link"/>'
           '<origin xyz="0 0 -0.16"/>\n    <axis xyz="0 1 0"/>')
    text = BIPED.read_text()
    assert old in text, "the biped's right wheel joint changed: update this test"
    new = old.replace('xyz="0 0 -0.16"', f'xyz="{forward!r} 0 {-0.16 + up!r}" rpy="0 0 {turn!r}"')
    path = tmp_path / "skewed.urdf"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(("skew", "angle", "offset"), [
    ({"forward": 0.002}, 0.0, 0.002),
    ({"turn": math.radians(1.0)}, math.radians(1.0), None),
])
def test_a_slightly_skewed_axle_is_aligned_and_reported(tmp_path: Path, skew: dict,
                                                        angle: float, offset: float | None
                                                        ) -> None:
    """2 mm ahead or 1° turned: aligned, the sizes reported, the parameters as if coaxial."""
    straight = import_robot(BIPED)
    imported = import_robot(_skewed(tmp_path, **skew))
    axle = imported.axle
    assert axle.corrected
    assert axle.angle == pytest.approx(angle, rel=1e-6, abs=1e-12)
    if offset is not None:
        assert axle.offset == pytest.approx(offset, rel=1e-6)
        assert axle.forward == pytest.approx(-offset, rel=1e-6)  # the right one is ahead
    assert "axle aligned" in imported.report()
    got, want = imported.params.to_dict(), straight.params.to_dict()
    # the wheels slide onto the mean axis, half the turn each: the track is their
    # distance along it
    want["wheel_distance"] *= math.cos(0.5 * angle)
    for name in ("wheel_radius", "wheel_distance", "wheel_inertia", "body_mass"):
        assert got[name] == pytest.approx(want[name], rel=1e-9), name
    # the aligned plant stands on both wheels from its first step
    from twip.plants.mujoco.imported import ImportedMujocoPlant

    plant = ImportedMujocoPlant(model=imported.conventions.model)
    assert any("axle aligned" in item for item in plant.added)
    observation = plant.reset(np.zeros(9))
    for _ in range(30):
        observation = plant.step((0.0, 0.0), 0.01)
    assert np.allclose(observation.contact, (1.0, 1.0))


@pytest.mark.parametrize(
    ("skew", "match"),
    [({"forward": 1.6 * AXLE_OFFSET_TOLERANCE}, r"8 mm off the right one"),
     ({"turn": 1.5 * AXLE_ANGLE_TOLERANCE}, r"0\.05236 rad \(3 deg\) between them")],
)
def test_a_skewed_axle_beyond_the_tolerance_is_refused(tmp_path: Path, skew: dict,
                                                       match: str) -> None:
    """Beyond 5 mm or 2°: a RobotImportError giving the sizes and the tolerance."""
    with pytest.raises(RobotImportError, match=match):
        import_robot(_skewed(tmp_path, **skew))


def test_track_is_taken_from_the_contact_patches(tmp_path: Path) -> None:
    """Tyres 1 cm outboard of the wheel CoMs: wheel_distance is the tyres' track, both reported.

    The contact spheres of ``contact="spheres"`` sit at the tyres too.
    """
    text = BIPED.read_text().replace(
        '<collision><origin rpy="1.5707963267948966 0 0"/>\n'
        '      <geometry><cylinder radius="0.08"',
        '<collision><origin xyz="0 {y} 0" rpy="1.5707963267948966 0 0"/>\n'
        '      <geometry><cylinder radius="0.08"')
    assert text.count("{y}") == 2
    text = text.replace("{y}", "0.01", 1).replace("{y}", "-0.01", 1)  # left, then right
    path = tmp_path / "tyres.urdf"
    path.write_text(text)
    imported = import_robot(path)
    assert imported.wheel_centre_distance == pytest.approx(0.26)
    assert imported.params.wheel_distance == pytest.approx(0.28)
    assert "0.28 m between the contact patches" in imported.report()
    from twip.plants.mujoco.imported import IMPORTED_CONTACT_NAMES, ImportedMujocoPlant

    plant = ImportedMujocoPlant(model=path, contact="spheres")
    plant.reset(np.zeros(9))
    spheres = [plant.data.geom(name).xpos for name in IMPORTED_CONTACT_NAMES]
    assert np.linalg.norm(spheres[1] - spheres[0]) == pytest.approx(0.28)
