"""What an import gives: the conventions of the model file and the imported robot.

[`RobotConventions`][twip.robot_import.RobotConventions] are the boundary constants
(wheel order, axis signs, CoM offset, frames) the adapter and the imported plant use;
[`ImportedRobot`][twip.robot_import.ImportedRobot] is the result of
[`import_robot`][twip.robot_import.import_robot]: the parameters, the conventions, the
source of every value and what the parameters cannot hold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twip.exceptions import ConfigError
from twip.params import ROBOT_TABLE, RobotParams
from twip.tuning import sampling_period

#: TOML table of an imported robot file that holds the conventions (beside ``[robot]``).
CONVENTIONS_TABLE: str = "robot_model"
#: How the imported MuJoCo plant makes contact with the floor: the model file's own
#: collision geometry (``"model"``, the default) or a sphere of radius R per wheel at
#: its contact point (``"spheres"``, the paper's point contact).
CONTACT_MODES: tuple[str, ...] = ("model", "spheres")


@dataclass(frozen=True)
class RobotConventions:
    """How the model's raw readings map to twip's conventions (the adapter's constants).

    Attributes:
        model: Path of the model file.
        body: Name of the body (pendulum) in the model.
        wheel_joints: Names of the wheel hinge joints, ``[right, left]`` (twip's order).
        wheel_order: Index in the raw (model-file, driver) order of ``[right, left]``:
            ``(0, 1)`` when the file lists the right wheel first, ``(1, 0)`` when left.
        axis_sign: Per wheel ``[right, left]``: +1 when a positive joint angle rolls the
            wheel forward (its hinge axis points left, along the axle), −1 otherwise.
        com_pitch_offset: δ in [rad], see
            [`twip.params.RobotParams.com_pitch_offset`][twip.params.RobotParams].
        posture: Locked joints and the angle [rad] or position [m] they are locked at.
        axle_in_body: Axle midpoint in the body frame in [m] (3,).
        upright_in_body: The upright body frame's axes (forward, left, up) as the
            columns of a (3, 3) rotation, in body-frame coordinates.
        suggested_sampling_period: Prediction step Δt in [s] for the MPC, scaled from the
            paper's 0.1 s by the pendulum time constant √(L/g) (0.1 s at most, in steps
            of 0.01 s): a small robot falls faster than a 0.1 s model step resolves;
            finer on motors slower than 1.5/√(L/g)
            ([`twip.tuning.sampling_period`][twip.tuning.sampling_period]).
        contact: How the imported MuJoCo plant touches the floor, one of
            [`CONTACT_MODES`][twip.robot_import.CONTACT_MODES]: ``"model"`` (the file's own
            collision geometry) or ``"spheres"`` (a sphere of radius R per wheel).
    """

    model: str
    body: str
    wheel_joints: tuple[str, str]
    wheel_order: tuple[int, int]
    axis_sign: tuple[float, float]
    com_pitch_offset: float
    posture: Mapping[str, float] = field(default_factory=dict)
    axle_in_body: tuple[float, float, float] = (0.0, 0.0, 0.0)
    upright_in_body: tuple[tuple[float, ...], ...] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    suggested_sampling_period: float = 0.1
    contact: str = "model"

    def __post_init__(self) -> None:
        if self.contact not in CONTACT_MODES:
            raise ConfigError(f"[{CONVENTIONS_TABLE}] contact = {self.contact!r}: expected one "
                              f"of {', '.join(repr(m) for m in CONTACT_MODES)}")

    def to_dict(self) -> dict[str, Any]:
        """Return the conventions as a TOML-ready dict."""
        return {
            "model": self.model,
            "body": self.body,
            "wheel_joints": list(self.wheel_joints),
            "wheel_order": list(self.wheel_order),
            "axis_sign": list(self.axis_sign),
            "com_pitch_offset": self.com_pitch_offset,
            "posture": dict(self.posture),
            "axle_in_body": list(self.axle_in_body),
            "upright_in_body": [list(r) for r in self.upright_in_body],
            "suggested_sampling_period": self.suggested_sampling_period,
            "contact": self.contact,
        }

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> RobotConventions:
        """Build the conventions from `to_dict`'s output."""
        return cls(
            model=str(mapping["model"]),
            body=str(mapping["body"]),
            wheel_joints=tuple(mapping["wheel_joints"]),  # type: ignore[arg-type]
            wheel_order=tuple(int(i) for i in mapping["wheel_order"]),  # type: ignore[arg-type]
            axis_sign=tuple(float(s) for s in mapping["axis_sign"]),  # type: ignore[arg-type]
            com_pitch_offset=float(mapping["com_pitch_offset"]),
            posture={str(k): float(v) for k, v in dict(mapping.get("posture", {})).items()},
            axle_in_body=tuple(float(v) for v in mapping["axle_in_body"]),  # type: ignore[arg-type]
            upright_in_body=tuple(
                tuple(float(v) for v in row) for row in mapping["upright_in_body"]
            ),  # type: ignore[arg-type]
            suggested_sampling_period=float(mapping.get("suggested_sampling_period", 0.1)),
            contact=str(mapping.get("contact", "model")),
        )


def suggested_sampling_period(params: RobotParams) -> float:
    """Return the MPC step Δt in [s]: the paper's 0.1 s scaled by √(L/g), finer on slow motors.

    The tuning's rule, [`twip.tuning.sampling_period`][twip.tuning.sampling_period].
    """
    return sampling_period(params)


@dataclass(frozen=True)
class AxleAlignment:
    """How far the two wheel hinge axes are from one common axle, and what was done.

    Measured at the locked posture, before any correction. The axes' directions are
    taken with the sign that makes them point the same way.

    Attributes:
        angle: Angle between the two hinge axes in [rad].
        offset: Distance in [m] between the two axis lines normal to the mean axis
            direction (0 for coaxial wheels): how far the left wheel's centre is off the
            right wheel's axis line.
        forward: Component of that offset along the body frame's forward axis in [m]
            (+: the left hinge is ahead of the right one).
        up: Component along the body frame's up axis in [m] (+: the left hinge is higher).
        corrected: Whether the wheels were turned and moved onto the common axle (the
            axes were not coaxial but within the tolerances
            [`AXLE_ANGLE_TOLERANCE`][twip.robot_import.AXLE_ANGLE_TOLERANCE] and
            [`AXLE_OFFSET_TOLERANCE`][twip.robot_import.AXLE_OFFSET_TOLERANCE]).
    """

    angle: float = 0.0
    offset: float = 0.0
    forward: float = 0.0
    up: float = 0.0
    corrected: bool = False

    def describe(self) -> str:
        """Return the measurement and what was done, in words (sizes under 1e-9 as 0)."""
        def shown(value: float) -> float:
            return 0.0 if abs(value) < 1e-9 else value

        angle, offset = shown(self.angle), shown(self.offset)
        size = (f"{angle:.3g} rad ({math.degrees(angle):.3g} deg) between the wheel axes; the "
                f"left axis {offset * 1000:.3g} mm off the right one "
                f"({shown(self.forward) * 1000:+.3g} mm forward, "
                f"{shown(self.up) * 1000:+.3g} mm up)")
        if self.corrected:
            return (f"axle aligned: {size}; both wheels turned and moved onto the common "
                    "axle (the plant simulates the aligned axle)")
        return f"axle coaxial: {size}"


@dataclass
class ImportedRobot:
    """The result of `import_robot`.

    Attributes:
        params: The derived robot parameters (a complete ``[robot]`` table).
        conventions: The boundary conventions (wheel order, axis signs, CoM offset...).
        sources: For each ``RobotParams`` field, where its value came from.
        dropped: What the parameters cannot hold, with its size, in words.
        locked: Names of the locked joints.
        axle: The skew of the wheel axes and whether it was corrected.
        wheel_centre_distance: Distance between the wheels' centres (their CoM on the
            hinge axis) in [m]; ``params.wheel_distance`` is the contact track.
    """

    params: RobotParams
    conventions: RobotConventions
    sources: dict[str, str]
    dropped: list[str]
    locked: list[str]
    axle: AxleAlignment = field(default_factory=AxleAlignment)
    wheel_centre_distance: float = math.nan

    def report(self) -> str:
        """Return every value with its source, then what was dropped, as text."""
        c = self.conventions
        lines = [
            f"robot model {c.model}: body {c.body!r}, wheels [right, left] = {list(c.wheel_joints)}"
        ]
        lines.append(
            f"  wheel_order (raw index of right, left) = {list(c.wheel_order)}; "
            f"axis_sign [right, left] = {list(c.axis_sign)}"
        )
        lines.append(
            "  locked joints: "
            + (", ".join(f"{n} = {c.posture.get(n, 0.0):g}" for n in self.locked) or "none")
        )
        width = max(len(k) for k in self.sources)
        for name, value in self.params.to_dict().items():
            lines.append(f"  {name:<{width}} = {value:<12.6g}  <- {self.sources[name]}")
        lines.append(
            f"  track: {self.params.wheel_distance:.6g} m between the contact patches "
            f"(wheel_distance); {self.wheel_centre_distance:.6g} m between the wheel CoMs"
        )
        lines.append(f"  {self.axle.describe()}")
        for item in self.dropped:
            lines.append(f"  dropped: {item}")
        lines.append(
            f"  suggested MPC sampling_period = {c.suggested_sampling_period:g} s "
            "(the paper's 0.1 s scaled by sqrt(L/g); used by twip run --robot)"
        )
        return "\n".join(lines)

    def to_toml(self, path: str | Path) -> Path:
        """Write ``[robot]`` (complete) and ``[robot_model]`` (the conventions) to ``path``.

        Raises:
            ConfigError: If ``path`` cannot be written (see
                [`check_output_path`][twip.robot_import.check_output_path]).
        """
        from twip.config_io import write_toml

        path = check_output_path(path)
        write_toml(
            path,
            {ROBOT_TABLE: self.params.to_dict(), CONVENTIONS_TABLE: self.conventions.to_dict()},
        )
        return path


def read_conventions(path: str | Path) -> RobotConventions | None:
    """Return the ``[robot_model]`` table of an imported robot file, or None."""
    from twip.config_io import read_toml

    table = read_toml(path).get(CONVENTIONS_TABLE)
    return None if table is None else RobotConventions.from_dict(table)




def check_output_path(path: str | Path) -> Path:
    """Return ``path`` if a robot TOML can be written there, else raise ``ConfigError``.

    Call it before importing (``twip import-robot --out``) so that a bad path is refused
    before any work: the parent must be an existing directory, ``path`` itself not a
    directory, and its name end in ``.toml``.

    Raises:
        ConfigError: Naming the path, the part that is in the way and what is expected.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"--out {str(path)!r} is a directory: expected a file name such as "
                          f"{str(path / 'robot.toml')!r}")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(
                    f"--out {str(path)!r}: {str(parent)!r} is a file, not a directory: "
                    "expected the robot TOML's path in an existing directory")
            if parent != path.parent:
                raise ConfigError(
                    f"--out {str(path)!r}: directory {str(path.parent)!r} does not exist: "
                    "create it first or write the TOML into an existing directory")
            break
    if path.suffix != ".toml":
        raise ConfigError(f"--out {str(path)!r}: expected a .toml file name (the robot table)")
    return path
