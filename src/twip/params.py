"""Physical parameters of a two-wheeled inverted pendulum robot.

The defaults are Table I and Section IV of Shen & Hong, with additions the paper does
not give: the wheels' diametral inertia, the motors' viscous friction and the wheels'
rolling resistance (the paper's F(q̇) of eq. (2) is "viscous friction" without values).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

from twip.config_io import ConfigRecord, read_toml, write_toml
from twip.exceptions import ParameterError

#: TOML table that holds the robot parameters in a configuration file.
ROBOT_TABLE: str = "robot"
#: Smallest gravitational acceleration accepted, in [m/s²] (a thousandth of Earth's).
#: Without gravity there is no pendulum to balance, and toward zero its unstable pole
#: √(g/L) slows until the LQR's discrete Riccati equation at the control rate is
#: ill-posed (it fails at 1e-6 m/s² on the paper's robot); g = 0 "falls" by round-off.
MIN_GRAVITY: float = 0.01


@dataclass(frozen=True)
class RobotParams(ConfigRecord):
    """Parameters of the robot, in SI units, validated when constructed.

    Attributes:
        body_mass: Body (pendulum) mass m_b in [kg].
        wheel_mass: Mass m_w of each wheel in [kg].
        body_inertia_xx: Body principal moment of inertia about its CoM, roll axis
            (forward when upright), in [kg·m²].
        body_inertia_yy: Body principal moment about the pitch axis (parallel to the
            axle) in [kg·m²].
        body_inertia_zz: Body principal moment about the body's long axis in [kg·m²].
        wheel_inertia: Wheel moment of inertia I_w about the axle in [kg·m²].
        wheel_diametral_inertia: Wheel moment of inertia about a diameter in [kg·m²].
            Not in the paper; the default is the thin-disk value I_w/2. (m_w R²/4 =
            0.00625 would break the rigid-body inequality I_w ≤ 2·I_diametral.)
        wheel_distance: Distance W between the two wheels' contact points in [m].
        axle_to_com: Distance L from the axle to the body CoM in [m].
        wheel_radius: Wheel radius R in [m].
        gravity: Gravitational acceleration g in [m/s²], at least
            [`MIN_GRAVITY`][twip.params.MIN_GRAVITY] (0.01).
        motor_viscous_friction: Viscous friction b of each motor in [N·m·s/rad],
            acting on the motor's relative speed θ̇_j − φ̇: −b(θ̇_j − φ̇) on the wheel and
            +b(θ̇_j − φ̇) on the body. It is internal (body against wheel): in steady
            motion the motor cancels it exactly and the body stays upright; it costs
            the motors torque b·v/R per wheel, and the controller's model does not
            know it (a feedforward can cancel it exactly, see
            [`twip.friction_compensation`][twip.friction_compensation]).
        rolling_resistance_viscous: Viscous part c_v of each wheel's rolling
            resistance in [N·s/m]: a force c_v·v_j opposing the wheel's rolling speed
            v_j = R·θ̇_j, acting as the couple −R·F_j about the axle from the ground.
            Reacted by the ground, so in steady motion the body leans into the motion
            by asin(R·(F_r + F_l)/(m_b·g·L)) (the paper's Fig. 4): 0.93° at 1.35 m/s
            with the defaults.
        rolling_resistance_coefficient: Coulomb-like rolling-resistance coefficient
            C_rr (dimensionless): each wheel adds C_rr·(m·g·cos α/2)·tanh(v_j/v_ε),
            m the total mass, α the ground's incline (0 if flat).
        rolling_resistance_speed: Transition speed v_ε of the smooth Coulomb part in
            [m/s] (> 0; the part reaches 76 % of its value at v_ε).
        friction_coefficient: Static friction coefficient μ_s between wheel and ground.
        max_torque: Motor torque limit τ_max in [N·m] (τ_min = −τ_max).
        max_motor_speed: Motor speed limit ω_max in [rad/s] (ω_min = −ω_max).
        com_pitch_offset: Angle δ in [rad] of the axle-to-CoM line from the body frame's
            long axis, about the axle, positive when the CoM lies forward of that axis
            (a CoM 2 cm behind the axle of a body frame standing upright gives δ < 0).
            twip's pitch φ is the lean of the axle-to-CoM line, so φ = φ_body + δ for a
            robot whose sensors report the body frame's pitch φ_body. The models and the
            controllers work in the CoM-line frame and never read δ; only the adapter at
            the robot boundary ([`twip.adapter.RobotAdapter`][twip.adapter.RobotAdapter]) uses it.
            In
            (−π/2, π/2); 0 (the paper's robot) by default.
    """

    body_mass: float = 15.0
    wheel_mass: float = 2.5
    body_inertia_xx: float = 1.56
    body_inertia_yy: float = 1.26
    body_inertia_zz: float = 0.33
    wheel_inertia: float = 0.013
    wheel_diametral_inertia: float = 0.0065
    wheel_distance: float = 0.5
    axle_to_com: float = 0.5
    wheel_radius: float = 0.1
    gravity: float = 9.81
    motor_viscous_friction: float = 0.05
    rolling_resistance_viscous: float = 3.0
    rolling_resistance_coefficient: float = 0.02
    rolling_resistance_speed: float = 0.05
    friction_coefficient: float = 0.8
    max_torque: float = 12.0
    max_motor_speed: float = 35.0
    com_pitch_offset: float = 0.0

    TABLE = ROBOT_TABLE

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ParameterError(field.name, value, "a real number")
            if not math.isfinite(value):
                raise ParameterError(field.name, value, "a finite number")
            object.__setattr__(self, field.name, float(value))
        if self.gravity < MIN_GRAVITY:
            raise ParameterError(
                "gravity", self.gravity,
                f"a gravitational acceleration >= {MIN_GRAVITY:g} m/s² (Earth: 9.81; "
                "without gravity there is no pendulum to balance)",
            )
        nonnegative = {"motor_viscous_friction", "rolling_resistance_viscous",
                       "rolling_resistance_coefficient"}
        signed = {"com_pitch_offset"}
        if abs(self.com_pitch_offset) >= 0.5 * math.pi:
            raise ParameterError(
                "com_pitch_offset", self.com_pitch_offset, "an angle in (-pi/2, pi/2) rad"
            )
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name in signed:
                continue
            if field.name in nonnegative:
                if value < 0.0:
                    raise ParameterError(field.name, value, "a number >= 0")
            elif value <= 0.0:
                raise ParameterError(field.name, value, "a number > 0")
        ixx, iyy, izz = self.body_inertia_xx, self.body_inertia_yy, self.body_inertia_zz
        for name, big, a, b in (
            ("body_inertia_xx", ixx, iyy, izz),
            ("body_inertia_yy", iyy, izz, ixx),
            ("body_inertia_zz", izz, ixx, iyy),
        ):
            if big > a + b:
                raise ParameterError(
                    name,
                    big,
                    f"at most the sum of the other two principal moments ({a + b:g} kg·m²); "
                    "no rigid body has these inertias",
                )
        if self.wheel_inertia > 2.0 * self.wheel_diametral_inertia:
            raise ParameterError(
                "wheel_inertia",
                self.wheel_inertia,
                f"at most 2 × wheel_diametral_inertia = {2.0 * self.wheel_diametral_inertia:g}"
                " kg·m² (a rigid axisymmetric wheel has I_axle <= 2·I_diametral)",
            )

    # --- derived quantities -------------------------------------------------------
    @property
    def total_mass(self) -> float:
        """Mass of the whole robot, body and two wheels, in [kg]."""
        return self.body_mass + 2.0 * self.wheel_mass

    def to_toml(self, path: str | Path) -> None:
        """Write the parameters to ``path`` as a TOML file with a ``[robot]`` table."""
        write_toml(path, {ROBOT_TABLE: self.to_dict()})

    @classmethod
    def from_toml(cls, path: str | Path) -> RobotParams:
        """Read parameters from the ``[robot]`` table of a TOML file.

        A file without a ``[robot]`` table is read as a flat list of parameters.
        """
        document = read_toml(path)
        return cls.from_dict(document.get(ROBOT_TABLE, document))
