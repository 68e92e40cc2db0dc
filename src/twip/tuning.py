r"""Tuning from the robot: every controller and observer setting from the robot's scales.

The paper tunes its controller for one robot (20 kg, L = 0.5 m, R = 0.1 m). Its weights,
gains, time constants and thresholds have units, so on another robot the same numbers
mean something else: a speed weight of 10 (m/s)⁻² is a mild one for a robot whose
natural speed √(gL) is 3 m/s and a tyrannical one at 0.5 m/s.
[`default_tuning`][twip.tuning.default_tuning] keeps their *meaning* instead: each value
is written as the paper's value made dimensionless by the paper robot's physical
scales, then given the units of the robot at hand with its own scales. The robot's scales are

- length ℓ = L (axle to CoM, ``axle_to_com``), time T = √(L/g), speed v = √(gL) = ℓ/T,
  rate 1/T, angle 1;
- force F = m g (m the total mass), wheel torque τ_w = τ_max (each motor's limit,
  ``max_torque``: a torque in units of what the motor can give), body torque
  τ_b = m g L (the gravity torque at 1 rad), track W (``wheel_distance``).

A value with the units ℓ^a T^b F^c ... is then ``paper value × (robot scale / paper
robot's scale)`` for each unit, so that the paper's robot maps onto the paper's values
exactly (every ratio is 1.0) and any other robot gets a dimensionless cost, gains and
times that are the paper's. The rule, value by value (subscript p: the paper's robot;
``/`` between scales: their ratio):

- ``sampling_period`` Δt (paper 0.1 s): 0.1 s × T/T_p, and 0.1 s × T/T_p ×
  ω_max T / 1.5 on a robot whose motors' top speed ω_max is under 1.5/T, rounded to 0.01 s,
  within [0.01, 0.1] s ([`sampling_period`][twip.tuning.sampling_period], the import's
  [`suggested_sampling_period`][twip.robot_import.suggested_sampling_period]);
- ``horizon`` N (6): 1 + round(0.5 s × (T/T_p) / Δt), a look-ahead of 0.5 s × T/T_p;
- ``state_weights`` Q ((10, 0, 100, 10⁴, 10, 0, 10, 3)): the positions s_b, z_b
  × (ℓ_p/ℓ)², the angles ψ, φ × 1, the speeds ṡ_b, ż_b × (v_p/v)², the rates ψ̇, φ̇
  × (T/T_p)²;
- ``torque_weight`` R (0.1 (N·m)⁻²): × (τ_w,p/τ_w)²;
- ``load_split_weight`` (10⁻⁴ N⁻²): × (F_p/F)²;
- ``pitch_gain_p`` k_p of (19) (0.3 rad/m): × ℓ_p/ℓ;
- ``pitch_gain_d`` k_d of (19) (0.3 rad·s/m): × v_p/v;
- ``feedback_lean_limit`` B (0.1 rad, beyond the paper): a deceleration, the braking
  g tan B / κ that (19)'s feedback may ask for
  ([`feedback_lean_limit`][twip.tuning.feedback_lean_limit]):
  tan B = max(κ/κ_p, 1) · max(c_F/c_F,p, 1) · tan B_p, with the robot's lean per
  deceleration κ ([`lean_per_deceleration`][twip.tuning.lean_per_deceleration]; the
  paper's 1.30) and its motors' ground force at stall in weights
  c_F = 2τ_max/(R m g) ([`motor_force_ratio`][twip.tuning.motor_force_ratio]; the
  paper's 1.22): the paper's braking, and more in proportion to stronger motors;
  B_p = 0.1 rad on the paper's robot. It bounds (19)'s feedback
  k_p e + k_d e_v around the disturbance lean φ_d once the offset-free design takes one
  (``feedback_lean_limit`` of [`MPCConfig`][twip.mpc.MPCConfig]; the plain design,
  which has no φ_d, keeps (19) unbounded), so a pushed robot's speed cannot drive (19)
  into the lean-back that unloads its wheels (docs/robots.md, "Why upkie's balancer
  wins"), while a short robot on big wheels, which must lean κ/κ_p times as far for
  the same braking, keeps its recovery lean (docs/robots.md, "(19) bounded as a
  deceleration");
- ``feedback_lean_reach`` C (0.446 rad on the paper's robot, beyond the paper): how far
  that bound follows the body, a braking lean: tan C = σ κ c_F, σ = 0.3 of the motors'
  ground force at stall ([`feedback_lean_reach`][twip.tuning.feedback_lean_reach]).
  The feedback may lean B past the body's own lean from φ_d, in its own direction, up
  to C: a target far ahead of the body (the loop B stops) stays bounded at B, while a
  body already leaning into its braking is let brake harder as (19) asks (docs/robots.md,
  "The bound follows the body");
- ``body_lean_time_constant`` τ_φ (T/2, beyond the paper): the body's lean that bound
  follows is the pitch low-passed over half the robot's time T, so that the swing of a
  catch through the bound is not followed and a lean the body holds is;
- ``feedback_lean_time_constant`` τ_f (0: off by default, beyond the paper): × T/T_p,
  the time constant of the feedback's slow part, which passes the bound: what lasts
  longer than a push and its recovery (the braking a steady force needs under model
  error) is not cut; 0 keeps the one-sided bound around φ_d (docs/robots.md, "(19)
  split by duration", measures 1.0 s × T/T_p, which does not yet serve every robot);
- ``lean_handoff_time_constant`` τ_h (0.5 s, beyond the paper): × T/T_p, the time
  constant with which φ_d is handed to (19) once it has persisted (given back ten
  times faster); a push's estimate, gone within τ_h, barely leans
  the robot; 0: φ_d at once; it acts only with the split (τ_f > 0). B was chosen on
  upkie, cookie, the paper's robot and the even-numbered zoo robots (docs/robots.md
  gives the figures);
- ``observer_time_constant`` τ_d (0.5 s): × min(T/T_p, 1), never longer than the
  paper's: after a push the estimate's tail φ_d(t) holds the robot at a drift of about
  φ_d/k_d, the same in units of √(gL) on every robot but larger in m/s on a taller one,
  which must still come below the same absolute recovery speed within the same 2 s
  (the zoo's verdict, |v| < 0.15 m/s on every robot; this tuning's own
  ``recovery_speed`` scales with √(gL) instead). The actuator-health estimate's time
  constant, 4 τ_d ([`ActuatorHealth.for_robot`][twip.actuator_health.ActuatorHealth.for_robot]),
  follows it: shorter than before on a robot taller than the paper's (zoo-20: 2.0 s,
  2.68 s before);
- ``observer_max_force`` (60 N): × F/F_p; ``observer_max_torque`` (20 N·m): × τ_b/τ_b,p;
- ``observer_lift_off_ticks`` (2, beyond the paper, a count: the same on every robot):
  the observer's estimate is held while a wheel's contact flag is off and set to zero
  once it has been off at two consecutive control ticks
  ([`DisturbanceObserver`][twip.compensation.DisturbanceObserver]'s ``lift_off_ticks``;
  docs/robots.md, "The estimate after a hop");
- ``push_force_scale`` (1): F/F_p, a push's force in units of the weight is the paper's;
- ``push_duration_scale`` (1): T/T_p, an impulsive push's (one of at most
  [`IMPULSIVE_DURATION`][twip.tuning.IMPULSIVE_DURATION]) duration in units of T, so
  that its impulse in units of m·v is the paper's too (a steady push keeps its
  duration: what it means is the lean that holds it, its force over the weight);
- ``push_lateral_scale`` (1): W/W_p, the sideways offset of its point in units of the
  track;
- ``recovery_pitch`` (0.05 rad): × 1; ``recovery_speed`` (0.15 m/s): × v/v_p;
  ``recovery_hold`` (0.5 s): × T/T_p.

With the cost's weights so scaled, (18) is the paper's cost in the robot's units: a
state entry x_i enters as (x_i/s_i)² with the paper's dimensionless weight Q_i,p·s_i,p²,
a torque as (τ/τ_w)² with R_p·τ_w,p². Any value can be overridden (``overrides``, the
``[tuning]`` table of a robot.toml, see
[`read_tuning_overrides`][twip.tuning.read_tuning_overrides]).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twip.config_io import ConfigRecord, read_toml
from twip.exceptions import ConfigError, ParameterError
from twip.params import RobotParams

#: TOML table of a robot.toml that overrides the derived tuning.
TUNING_TABLE: str = "tuning"

#: The paper robot's values (their units in [`Tuning`][twip.tuning.Tuning]).
PAPER_STATE_WEIGHTS: tuple[float, ...] = (10.0, 0.0, 100.0, 1.0e4, 10.0, 0.0, 10.0, 3.0)
PAPER_TORQUE_WEIGHT: float = 0.1
PAPER_LOAD_SPLIT_WEIGHT: float = 1.0e-4
PAPER_PITCH_GAIN_P: float = 0.3
PAPER_PITCH_GAIN_D: float = 0.3
PAPER_LOOK_AHEAD: float = 0.5
PAPER_OBSERVER_TIME_CONSTANT: float = 0.5
PAPER_OBSERVER_MAX_FORCE: float = 60.0
PAPER_OBSERVER_MAX_TORQUE: float = 20.0
PAPER_RECOVERY_PITCH: float = 0.05
PAPER_RECOVERY_SPEED: float = 0.15
PAPER_RECOVERY_HOLD: float = 0.5
#: Bound B_p in [rad] on the feedback part of (19) around the disturbance lean on the
#: paper's robot, and on every robot that leans no more per deceleration than it (see
#: [`feedback_lean_limit`][twip.tuning.feedback_lean_limit] and ``feedback_lean_limit``
#: of [`MPCConfig`][twip.mpc.MPCConfig]).
FEEDBACK_LEAN_LIMIT: float = 0.1
#: The largest bound in [rad] that [`feedback_lean_limit`][twip.tuning.feedback_lean_limit]
#: derives (a guard, not a tuned value): 3/4 of the closed loop's 1.2 rad fall limit
#: ([`FALL_PITCH`][twip.closed_loop.FALL_PITCH]), the zoo's margin for a held lean. The
#: rule gives 0.10–0.37 rad on the zoo; a bound near the fall limit would mean nothing.
#: A robot whose κ/κ_p would give more (a body very short against heavy wheels) gets
#: this and a warning.
FEEDBACK_LEAN_CEILING: float = 0.9
#: Share of the motors' ground force at stall whose braking lean caps how far the bound
#: of (19)'s feedback may follow the body
#: ([`feedback_lean_reach`][twip.tuning.feedback_lean_reach]): 0.3, a dimensionless
#: share, the same on every robot (chosen on zoo-12 of the tuning set, docs/robots.md,
#: "The bound follows the body").
FEEDBACK_REACH_MOTOR_SHARE: float = 0.3
#: Consecutive control ticks with a wheel's contact flag off after which the disturbance
#: observer's estimate is set to zero (``observer_lift_off_ticks``; ``lift_off_ticks`` of
#: [`DisturbanceObserver`][twip.compensation.DisturbanceObserver]): 2, so that a flag
#: that chatters for one tick while the wheel carries the load only holds it
#: (docs/robots.md, "The estimate after a hop").
OBSERVER_LIFT_OFF_TICKS: int = 2
#: Time constant of the body lean that bound follows, in units of the robot's time
#: T = √(L/g) (``body_lean_time_constant`` of [`MPCConfig`][twip.mpc.MPCConfig]):
#: half of it, so that the swing of a catch through the bound (shorter) is not
#: followed (docs/robots.md, "The bound follows the body").
BODY_LEAN_TIME: float = 0.5
#: Time constant in [s] on the paper's robot of the slow part of (19)'s feedback, which
#: passes the bound (a time: × T/T_p; see ``feedback_lean_time_constant`` of
#: [`MPCConfig`][twip.mpc.MPCConfig]). 0: the split is off by default (the one-sided
#: bound); 1.0 s is the value measured in docs/robots.md ("(19) split by duration"),
#: which does not yet serve every robot.
FEEDBACK_LEAN_TIME_CONSTANT: float = 0.0
#: Time constant in [s] on the paper's robot with which the disturbance lean φ_d is
#: handed to (19) once it persists (a time: × T/T_p; see ``lean_handoff_time_constant``
#: of [`MPCConfig`][twip.mpc.MPCConfig]).
LEAN_HANDOFF_TIME_CONSTANT: float = 0.5

#: The motors' top speed ω_max in units of the robot's rate 1/T = √(g/L) below which
#: the plan's step is shortened in proportion
#: ([`sampling_period`][twip.tuning.sampling_period]): ω_max T = 1.5 (the paper's
#: robot has 7.9; the zoo's generated robots 0.47–47), chosen on the tuning set
#: (docs/robots.md, "The plan's step and the motors' speed").
STEP_MOTOR_SPEED: float = 1.5

#: Pushes of the scenarios this long or shorter, in [s], are impulsive: their
#: duration scales with the robot's time scale (``push_duration_scale``).
IMPULSIVE_DURATION: float = 0.2

#: Fields of [`Tuning`][twip.tuning.Tuning] that are settings of the DMD-MPC
#: ([`MPCConfig`][twip.mpc.MPCConfig]), under the same names.
MPC_FIELDS: tuple[str, ...] = ("sampling_period", "horizon", "state_weights", "torque_weight",
                               "load_split_weight", "pitch_gain_p", "pitch_gain_d",
                               "feedback_lean_limit", "feedback_lean_reach",
                               "body_lean_time_constant", "feedback_lean_time_constant",
                               "lean_handoff_time_constant")

#: Fields of [`Tuning`][twip.tuning.Tuning] that are settings of the whole-body MPC
#: ([`WholeBodyMPCConfig`][twip.controllers.wholebody_mpc.WholeBodyMPCConfig]).
WHOLEBODY_FIELDS: tuple[str, ...] = ("sampling_period", "horizon", "state_weights",
                                     "torque_weight", "pitch_gain_p", "pitch_gain_d")

#: Which scale each state weight's entry is in, for [s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇].
_STATE_UNITS: tuple[str, ...] = ("length", "length", "angle", "angle",
                                 "speed", "speed", "rate", "rate")


def lean_per_deceleration(params: RobotParams) -> float:
    r"""Return κ, the lean per deceleration of the robot: tan φ = κ a/g, dimensionless.

    A robot that accelerates at a steady a (its body at a constant lean φ) needs, by the
    moments about the axle on the body (gravity against the body's inertial force and
    the motors' reaction, which drive the wheels and through them the whole robot),

    $$
    m_b g L \sin\phi = a \left(m_b L \cos\phi + m R + \frac{2 I_w}{R}\right),
    \qquad \kappa = 1 + \frac{m R + 2 I_w/R}{m_b L},
    $$

    for small leans (exactly, tan φ = (a/g)(1 + (κ − 1)/cos φ)): so a lean φ brakes or
    drives the robot at about a = g tan φ / κ. A slim
    pendulum (R ≪ L) has κ ≈ 1; a short body on big wheels must lean κ times as far
    for the same acceleration in g (zoo-13: κ = 5.0; the paper's robot 1.30).

    Args:
        params: The robot (m_b, m in [kg], L, R in [m], I_w in [kg·m²]).
    """
    p = params
    wheels = p.total_mass * p.wheel_radius + 2.0 * p.wheel_inertia / p.wheel_radius
    return 1.0 + wheels / (p.body_mass * p.axle_to_com)


def motor_force_ratio(params: RobotParams) -> float:
    """Return c_F = 2 τ_max / (R m g): the ground force of both motors at stall, in weights.

    The paper's robot has 1.22, cookie of [`twip.zoo`][twip.zoo] 0.75 (the zoo's
    generated family: 0.75–2.6).
    """
    return 2.0 * params.max_torque / (params.wheel_radius * params.total_mass * params.gravity)


def feedback_lean_reach(params: RobotParams) -> float:
    r"""Return C in [rad], how far the bound of (19)'s feedback may follow the body's lean.

    The bound B ([`feedback_lean_limit`][twip.tuning.feedback_lean_limit]) is there to
    stop the loop of "Why upkie's balancer wins" (docs/robots.md): a lean target far
    ahead of the body asks the wheels to run forward under it first, which raises the
    speed that deepens the target. Once the body has come to lean where the target
    asks, it brakes, and a fixed B then caps that braking at g tan B/κ whatever the
    robot's speed: a pushed robot whose disturbance estimate happens to be small after
    the catch creeps back over more than 2 s (zoo-19, zoo-22, the plain design brakes as
    (19) asks). So the bound follows the body: the feedback may lean B past the body's
    own lean (from φ_d, in the feedback's direction), up to C. C is the lean that brakes,
    to first order in the lean (tan φ ≈ κ a/g), with a share σ of the motors' ground
    force at stall,

    $$
    \tan C = \sigma\,\kappa\,c_F,\qquad c_F = \frac{2\tau_{max}}{R\,m\,g},
    $$

    σ = [`FEEDBACK_REACH_MOTOR_SHARE`][twip.tuning.FEEDBACK_REACH_MOTOR_SHARE] (0.3),
    κ of [`lean_per_deceleration`][twip.tuning.lean_per_deceleration] (a lean φ brakes at
    g tan φ/κ), c_F of [`motor_force_ratio`][twip.tuning.motor_force_ratio]: without the
    cap a robot whose motors saturate in the braking (zoo-12: c_F 0.90) lets its body
    fall into a lean deeper than it can bring back, and overshoots. The paper's robot
    gets 0.446 rad (B 0.1 rad); the exact steady braking at C,
    a/g = tan C / (1 + (κ − 1)/cos C), is 0.98 of σ c_F there, and less on a short
    robot on heavy wheels, whose C is large (zoo-13 of the zoo: κ 5.0, C 1.28 rad, past
    the 1.2 rad fall limit, so that its bound follows the body uncapped in effect; 0.34
    of σ c_F). Below B the bound does not follow (the former rule). Not capped at
    [`FEEDBACK_LEAN_CEILING`][twip.tuning.FEEDBACK_LEAN_CEILING]: the zoo was measured
    without a cap.

    Args:
        params: The robot (SI units).
    """
    return math.atan(FEEDBACK_REACH_MOTOR_SHARE * lean_per_deceleration(params)
                     * motor_force_ratio(params))


#: C on the paper's robot in [rad] (0.446), the default ``feedback_lean_reach`` of
#: [`Tuning`][twip.tuning.Tuning] and [`MPCConfig`][twip.mpc.MPCConfig].
FEEDBACK_LEAN_REACH: float = feedback_lean_reach(RobotParams())
#: τ_φ on the paper's robot in [s]: T_p/2 = 0.113 s, the default ``body_lean_time_constant``.
BODY_LEAN_TIME_CONSTANT: float = BODY_LEAN_TIME * math.sqrt(
    RobotParams().axle_to_com / RobotParams().gravity)


@dataclass(frozen=True)
class Scales:
    """A robot's physical scales (see the module docstring).

    Attributes:
        length: ℓ = L in [m]. time: T = √(L/g) in [s]. speed: v = √(gL) in [m/s].
        force: F = m g in [N]. wheel_torque: τ_w = τ_max in [N·m]. body_torque:
        τ_b = m g L in [N·m]. track: W in [m].
    """

    length: float
    time: float
    speed: float
    force: float
    wheel_torque: float
    body_torque: float
    track: float

    @classmethod
    def of(cls, params: RobotParams) -> Scales:
        """Return the scales of ``params``."""
        L, g, m = params.axle_to_com, params.gravity, params.total_mass
        return cls(length=L, time=math.sqrt(L / g), speed=math.sqrt(g * L), force=m * g,
                   wheel_torque=params.max_torque, body_torque=m * g * L,
                   track=params.wheel_distance)


@dataclass(frozen=True)
class Tuning(ConfigRecord):
    """Every controller, observer, push and recovery setting that depends on the robot.

    [`default_tuning`][twip.tuning.default_tuning] derives them from the robot (the rule
    is in the module docstring); the defaults here are the paper robot's.

    Attributes:
        sampling_period: Δt of the MPC in [s].
        horizon: N, states of the MPC's horizon.
        state_weights: Diagonal of Q in (18) for [s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇] (SI).
        torque_weight: R in (18) in [1/(N·m)²].
        load_split_weight: Weight on (v_r − v_l)² in [1/N²].
        pitch_gain_p: k_p of (19) in [rad/m]. pitch_gain_d: k_d of (19) in [rad·s/m].
        feedback_lean_limit: Bound in [rad] on (19)'s feedback part k_p e + k_d e_v
            around the disturbance lean (> 0; inf: no bound).
        feedback_lean_reach: The largest bound C in [rad] that bound may grow to as it
            follows the body's own lean past the disturbance lean (>= 0; a C at or
            below ``feedback_lean_limit``, or 0: the bound does not follow, the former
            rule; inf: no cap).
        body_lean_time_constant: Time constant τ_φ in [s] of the low-passed pitch
            whose lean the bound follows (>= 0; 0: the measured pitch itself).
        feedback_lean_time_constant: Time constant τ_f in [s] of the slow part of that
            feedback, which passes the bound (>= 0; 0: no slow part, the former
            one-sided bound around φ_d).
        lean_handoff_time_constant: Time constant τ_h in [s] with which the disturbance
            lean is handed to (19) once it persists (>= 0; acts only with the split).
        observer_time_constant: τ_d of the disturbance observer's low-pass in [s].
        observer_max_force: Bound on the observer's force estimate in [N].
        observer_max_torque: Bound on its pitch-torque estimate in [N·m].
        observer_lift_off_ticks: Consecutive control ticks with a wheel's contact flag
            off after which the observer's estimate is set to zero (an integer >= 0;
            0: no lift-off rule).
        push_force_scale: Factor of the scenarios' push forces (sized for the paper's
            robot). push_duration_scale: Factor of their durations.
            push_lateral_scale: Factor of their points' sideways offsets.
        recovery_pitch: |φ| below which a robot has recovered, in [rad].
        recovery_speed: |v| below which it has recovered, in [m/s].
        recovery_hold: How long both must hold, in [s].
    """

    sampling_period: float = 0.1
    horizon: int = 6
    state_weights: tuple[float, ...] = PAPER_STATE_WEIGHTS
    torque_weight: float = PAPER_TORQUE_WEIGHT
    load_split_weight: float = PAPER_LOAD_SPLIT_WEIGHT
    pitch_gain_p: float = PAPER_PITCH_GAIN_P
    pitch_gain_d: float = PAPER_PITCH_GAIN_D
    feedback_lean_limit: float = FEEDBACK_LEAN_LIMIT
    feedback_lean_reach: float = FEEDBACK_LEAN_REACH
    body_lean_time_constant: float = BODY_LEAN_TIME_CONSTANT
    feedback_lean_time_constant: float = FEEDBACK_LEAN_TIME_CONSTANT
    lean_handoff_time_constant: float = LEAN_HANDOFF_TIME_CONSTANT
    observer_time_constant: float = PAPER_OBSERVER_TIME_CONSTANT
    observer_max_force: float = PAPER_OBSERVER_MAX_FORCE
    observer_max_torque: float = PAPER_OBSERVER_MAX_TORQUE
    observer_lift_off_ticks: int = OBSERVER_LIFT_OFF_TICKS
    push_force_scale: float = 1.0
    push_duration_scale: float = 1.0
    push_lateral_scale: float = 1.0
    recovery_pitch: float = PAPER_RECOVERY_PITCH
    recovery_speed: float = PAPER_RECOVERY_SPEED
    recovery_hold: float = PAPER_RECOVERY_HOLD

    TABLE = TUNING_TABLE

    def __post_init__(self) -> None:
        if (isinstance(self.horizon, bool) or not isinstance(self.horizon, int)
                or self.horizon < 2):
            raise ParameterError("tuning.horizon", self.horizon, "an integer N >= 2")
        try:
            weights = tuple(float(w) for w in self.state_weights)
        except (TypeError, ValueError):
            weights = ()
        if len(weights) != 8 or not all(math.isfinite(w) and w >= 0 for w in weights):
            raise ParameterError("tuning.state_weights", self.state_weights,
                                 "8 finite numbers >= 0 for [s_b, z_b, psi, phi, ds_b, dz_b, "
                                 "dpsi, dphi]")
        object.__setattr__(self, "state_weights", weights)
        ticks: object = self.observer_lift_off_ticks
        if isinstance(ticks, float) and ticks.is_integer():  # TOML or JSON may give 2.0
            ticks = int(ticks)
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 0:
            raise ParameterError("tuning.observer_lift_off_ticks", self.observer_lift_off_ticks,
                                 "a whole number of control ticks >= 0 (0: no lift-off rule)")
        object.__setattr__(self, "observer_lift_off_ticks", ticks)
        for f in dataclasses.fields(self):
            if f.name in ("horizon", "state_weights", "observer_lift_off_ticks"):
                continue
            value = getattr(self, f.name)
            positive = f.name not in ("pitch_gain_p", "pitch_gain_d", "feedback_lean_reach",
                                      "body_lean_time_constant", "feedback_lean_time_constant",
                                      "lean_handoff_time_constant")
            unbounded = f.name in ("feedback_lean_limit", "feedback_lean_reach")  # inf: none
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    (math.isfinite(value) or (unbounded and value == math.inf))
                    and (value > 0 if positive else value >= 0)):
                expected = (f"a lean {'> 0' if positive else '>= 0'} in rad, or inf"
                            if unbounded else
                            f"a finite number {'> 0' if positive else '>= 0'}")
                raise ParameterError(f"tuning.{f.name}", value, expected)
            object.__setattr__(self, f.name, float(value))

    def mpc_settings(self) -> dict[str, Any]:
        """Return the DMD-MPC's settings ([`MPCConfig`][twip.mpc.MPCConfig] keys)."""
        settings = {name: getattr(self, name) for name in MPC_FIELDS}
        for name in ("feedback_lean_reach", "body_lean_time_constant",
                     "feedback_lean_time_constant", "lean_handoff_time_constant"):
            if not settings[name] > 0.0:  # 0: none
                settings[name] = None
        return settings

    def observer_settings(self) -> dict[str, Any]:
        """Return the keyword arguments of the disturbance observer.

        They are those of [`DisturbanceObserver`][twip.compensation.DisturbanceObserver].
        """
        return {"time_constant": self.observer_time_constant,
                "max_force": self.observer_max_force,
                "max_torque": self.observer_max_torque,
                "lift_off_ticks": self.observer_lift_off_ticks}

    def recovery_thresholds(self) -> dict[str, float]:
        """Return the keyword arguments of [`recovery_times`][twip.metrics.recovery_times]."""
        return {"pitch": self.recovery_pitch, "speed": self.recovery_speed,
                "hold": self.recovery_hold}


def sampling_period(params: RobotParams) -> float:
    r"""Return the MPC's step Δt in [s]: the paper's 0.1 s in units of T, finer on slow motors.

    $$
    \Delta t = 0.1\ \mathrm{s}\cdot\frac{T}{T_p}\cdot
    \min\!\left(1, \frac{\omega_{max} T}{1.5}\right),
    \qquad T = \sqrt{L/g},
    $$

    rounded to 0.01 s and kept within [0.01, 0.1] s. The first factor keeps the step a
    fixed fraction of the pendulum's time (0.44 T). The second is the motors' speed
    ([`STEP_MOTOR_SPEED`][twip.tuning.STEP_MOTOR_SPEED]): the plan's motor-speed rows
    (23d) bound |θ̇ − φ̇| one step ahead, as the frozen-pitch model predicts it, and in
    a catch near that limit (a robot let go from a far lean) the model's one-step pitch
    rate runs ahead of the robot's by a share that grows with the step (zoo-10 slowed
    to ω_max T = 0.65, at 0.7 rad of lean: +1.86 rad/s predicted 0.44 T ahead against
    +1.41 rad/s for the full model under the same torque; +2.04 against +1.83 rad/s at
    0.15 T): the rows then bind on speeds the motors do not reach and the plan holds
    back its torque. So the pitch rate gravity adds over one step, Δt · g/L per rad of
    lean, is kept at most 0.3 ω_max (Δt ≤ 0.3 ω_max T² = 0.3 ω_max L/g): a slow motor
    gets a step in proportion to its speed. The paper's robot (ω_max T = 7.9: 0.056
    ω_max) keeps 0.1 s, as does every robot whose motors turn faster than 1.5/T
    (docs/robots.md, "The plan's step and the motors' speed").

    Args:
        params: The robot (L in [m], g in [m/s²], ω_max in [rad/s]).
    """
    time = Scales.of(params).time
    ratio = time / Scales.of(RobotParams()).time
    speed = params.max_motor_speed * time / STEP_MOTOR_SPEED
    if speed < 1.0:
        ratio *= speed
    return min(0.1, max(0.01, round(0.1 * ratio, 2)))


def feedback_lean_limit(params: RobotParams) -> float:
    r"""Return the bound B in [rad] on (19)'s feedback around the disturbance lean.

    B is a deceleration: the paper robot's B_p = 0.1 rad
    ([`FEEDBACK_LEAN_LIMIT`][twip.tuning.FEEDBACK_LEAN_LIMIT]) lets (19)'s feedback ask
    for a braking of g tan B_p / κ_p (0.077 g), and every robot gets the lean that asks
    for the same, in proportion to its motors where they are stronger than the paper's:
    tan B = max(κ/κ_p, 1) · max(c_F/c_F,p, 1) · tan B_p, with c_F of
    [`motor_force_ratio`][twip.tuning.motor_force_ratio] (a robot whose motors can push
    the ground twice as hard may brake twice as hard: on a fresh family, seed 1 of
    [`twip.zoo.generate_family`][twip.zoo.generate_family], the paper's braking left
    three robots with the strongest motors below 0.9 of the plain design's push envelope,
    docs/robots.md), with κ of
    [`lean_per_deceleration`][twip.tuning.lean_per_deceleration], where κ > κ_p (a
    short body on big or heavy wheels: zoo-02 0.28 rad, zoo-13 0.37 rad). A robot with
    κ ≤ κ_p (a slimmer pendulum) keeps B_p: a smaller bound cost zoo-12 (κ = 1.07) its
    hold of the steady push (0.35 m/s at 0.082 rad) and was not adopted; the rule is
    continuous at κ = κ_p. Exactly B_p on the paper's robot. At most
    [`FEEDBACK_LEAN_CEILING`][twip.tuning.FEEDBACK_LEAN_CEILING] (0.9 rad), with a
    warning.

    Args:
        params: The robot (SI units).
    """
    paper = RobotParams()
    ratio = (max(lean_per_deceleration(params) / lean_per_deceleration(paper), 1.0)
             * max(motor_force_ratio(params) / motor_force_ratio(paper), 1.0))
    if ratio <= 1.0:
        return FEEDBACK_LEAN_LIMIT
    bound = math.atan(ratio * math.tan(FEEDBACK_LEAN_LIMIT))
    if bound > FEEDBACK_LEAN_CEILING:
        warnings.warn(f"the derived feedback lean bound {bound:.3g} rad (lean per deceleration "
                      f"{ratio:.3g} x the paper robot's) is past {FEEDBACK_LEAN_CEILING:.3g} rad, "
                      f"outside the robots the rule was measured on (0.10-0.37 rad): "
                      f"{FEEDBACK_LEAN_CEILING:.3g} rad is used; set [tuning] "
                      f"feedback_lean_limit to choose it", UserWarning, stacklevel=2)
        return FEEDBACK_LEAN_CEILING
    return bound


def default_tuning(params: RobotParams,
                   overrides: Mapping[str, Any] | None = None) -> Tuning:
    """Return the tuning of the robot ``params``: the paper's, in the robot's scales.

    Each value is the paper robot's value times the ratio of the robot's scale to the
    paper robot's in each of its units (the table of the module docstring); every ratio is
    exactly 1.0 for ``RobotParams()``, so that robot gets the paper's values bit for bit.

    Args:
        params: The robot (SI units).
        overrides: Values that replace the derived ones (keys: [`Tuning`][twip.tuning.Tuning]'s
            fields, e.g. a robot.toml's ``[tuning]`` table).

    Raises:
        ConfigError: On an unknown key of ``overrides`` (the message lists the valid ones).
        ParameterError: On an invalid value.
    """
    robot, paper = Scales.of(params), Scales.of(RobotParams())
    ratio = {"length": robot.length / paper.length, "speed": robot.speed / paper.speed,
             "rate": paper.time / robot.time, "angle": 1.0}
    time = robot.time / paper.time
    dt = sampling_period(params)
    derived = Tuning(
        sampling_period=dt,
        horizon=1 + round(PAPER_LOOK_AHEAD * time / dt),
        state_weights=tuple(q / ratio[unit] ** 2
                            for q, unit in zip(PAPER_STATE_WEIGHTS, _STATE_UNITS, strict=True)),
        torque_weight=PAPER_TORQUE_WEIGHT * (paper.wheel_torque / robot.wheel_torque) ** 2,
        load_split_weight=PAPER_LOAD_SPLIT_WEIGHT * (paper.force / robot.force) ** 2,
        pitch_gain_p=PAPER_PITCH_GAIN_P * (paper.length / robot.length),
        pitch_gain_d=PAPER_PITCH_GAIN_D * (paper.speed / robot.speed),
        feedback_lean_limit=(FEEDBACK_LEAN_LIMIT if overrides and "feedback_lean_limit"
                             in overrides else feedback_lean_limit(params)),  # else replaced
        feedback_lean_reach=feedback_lean_reach(params),
        body_lean_time_constant=BODY_LEAN_TIME * robot.time,
        feedback_lean_time_constant=FEEDBACK_LEAN_TIME_CONSTANT * time,
        lean_handoff_time_constant=LEAN_HANDOFF_TIME_CONSTANT * time,
        observer_time_constant=PAPER_OBSERVER_TIME_CONSTANT * min(time, 1.0),
        observer_max_force=PAPER_OBSERVER_MAX_FORCE * (robot.force / paper.force),
        observer_max_torque=PAPER_OBSERVER_MAX_TORQUE * (robot.body_torque / paper.body_torque),
        push_force_scale=robot.force / paper.force,
        push_duration_scale=time,
        push_lateral_scale=robot.track / paper.track,
        recovery_pitch=PAPER_RECOVERY_PITCH,
        recovery_speed=PAPER_RECOVERY_SPEED * (robot.speed / paper.speed),
        recovery_hold=PAPER_RECOVERY_HOLD * time,
    )
    if not overrides:
        return derived
    check_tuning_keys(overrides)
    changes: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                               for k, v in overrides.items()}
    return dataclasses.replace(derived, **changes)


def check_tuning_keys(overrides: Mapping[str, Any], where: str = f"[{TUNING_TABLE}]") -> None:
    """Raise [`ConfigError`][twip.exceptions.ConfigError] on a key that is not a tuning value."""
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{where}: expected a table of keys, got {overrides!r}")
    valid = [f.name for f in dataclasses.fields(Tuning)]
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; valid keys are: "
                          f"{', '.join(valid)}")


def read_tuning_overrides(path: str | Path) -> dict[str, Any]:
    """Return the ``[tuning]`` table of a robot.toml (empty without one), validated.

    Raises:
        ConfigError: On an unknown key, or if the file cannot be read.
        ParameterError: On an invalid value.
    """
    document = read_toml(path)
    overrides = document.get(TUNING_TABLE, {})
    check_tuning_keys(overrides, f"{path}: [{TUNING_TABLE}]")
    default_tuning(RobotParams(), overrides)  # validate the values now
    return dict(overrides)


def config_tuning(config: Mapping[str, Any]) -> Tuning:
    """Return the tuning of a run's configuration (a ``config.toml`` document).

    The robot is its ``[robot]`` table (the paper's robot without one), the overrides its
    ``[scenario]`` table's ``tuning``.
    """
    robot = config.get("robot") if isinstance(config, Mapping) else None
    scenario = config.get("scenario") if isinstance(config, Mapping) else None
    params = RobotParams.from_dict(robot) if isinstance(robot, Mapping) else RobotParams()
    overrides = scenario.get("tuning") if isinstance(scenario, Mapping) else None
    return default_tuning(params, overrides)


def mpc_defaults(params: RobotParams, overrides: Mapping[str, Any] | None = None
                 ) -> dict[str, Any]:
    """Return the DMD-MPC settings the tuning of ``params`` gives (explicit settings win)."""
    return default_tuning(params, overrides).mpc_settings()


def wholebody_defaults(params: RobotParams, overrides: Mapping[str, Any] | None = None
                       ) -> dict[str, Any]:
    """Return the whole-body MPC's settings the tuning of ``params`` gives."""
    tuning = default_tuning(params, overrides)
    return {name: getattr(tuning, name) for name in WHOLEBODY_FIELDS}


__all__ = [
    "BODY_LEAN_TIME",
    "BODY_LEAN_TIME_CONSTANT",
    "FEEDBACK_LEAN_LIMIT",
    "FEEDBACK_LEAN_REACH",
    "FEEDBACK_LEAN_TIME_CONSTANT",
    "FEEDBACK_REACH_MOTOR_SHARE",
    "IMPULSIVE_DURATION",
    "LEAN_HANDOFF_TIME_CONSTANT",
    "MPC_FIELDS",
    "OBSERVER_LIFT_OFF_TICKS",
    "STEP_MOTOR_SPEED",
    "TUNING_TABLE",
    "WHOLEBODY_FIELDS",
    "Scales",
    "Tuning",
    "check_tuning_keys",
    "config_tuning",
    "default_tuning",
    "feedback_lean_limit",
    "feedback_lean_reach",
    "lean_per_deceleration",
    "motor_force_ratio",
    "mpc_defaults",
    "read_tuning_overrides",
    "sampling_period",
    "wholebody_defaults",
]
