r"""A zoo of two-wheeled robots: a generated family written as MJCF, and public models.

The generated family ([`generate_family`][twip.zoo.generate_family]) draws robots of every size twip
should
balance: body mass $m_b$ 0.5–60 kg, axle-to-CoM distance L 0.05–1 m, wheel
radius R 0.03–0.3 m (each log-uniform), a CoM pitch offset δ within ±0.05 rad, and the
rest from the sizes by the rules below, then writes each as a standalone MJCF file
([`ZooRobot.to_mjcf`][twip.zoo.ZooRobot.to_mjcf]) that
[`import_robot`][twip.robot_import.import_robot] reads
back to the same [`RobotParams`][twip.params.RobotParams] (tested: a round trip).

**Motor law.** Each wheel's motor is sized to the robot, as a designer would: the two
wheels together must push the ground hard enough to accelerate the whole robot, since a
wheeled pendulum rights itself by driving its wheels under its centre of mass (holding
a lean θ takes an acceleration g tan θ, a ground force m g tan θ):

$$
\tau_{max} = c_F \, \frac{m g R}{2}, \qquad
\omega_{max} = \mathrm{Fr} \, \frac{\sqrt{g L}}{R}, \qquad
b = c_b \, \frac{\tau_{max}}{\omega_{max}},
$$

with m the total mass: the stall torques' ground force $2\tau_{max}/R$ is
$c_F$ ~ U(0.75, 2.6) weights, the range of the real robots (the paper's robot 1.22,
upkie 1.30, cookie 0.75, the example balance bot 2.55 and wheeled biped 2.04; their
ratio of stall torque to the body's gravity couple, $2\tau_{max}/(m_b g L)$, spreads
over 0.17–1.5 and says nothing of what they resist); the no-load speed drives the
robot at a Froude number Fr = v / √(gL) ~ U(1.2, 2.5) of its pendulum; the motor's
viscous friction b loses a fraction $c_b$ ~ U(0, 0.15) of the stall torque at
the no-load speed. The paper's robot has $c_F$ = 1.22, Fr = 1.58, $c_b$ = 0.15.
(The previous law, $\tau_{max} = c_\tau m_b g L / 2$ with $c_\tau$ ~ U(0.25, 0.6), sized
the motor by the gravity couple and left robots with big wheels under a short body
0.06–0.26 weights of ground force: less than the pushes they were asked to resist.)

**Bodies and wheels.** The wheels are solid discs of width 0.3 R (1–8 cm) and mass
$c_w m_b$ ($c_w$ ~ U(0.05, 0.2); the paper's 0.17), the track
W = max(U(0.6, 1.2)·L, 3·width + 2 cm); the body is a box of height U(0.7, 1)·2L, depth
U(0.3, 0.7) of its height and the width between the wheels, centred on the CoM (its
inertia is the box's, about the CoM-line frame), and collides with the floor like the
tyres; wheel–floor friction μ ~ U(0.7, 1); MuJoCo's default contact.

**Only robots able to do the task.** A robot holds the station-keeping scenario's
constant push (25 N at the top of the body on the paper's robot, scaled by the weight:
[`STEADY_PUSH_FORCE`][twip.zoo.STEADY_PUSH_FORCE]) at rest by leaning into it; the
moments about the wheels' contact line balance when

$$
F\,(R + 2L\cos\phi) = m_b\, g\, L \sin\phi
$$

([`holding_lean`][twip.zoo.holding_lean]). A robot is drawn into the family only if that
lean is at most [`HOLDING_LEAN_FRACTION`][twip.zoo.HOLDING_LEAN_FRACTION] = 3/4 of the
fall limit ([`FALL_PITCH`][twip.closed_loop.FALL_PITCH], 1.2 rad: 0.9 rad), leaving
0.3 rad for the recoveries of the impulsive pushes and the feedback of (19) above the
held lean ([`can_hold_the_steady_push`][twip.zoo.can_hold_the_steady_push]). A tiny body
on big wheels cannot: the push's moment grows with R and the gravity couple with L only.
Nor may the body meet the floor before that: the lean is also at most 3/4 of the lean at
which a bottom corner of the body box touches the floor
([`body_floor_lean`][twip.zoo.body_floor_lean]; both rules: [`is_feasible`][twip.zoo.is_feasible]).
A deep box low over small wheels would otherwise lift them off the floor while it holds
the push (the family's first zoo-06: a 1.7 m box on 9.5 cm wheels meets the floor at
0.26 rad and needs 0.36 rad).
An infeasible draw is replaced by a draw from a generator of its own, seeded by
(seed, index, attempt), so the family's shared stream of draws, and with it every other
robot, stays exactly as it was ([`ZooRobot.redraws`][twip.zoo.ZooRobot] counts the
refused draws). In the family of seed 0 this redraws zoo-16 (L 6.5 cm on 29 cm
wheels: 1.115 rad; the others need 0.30–0.77 rad) and zoo-06 (its body on the floor);
every other robot meets the floor at 0.46 rad or more, or never.

Public models ([`PUBLIC_MODELS`][twip.zoo.PUBLIC_MODELS]) are loaded at run time from their packages
on the package index (the ``zoo`` extra); none is copied into twip.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twip.closed_loop import FALL_PITCH
from twip.exceptions import ParameterError
from twip.params import RobotParams
from twip.tuning import default_tuning

#: Ranges of the generated family: (low, high) of m_b [kg], L [m], R [m] (log-uniform).
BODY_MASS_RANGE: tuple[float, float] = (0.5, 60.0)
COM_HEIGHT_RANGE: tuple[float, float] = (0.05, 1.0)
WHEEL_RADIUS_RANGE: tuple[float, float] = (0.03, 0.3)
#: Range of c_F = 2 τ_max / (R m g), the stall torques' ground force in weights (uniform).
WHEEL_FORCE_RANGE: tuple[float, float] = (0.75, 2.6)
#: Number of robots in the generated family of ``twip bench zoo``.
FAMILY_SIZE: int = 24
#: The station-keeping scenario's constant push on the paper's robot in [N], at the top
#: of the body (2L); a robot's is this × its ``push_force_scale`` (its weight over the
#: paper robot's).
STEADY_PUSH_FORCE: float = 25.0
#: Largest lean holding the constant push that a generated robot may need, as a fraction
#: of the fall limit [`FALL_PITCH`][twip.closed_loop.FALL_PITCH].
HOLDING_LEAN_FRACTION: float = 0.75
#: Draws of one robot of the family before [`generate_family`][twip.zoo.generate_family]
#: gives up (each feasible with a probability of about 0.95).
MAX_DRAWS: int = 100


@dataclass(frozen=True)
class ZooRobot:
    """A generated robot: its parameters and the geometry its MJCF file adds.

    Attributes:
        name: Name of the robot (``zoo-00``, ...), also the MJCF model name.
        params: The robot's parameters (what an import of its MJCF gives back).
        wheel_width: Width of each wheel (a cylinder) in [m].
        body_size: The body box's (depth, width, height) in [m].
        max_motor_speed: ω_max in [rad/s] (MJCF holds no speed limit: give it to the
            import, as ``--max-motor-speed``).
        redraws: How many draws of this robot were refused as unable to do the task
            ([`is_feasible`][twip.zoo.is_feasible]); 0 for the family's own draw.
    """

    name: str
    params: RobotParams
    wheel_width: float
    body_size: tuple[float, float, float]
    redraws: int = 0

    @property
    def max_motor_speed(self) -> float:
        """The motor speed limit in [rad/s]."""
        return self.params.max_motor_speed

    def to_mjcf(self) -> str:
        """Return the robot as a standalone MJCF model (body frame on the axle, z up)."""
        p = self.params
        delta, L = p.com_pitch_offset, p.axle_to_com
        c, s = math.cos(delta), math.sin(delta)
        turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        inertia = turn @ np.diag([p.body_inertia_xx, p.body_inertia_yy,
                                  p.body_inertia_zz]) @ turn.T
        full = " ".join(repr(float(inertia[i, k]))
                        for i, k in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))
        com = (L * s, 0.0, L * c)
        depth, width, height = self.body_size
        wheels = []
        for side, y in (("right", -0.5 * p.wheel_distance), ("left", 0.5 * p.wheel_distance)):
            wheels.append(f"""
      <body name="{side}_wheel_link" pos="0 {y!r} 0">
        <joint name="{side}_wheel" type="hinge" axis="0 1 0" damping="{p.motor_viscous_friction!r}"/>
        <inertial pos="0 0 0" mass="{p.wheel_mass!r}" diaginertia="{p.wheel_diametral_inertia!r} {p.wheel_inertia!r} {p.wheel_diametral_inertia!r}"/>
        <geom name="{side}_tyre" type="cylinder" size="{p.wheel_radius!r} {0.5 * self.wheel_width!r}" zaxis="0 1 0" mass="0" friction="{p.friction_coefficient!r} 0.005 0.0001"/>
      </body>""")  # noqa: E501
        motors = "\n".join(
            f'    <motor name="{side}_motor" joint="{side}_wheel" ctrlrange="{-p.max_torque!r} '
            f'{p.max_torque!r}"/>' for side in ("right", "left"))
        return f"""<mujoco model="{self.name}">
  <!-- generated by twip.zoo: omega_max = {p.max_motor_speed!r} rad/s (not an MJCF field) -->
  <option gravity="0 0 {-p.gravity!r}"/>
  <worldbody>
    <body name="body" pos="0 0 {p.wheel_radius!r}">
      <inertial pos="{com[0]!r} 0 {com[2]!r}" mass="{p.body_mass!r}" fullinertia="{full}"/>
      <geom name="chassis" type="box" size="{0.5 * depth!r} {0.5 * width!r} {0.5 * height!r}" pos="{com[0]!r} 0 {com[2]!r}" mass="0"/>{"".join(wheels)}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""  # noqa: E501

    def write(self, directory: str | Path) -> Path:
        """Write the MJCF file ``<name>.xml`` into ``directory`` and return its path."""
        path = Path(directory) / f"{self.name}.xml"
        path.write_text(self.to_mjcf())
        return path


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(math.exp(rng.uniform(math.log(bounds[0]), math.log(bounds[1]))))


def generate_robot(rng: np.random.Generator, name: str, gravity: float = 9.81) -> ZooRobot:
    """Draw one robot of the family (see the module docstring for the rules).

    Args:
        rng: The random generator (its state advances).
        name: The robot's name.
        gravity: g in [m/s²].
    """
    m_b = _log_uniform(rng, BODY_MASS_RANGE)
    L = _log_uniform(rng, COM_HEIGHT_RANGE)
    R = _log_uniform(rng, WHEEL_RADIUS_RANGE)
    delta = float(rng.uniform(-0.05, 0.05))
    width = float(np.clip(0.3 * R, 0.01, 0.08))
    track = max(float(rng.uniform(0.6, 1.2)) * L, 3.0 * width + 0.02)
    m_w = float(rng.uniform(0.05, 0.2)) * m_b
    height = float(rng.uniform(0.7, 1.0)) * 2.0 * L
    depth = float(rng.uniform(0.3, 0.7)) * height
    body_width = track - width - 0.01
    mass = m_b + 2.0 * m_w
    max_torque = float(rng.uniform(*WHEEL_FORCE_RANGE)) * mass * gravity * R / 2.0
    max_speed = float(rng.uniform(1.2, 2.5)) * math.sqrt(gravity * L) / R
    params = RobotParams(
        body_mass=m_b,
        wheel_mass=m_w,
        body_inertia_xx=m_b / 12.0 * (body_width**2 + height**2),
        body_inertia_yy=m_b / 12.0 * (depth**2 + height**2),
        body_inertia_zz=m_b / 12.0 * (body_width**2 + depth**2),
        wheel_inertia=0.5 * m_w * R**2,
        wheel_diametral_inertia=m_w * (R**2 / 4.0 + width**2 / 12.0),
        wheel_distance=track,
        axle_to_com=L,
        wheel_radius=R,
        gravity=gravity,
        motor_viscous_friction=float(rng.uniform(0.0, 0.15)) * max_torque / max_speed,
        rolling_resistance_viscous=0.0,
        rolling_resistance_coefficient=0.0,
        friction_coefficient=float(rng.uniform(0.7, 1.0)),
        max_torque=max_torque,
        max_motor_speed=max_speed,
        com_pitch_offset=delta,
    )
    return ZooRobot(name, params, width, (depth, body_width, height))


def holding_lean(params: RobotParams, force: float) -> float:
    r"""Return the lean in [rad] that holds a force at the top of the body at rest.

    A horizontal force F at the top of the body (2L along it from the axle, at height
    R + 2L cos φ) is held when its moment about the wheels' contact line equals the
    body's gravity couple: $F (R + 2L\cos\phi) = m_b g L \sin\phi$, solved as
    $r \sin(\phi - \alpha) = F R$ with $r = L\sqrt{(m_b g)^2 + (2F)^2}$ and
    $\alpha = \operatorname{atan2}(2F, m_b g)$. The lean is into the force (its sign
    is not returned: the magnitude for |F|). The CoM pitch offset is left out.

    Args:
        params: The robot (m_b in [kg], L and R in [m], g in [m/s²]).
        force: The force's magnitude F in [N].

    Returns:
        The lean φ in [0, π/2) in [rad], or inf if no lean below π/2 holds it
        (F R >= m_b g L).
    """
    p = params
    force = abs(float(force))
    weight = p.body_mass * p.gravity
    if force * p.wheel_radius >= weight * p.axle_to_com:  # not even lying flat
        return math.inf
    radius = p.axle_to_com * math.hypot(weight, 2.0 * force)
    return math.atan2(2.0 * force, weight) + math.asin(force * p.wheel_radius / radius)


def steady_push_lean(params: RobotParams) -> float:
    """Return the lean in [rad] that holds the robot's scaled constant push.

    By [`holding_lean`][twip.zoo.holding_lean]; the push is
    [`STEADY_PUSH_FORCE`][twip.zoo.STEADY_PUSH_FORCE] × the robot's ``push_force_scale``
    ([`default_tuning`][twip.tuning.default_tuning]).
    """
    return holding_lean(params, STEADY_PUSH_FORCE * default_tuning(params).push_force_scale)


def can_hold_the_steady_push(params: RobotParams) -> bool:
    """Return whether the robot holds its scaled constant push within the family's lean.

    True when [`steady_push_lean`][twip.zoo.steady_push_lean] is at most
    [`HOLDING_LEAN_FRACTION`][twip.zoo.HOLDING_LEAN_FRACTION] × the fall limit.
    """
    return steady_push_lean(params) <= HOLDING_LEAN_FRACTION * FALL_PITCH


def body_floor_leans(robot: ZooRobot) -> tuple[float, float]:
    r"""Return the body's pitch in [rad] at which its box meets the floor: (forward, back).

    The box (``robot.body_size``) is axis-aligned with the body frame and centred on the
    CoM, at L from the axle along the CoM line (at the CoM pitch offset δ from the body's
    z axis); it pitches with the body about the axle, at height R. A bottom corner at
    $(x, z)$ in the body frame (x forward, z along the upright body, from the axle) is
    at height $R + z\cos\phi - x\sin\phi$ at the body pitch φ: it meets the floor at
    $\phi = \arccos(-R/r) - \operatorname{atan2}(x, z)$ with $r = \sqrt{x^2 + z^2}$
    (never if $r \le R$), for the front corner leaning forward and the rear one (x
    mirrored) leaning back. A lean past it lifts the wheels off the floor.

    Args:
        robot: The generated robot (its box and its R, L, δ in [m] and [rad]).

    Returns:
        The magnitudes of the forward and the backward body pitch in [rad], each inf if
        no bottom corner meets the floor that way before π/2.
    """
    p = robot.params
    depth, _, height = robot.body_size
    x_com = p.axle_to_com * math.sin(p.com_pitch_offset)
    z = p.axle_to_com * math.cos(p.com_pitch_offset) - 0.5 * height
    leans = []
    for x in (x_com + 0.5 * depth, -(x_com - 0.5 * depth)):  # front forward, rear back
        r = math.hypot(x, z)
        lean = math.acos(-p.wheel_radius / r) - math.atan2(x, z) if r > p.wheel_radius else math.inf
        leans.append(lean if 0.0 < lean < 0.5 * math.pi else math.inf)
    return leans[0], leans[1]


def body_floor_lean(robot: ZooRobot) -> float:
    """Return the smallest body pitch in [rad], either way, at which the box meets the floor.

    The smaller of [`body_floor_leans`][twip.zoo.body_floor_leans]; inf if neither.
    """
    return min(body_floor_leans(robot))


def is_feasible(robot: ZooRobot) -> bool:
    """Return whether a generated robot can do the station-keeping task at all.

    It must hold its scaled constant push within the family's lean
    ([`can_hold_the_steady_push`][twip.zoo.can_hold_the_steady_push]), and the body
    pitch that holds it must be at most
    [`HOLDING_LEAN_FRACTION`][twip.zoo.HOLDING_LEAN_FRACTION] of the pitch at which its
    box meets the floor leaning that way ([`body_floor_leans`][twip.zoo.body_floor_leans]):
    the same margin as against the fall limit, for the recoveries above the held lean.
    The scenario's constant push is forward, so the robot holds it leaning back: its CoM
    line at −hold ([`steady_push_lean`][twip.zoo.steady_push_lean]), its body frame at
    −(hold + δ) (δ the CoM pitch offset), against the rear corner.
    """
    hold = steady_push_lean(robot.params)
    body_pitch = abs(hold + robot.params.com_pitch_offset)
    return (hold <= HOLDING_LEAN_FRACTION * FALL_PITCH
            and body_pitch <= HOLDING_LEAN_FRACTION * body_floor_leans(robot)[1])


def generate_family(count: int = FAMILY_SIZE, seed: int = 0, *,
                    feasible_only: bool = True) -> list[ZooRobot]:
    """Return ``count`` robots drawn from ``seed`` (the same robots for the same seed).

    Robot i is the i-th draw of one generator seeded by ``seed``; with
    ``feasible_only`` (the family of the zoo) a draw that cannot do the task
    ([`is_feasible`][twip.zoo.is_feasible]: hold the constant push, its body clear of the
    floor at that lean) is replaced by a
    draw from a generator of its own, seeded by ``(seed, i, attempt)``, so that every
    other robot is the same as without the condition.

    Raises:
        ParameterError: If ``count`` is not an integer >= 1 or ``seed`` not >= 0, or
            (with ``feasible_only``) a robot of ``seed`` is not feasible within
            [`MAX_DRAWS`][twip.zoo.MAX_DRAWS] draws.
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ParameterError("count", count, "an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError("seed", seed, "an integer >= 0")
    rng = np.random.default_rng(seed)
    family = []
    for index in range(count):
        name = f"zoo-{index:02d}"
        robot = generate_robot(rng, name)  # always drawn: the shared stream advances
        attempt = 0
        while feasible_only and not is_feasible(robot):
            attempt += 1
            if attempt >= MAX_DRAWS:
                raise ParameterError("seed", seed, f"a seed whose {name} is feasible (is_feasible) "
                                     f"within {MAX_DRAWS} draws")
            own = np.random.default_rng([seed, index, attempt])
            robot = dataclasses.replace(generate_robot(own, name), redraws=attempt)
        family.append(robot)
    return family


@dataclass(frozen=True)
class PublicModel:
    """A public robot model loaded from an installed package.

    Attributes:
        name: Short name in the zoo table.
        package: Distribution on the package index that ships the model.
        module: Module to import, and ``attribute``, the path of the model file in it.
        attribute: Name of the module's attribute holding the model file's path.
        license: The model's license, as the package states it.
        options: Keyword arguments of the import (wheels, posture, ...).
        balancer: The robot's own open-source balancer, ``"module:factory"`` (a
            factory of a [`Controller`][twip.control.Controller] from the robot's
            [`RobotParams`][twip.params.RobotParams]), or empty.
    """

    name: str
    package: str
    module: str
    attribute: str
    license: str
    options: tuple[tuple[str, Any], ...] = ()
    balancer: str = ""

    def path(self) -> Path | None:
        """Return the model file's path, or None if the package is not installed."""
        try:
            module = importlib.import_module(self.module)
        except ImportError:
            return None
        return Path(getattr(module, self.attribute))


#: Public wheeled robots loaded from the package index (legs locked at the zero posture).
#: upkie and cookie run upkie's own balancer beside twip (``twip.zoo_upkie``: the
#: ``upkie`` package, whose ``cookie`` extra is cookie's).
PUBLIC_MODELS: tuple[PublicModel, ...] = (
    PublicModel("upkie", "upkie_description", "upkie_description", "URDF_PATH", "Apache-2.0",
                balancer="twip.zoo_upkie:UpkieBalancer"),
    PublicModel("cookie", "cookie_description", "cookie_description", "URDF_PATH",
                "Apache-2.0", balancer="twip.zoo_upkie:UpkieBalancer"),
)


def load_balancer(path: str) -> Any:
    """Return the factory ``"module:name"`` names, or None if its package is missing."""
    module, _, name = path.partition(":")
    try:
        found = getattr(importlib.import_module(module), name)
        if getattr(found, "requires", ""):  # the balancer's own package
            importlib.import_module(found.requires)
    except ImportError:
        return None
    return found


def zoo_entries(count: int = FAMILY_SIZE, seed: int = 0, directory: str | Path = ".",
                models: Sequence[str | Path | tuple[str | Path, dict[str, Any]]] = ()
                ) -> list[tuple[str, Path, dict[str, Any]]]:
    """Return (name, model file, import options) of every zoo robot available here.

    The generated family is written into ``directory``; the installed public models
    and the given model files follow (a path, or a (path, import options) pair).
    """
    out: list[tuple[str, Path, dict[str, Any]]] = []
    for robot in generate_family(count, seed):
        out.append((robot.name, robot.write(directory),
                    {"max_motor_speed": robot.max_motor_speed}))
    for model in PUBLIC_MODELS:
        found = model.path()
        if found is not None:
            out.append((model.name, found, dict(model.options)))
    for extra in models:
        given, options = (extra if isinstance(extra, tuple) else (extra, {}))
        out.append((Path(given).stem, Path(given), dict(options)))
    return out
