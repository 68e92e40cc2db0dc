"""Tests of :class:`twip.RobotParams`: validation, errors and TOML files."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from twip import ConfigError, ParameterError, RobotParams, TwipError

FIELDS = [field.name for field in dataclasses.fields(RobotParams)]
#: Fields that accept zero (gravity off, frictionless motors).
NONNEGATIVE = {
    "motor_viscous_friction", "rolling_resistance_viscous", "rolling_resistance_coefficient",
}
#: Fields of either sign (the CoM pitch offset, an angle in (-pi/2, pi/2)).
SIGNED = {"com_pitch_offset"}
# gravity has a floor of its own (MIN_GRAVITY), tested in test_bad_input.py
POSITIVE = [name for name in FIELDS if name not in NONNEGATIVE | SIGNED | {"gravity"}]

positive_finite = st.floats(min_value=0.0, exclude_min=True, allow_nan=False, allow_infinity=False)


def test_defaults_are_table_one() -> None:
    """The defaults are the paper's Table I values and construct fine."""
    p = RobotParams()
    assert (p.body_mass, p.wheel_mass) == (15.0, 2.5)
    assert (p.body_inertia_xx, p.body_inertia_yy, p.body_inertia_zz) == (1.56, 1.26, 0.33)
    assert (p.wheel_inertia, p.wheel_distance, p.axle_to_com, p.wheel_radius) == (
        0.013,
        0.5,
        0.5,
        0.1,
    )
    assert p.total_mass == 20.0


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("value", [0.0, -1.0, -1e-300])
def test_non_positive_value_is_rejected(name: str, value: float) -> None:
    """A zero or negative value of a positive field raises ParameterError naming it."""
    with pytest.raises(ParameterError, match=rf"^{name} = .* is invalid: expected a number > 0"):
        RobotParams(**{name: value})


@pytest.mark.parametrize("name", sorted(NONNEGATIVE))
def test_negative_friction_is_rejected_but_zero_is_fine(name: str) -> None:
    """Motor friction and rolling resistance may be zero but not negative."""
    assert getattr(RobotParams(**{name: 0.0}), name) == 0.0
    with pytest.raises(ParameterError, match=rf"^{name} = -0.5 is invalid: expected a number >= 0"):
        RobotParams(**{name: -0.5})


def test_com_pitch_offset_takes_either_sign_within_a_quarter_turn() -> None:
    """The CoM pitch offset may be negative or zero, but not a quarter turn or more."""
    assert RobotParams(com_pitch_offset=-0.06).com_pitch_offset == -0.06
    assert RobotParams().com_pitch_offset == 0.0
    for value in (math.pi / 2, -2.0):
        with pytest.raises(ParameterError, match="com_pitch_offset"):
            RobotParams(com_pitch_offset=value)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_value_is_rejected(name: str, value: float) -> None:
    """NaN and ±inf raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=rf"^{name} = .* is invalid: expected a finite number"):
        RobotParams(**{name: value})


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", ["1.0", None, True, [1.0], 1 + 2j])
def test_non_number_is_rejected(name: str, value: object) -> None:
    """Strings, None, booleans, lists and complex numbers raise ParameterError."""
    with pytest.raises(ParameterError, match=rf"^{name} = .* is invalid: expected a real number"):
        RobotParams(**{name: value})


@pytest.mark.parametrize(
    ("name", "value"),
    [("body_inertia_xx", 1.6), ("body_inertia_yy", 1.9), ("body_inertia_zz", 2.9)],
)
def test_inertia_triangle_inequality(name: str, value: float) -> None:
    """A principal moment larger than the sum of the other two raises ParameterError."""
    with pytest.raises(
        ParameterError, match=rf"^{name} = .*at most the sum of the other two.*no rigid body"
    ) as info:
        RobotParams(**{name: value})
    assert info.value.field == name


def test_flat_body_on_the_triangle_boundary_is_fine() -> None:
    """A planar body, I_xx = I_yy + I_zz, is allowed."""
    assert RobotParams(body_inertia_xx=1.26 + 0.33).body_inertia_xx == pytest.approx(1.59)


def test_wheel_inertia_at_most_twice_the_diametral_inertia() -> None:
    """wheel_inertia > 2·wheel_diametral_inertia raises; the thin-disk equality is fine."""
    with pytest.raises(
        ParameterError, match=r"^wheel_inertia = 0.014 is invalid: expected at most 2 × "
    ) as info:
        RobotParams(wheel_inertia=0.014, wheel_diametral_inertia=0.0065)
    assert info.value.field == "wheel_inertia"
    RobotParams(wheel_inertia=0.013, wheel_diametral_inertia=0.0065)


def test_parameter_error_is_twip_error_and_value_error() -> None:
    """ParameterError derives from TwipError and ValueError and carries its data."""
    assert issubclass(ParameterError, TwipError)
    assert issubclass(ParameterError, ValueError)
    with pytest.raises(ValueError, match="wheel_radius") as info:
        RobotParams(wheel_radius=-0.1)
    error = info.value
    assert isinstance(error, TwipError)
    assert (error.field, error.value, error.expected) == ("wheel_radius", -0.1, "a number > 0")


def test_params_are_frozen_and_replace_validates() -> None:
    """RobotParams is immutable; replace() returns a validated copy."""
    p = RobotParams()
    with pytest.raises(dataclasses.FrozenInstanceError, match="body_mass"):
        p.body_mass = 1.0  # type: ignore[misc]
    q = p.replace(body_mass=12.0)
    assert q.body_mass == 12.0 and p.body_mass == 15.0
    with pytest.raises(ParameterError, match=r"^body_mass = -12.0"):
        p.replace(body_mass=-12.0)


def test_integers_are_stored_as_floats() -> None:
    """Integer values are accepted and converted to float."""
    p = RobotParams(body_mass=15, gravity=10)
    assert type(p.body_mass) is float and type(p.gravity) is float


@given(body_mass=positive_finite, wheel_mass=positive_finite)
def test_any_positive_finite_masses_construct(body_mass: float, wheel_mass: float) -> None:
    """Any positive finite body and wheel masses give valid parameters."""
    p = RobotParams(body_mass=body_mass, wheel_mass=wheel_mass)
    assert (p.body_mass, p.wheel_mass) == (body_mass, wheel_mass)
    assert p.total_mass == body_mass + 2.0 * wheel_mass


@given(mass=st.floats(max_value=0.0) | st.just(math.nan) | st.just(math.inf))
def test_any_invalid_mass_is_rejected(mass: float) -> None:
    """Any non-positive or non-finite body mass raises ParameterError."""
    with pytest.raises(ParameterError, match=r"^body_mass = "):
        RobotParams(body_mass=mass)


# --- dict and TOML --------------------------------------------------------------------------

CUSTOM = RobotParams(body_mass=12.345678901234567, wheel_radius=0.0825, gravity=9.80665)


def test_dict_round_trip() -> None:
    """from_dict(to_dict()) gives back equal parameters; to_dict holds plain floats."""
    mapping = CUSTOM.to_dict()
    assert set(mapping) == set(FIELDS)
    assert all(type(value) is float for value in mapping.values())
    assert RobotParams.from_dict(mapping) == CUSTOM


def test_toml_round_trip(tmp_path) -> None:
    """to_toml then from_toml gives back equal parameters, under a [robot] table."""
    path = tmp_path / "robot.toml"
    CUSTOM.to_toml(path)
    with path.open("rb") as handle:
        document = tomllib.load(handle)
    assert set(document) == {"robot"}
    assert RobotParams.from_toml(path) == CUSTOM


def test_toml_robot_table_beside_other_tables(tmp_path) -> None:
    """Only the [robot] table is read when the file holds other tables too."""
    path = tmp_path / "config.toml"
    path.write_text("[controller]\nhorizon = 10\n\n[robot]\nbody_mass = 10\nwheel_radius = 0.12\n")
    p = RobotParams.from_toml(path)
    assert p == RobotParams(body_mass=10.0, wheel_radius=0.12)


def test_toml_flat_file(tmp_path) -> None:
    """A file without a [robot] table is read as a flat list; missing keys take defaults."""
    path = tmp_path / "flat.toml"
    path.write_text("body_mass = 12.0\nwheel_radius = 0.12\n")
    assert RobotParams.from_toml(path) == RobotParams(body_mass=12.0, wheel_radius=0.12)


@pytest.mark.parametrize(
    "text", ["[robot]\nbody_mas = 12.0\n", "body_mas = 12.0\nwheel_radius = 0.1\n"]
)
def test_toml_unknown_key_raises_config_error(tmp_path, text: str) -> None:
    """An unknown key raises ConfigError naming it and listing the valid keys."""
    path = tmp_path / "typo.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) body_mas; valid keys are: body_mass"):
        RobotParams.from_toml(path)


def test_toml_invalid_value_raises_parameter_error(tmp_path) -> None:
    """An invalid value in a file raises ParameterError naming the field."""
    path = tmp_path / "bad.toml"
    path.write_text("[robot]\naxle_to_com = -0.5\n")
    with pytest.raises(ParameterError, match=r"^axle_to_com = -0.5 is invalid"):
        RobotParams.from_toml(path)
    path.write_text('[robot]\naxle_to_com = "half a metre"\n')
    with pytest.raises(ParameterError, match=r"^axle_to_com = 'half a metre' .* a real number"):
        RobotParams.from_toml(path)


def test_toml_missing_or_malformed_file_raises_config_error(tmp_path) -> None:
    """A missing file or invalid TOML raises ConfigError saying so."""
    with pytest.raises(ConfigError, match="does not exist"):
        RobotParams.from_toml(tmp_path / "missing.toml")
    path = tmp_path / "broken.toml"
    path.write_text("[robot\nbody_mass = \n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        RobotParams.from_toml(path)


def test_config_error_is_twip_error_and_value_error() -> None:
    """ConfigError derives from TwipError and ValueError."""
    assert issubclass(ConfigError, TwipError)
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ValueError, match="unknown key"):
        RobotParams.from_dict({"mass": 1.0})


def test_parameter_error_survives_pickling():
    """A ParameterError raised on a Dask worker reaches the client intact (pickled)."""
    import pickle

    from twip.exceptions import ParameterError

    error = pickle.loads(pickle.dumps(ParameterError("wheel_radius", -1.0, "a radius > 0 m")))
    assert isinstance(error, ParameterError)
    assert (error.field, error.value, error.expected) == ("wheel_radius", -1.0, "a radius > 0 m")
    assert str(error) == "wheel_radius = -1.0 is invalid: expected a radius > 0 m"
