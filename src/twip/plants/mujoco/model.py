r"""MJCF assembly of the MuJoCo plant: `build_mjcf`, its contact defaults and cameras.

Model (all in the paper's conventions, Section II):

* **Body**: a free joint whose frame origin is the axle midpoint, with x forward,
  y left (along the axle) and z along the body's long axis; mass $m_b$ at
  $(0, 0, L)$ with principal inertia $(I_{xx}, I_{yy}, I_{zz})$.
* **Wheels**: hinge joints about the body's y axis at $y = \mp W/2$ (right,
  left); mass $m_w$, inertia $I_{wd}$ about a diameter and $I_w$
  about the axle. Each hinge's damping is the motor friction $b$: it acts on the
  hinge speed $\dot\theta_j - \dot\phi$, $-b(\dot\theta_j - \dot\phi)$ on
  the wheel and $+b(\dot\theta_j - \dot\phi)$ on the body, as in eq. (2).
* **Motors**: a motor actuator on each hinge with gear −1, so that the control is the
  paper's $\tau_j$ on the body (the hinge's positive torque acts on the child,
  the wheel; the wheel receives $-\tau_j$).
* **Contact**: each wheel touches the ground through a sphere of radius R (hidden; a
  cylinder is drawn). A sphere–plane contact is a single point straight below the
  wheel centre, so the rolling radius is R and the robot turns on the spot freely
  (no torsional friction), as the paper's point contacts; a cylinder's line contact
  would drag when the robot yaws. Sliding friction $\mu_s$ on a pyramidal cone.
  A stiff contact: time constant 1 ms (``solref``; MuJoCo's default is 20 ms) with
  MuJoCo's default impedance (``solimp`` d = 0.9), so that a wheel sinks 0.7 µm at
  rest; MuJoCo's no-slip solver makes static friction hard (no creep). The plant
  converges to the rolling model as the time constant goes to zero: the open-loop
  difference from [`TWIPPlant`][twip.simulation.TWIPPlant] is proportional to it (see
  ``benchmarks/compare_plants_openloop.py``). A wheel that *slides* hops: MuJoCo's soft
  contact lifts a sliding body, more the faster it slides (a sphere sliding at 1 m/s on
  this contact rises 0.33 mm, at 5 m/s 8.4 mm; the cone type, the no-slip iterations,
  ``solimp`` and time constants of 1–20 ms leave it), so the normal force chatters while
  a wheel slips; its impulse, and so the motion, stays right (a spinning sphere set down
  ends rolling at the speed friction gives).

The names of the MJCF elements are the constants below
([`BODY_NAME`][twip.plants.mujoco.model.BODY_NAME], ...).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from twip.params import RobotParams
from twip.plants.mujoco.ground import gravity_vector

FloatArray = NDArray[np.float64]

#: Integrators accepted by [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant] (MuJoCo's names).
INTEGRATORS: tuple[str, ...] = ("RK4", "Euler", "implicit", "implicitfast")
#: Shortest contact time constant in [s] of the default ``solref``: 1 ms (MuJoCo's default
#: is 20 ms), or two timesteps if longer (MuJoCo's own stability floor).
MIN_TIME_CONSTANT: float = 0.001
#: Default contact ``solimp`` (d_min, d_max, width in [m], midpoint, power): MuJoCo's
#: default impedance. Closer to 1 is *not* better here: the soft contact's rest
#: penetration, ∝ (1 − d)/d × load, must dominate its offset by the velocity-product
#: terms MuJoCo leaves out of the constraint (∝ W/2·φ̇ψ̇ for a wheel of a falling,
#: turning robot), or the less loaded wheel chatters off the floor.
DEFAULT_SOLIMP: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
#: Default iterations of MuJoCo's no-slip solver, which makes static friction hard: the
#: soft friction would otherwise creep at ~1e-4 m/s under the wheels' tangential forces.
DEFAULT_NOSLIP_ITERATIONS: int = 10
#: Names of the MJCF elements, for users of `MujocoPlant.model`.
BODY_NAME: str = "body"
WHEEL_NAMES: tuple[str, str] = ("right_wheel", "left_wheel")
HINGE_NAMES: tuple[str, str] = ("right_hinge", "left_hinge")
CONTACT_GEOM_NAMES: tuple[str, str] = ("right_contact", "left_contact")
FLOOR_NAME: str = "floor"
CAMERA_NAME: str = "track"
SIDE_CAMERA_NAME: str = "side"
#: Visual wheel thickness in [m] (the contact is a sphere and does not depend on it).
WHEEL_THICKNESS: float = 0.04

_UP: FloatArray = np.array([0.0, 0.0, 1.0])


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def default_solref(timestep: float) -> tuple[float, float]:
    """Return the default contact ``solref`` for ``timestep`` in [s].

    A critically damped contact with the time constant
    [`MIN_TIME_CONSTANT`][twip.plants.mujoco.model.MIN_TIME_CONSTANT], or two
    timesteps if that is longer (MuJoCo softens any shorter one to that).
    """
    return (max(MIN_TIME_CONSTANT, 2.0 * timestep), 1.0)


def _camera(name: str, azimuth: float, elevation: float, distance: float, height: float) -> str:
    """Return a camera that follows the robot's CoM without turning with it.

    Args:
        name: Camera name.
        azimuth: Angle in [deg] from the robot's right side (−y) towards its front (+x).
        elevation: Angle in [deg] above the horizontal.
        distance: Distance in [m] to the point looked at.
        height: Height in [m] above the axle of the point looked at.
    """
    az, el = math.radians(azimuth), math.radians(elevation)
    back = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
    position = np.array([0.0, 0.0, height]) + distance * back
    right = np.cross(_UP, back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return (
        f'<camera name="{name}" mode="trackcom" pos="{_fmt(*position)}" '
        f'xyaxes="{_fmt(*right, *up)}"/>'
    )


def build_mjcf(
    params: RobotParams,
    *,
    timestep: float = 0.0005,
    integrator: str = "RK4",
    solref: Sequence[float] | None = None,
    solimp: Sequence[float] = DEFAULT_SOLIMP,
    noslip_iterations: int = DEFAULT_NOSLIP_ITERATIONS,
    saturate: bool = True,
    incline: float = 0.0,
    slope: str = "floor",
) -> str:
    """Return the MJCF (MuJoCo XML) text of the robot on its floor.

    The file can be opened on its own, e.g. ``python -m mujoco.viewer --mjcf=robot.xml``.

    Args:
        params: Robot parameters.
        timestep: Integration timestep in [s].
        integrator: One of [`INTEGRATORS`][twip.plants.mujoco.model.INTEGRATORS].
        solref: Contact ``solref``: time constant in [s] and damping ratio; None for
            [`default_solref`][twip.plants.mujoco.model.default_solref].
        solimp: Contact ``solimp``: d_min, d_max, width in [m], midpoint, power.
        noslip_iterations: Iterations of MuJoCo's no-slip solver (0 disables it).
        saturate: Give the motors a control range of ``±params.max_torque``.
        incline: Slope of the floor in [rad], rising along +x.
        slope: ``"floor"``: the floor geom is tilted under vertical gravity;
            ``"gravity"``: the floor is flat and gravity is tilted in its frame (see
            [`twip.plants.mujoco.ground`][twip.plants.mujoco.ground]).
    """
    if solref is None:
        solref = default_solref(timestep)
    p = params
    tilted_floor = slope == "floor" and incline != 0.0
    gravity = _fmt(*((0.0, 0.0, -p.gravity) if tilted_floor
                     else gravity_vector(p.gravity, incline)))
    floor_tilt = f' euler="0 {-incline!r} 0"' if tilted_floor else ""
    R, W, L = p.wheel_radius, p.wheel_distance, p.axle_to_com
    mu = p.friction_coefficient
    contact = f'friction="{_fmt(mu, 0.0, 0.0)}" solref="{_fmt(*solref)}" solimp="{_fmt(*solimp)}"'
    half_thick = WHEEL_THICKNESS / 2.0
    body_half = (0.07, max(0.5 * W - WHEEL_THICKNESS - 0.01, 0.02), L)
    # axle along the wheel's y axis: I_wd about the two diameters, I_w about the axle
    wheel_inertia = _fmt(p.wheel_diametral_inertia, p.wheel_inertia, p.wheel_diametral_inertia)
    wheels = []
    for name, hinge, geom, side in zip(
        WHEEL_NAMES, HINGE_NAMES, CONTACT_GEOM_NAMES, (-1.0, 1.0), strict=True
    ):
        outer = side * 0.5 * WHEEL_THICKNESS  # the wheel's outer face
        wheels.append(
            f"""
      <body name="{name}" pos="{_fmt(0.0, side * W / 2.0, 0.0)}">
        <joint name="{hinge}" type="hinge" axis="0 1 0" damping="{p.motor_viscous_friction!r}"/>
        <inertial pos="0 0 0" mass="{p.wheel_mass!r}" diaginertia="{wheel_inertia}"/>
        <geom name="{geom}" type="sphere" size="{R!r}" {contact}
              contype="1" conaffinity="1" group="3" rgba="0.9 0.5 0.1 0.3"/>
        <geom type="cylinder" size="{_fmt(R, half_thick)}" zaxis="0 1 0" material="tire"
              contype="0" conaffinity="0" mass="0"/>
        <geom type="cylinder" size="{_fmt(0.35 * R, half_thick + 0.002)}" zaxis="0 1 0"
              material="hub" contype="0" conaffinity="0" mass="0"/>
        <geom type="box" size="{_fmt(0.85 * R, 0.004, 0.012)}" pos="{_fmt(0.0, outer, 0.0)}"
              material="hub" contype="0" conaffinity="0" mass="0"/>
        <geom type="box" size="{_fmt(0.012, 0.004, 0.85 * R)}" pos="{_fmt(0.0, outer, 0.0)}"
              material="hub" contype="0" conaffinity="0" mass="0"/>
      </body>"""
        )
    ctrl = (
        f'ctrlrange="{_fmt(-p.max_torque, p.max_torque)}" ctrllimited="true"'
        if saturate
        else 'ctrllimited="false"'
    )
    return f"""<mujoco model="twip">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="{integrator}" gravity="{gravity}"
          noslip_iterations="{int(noslip_iterations)}"/>
  <visual>
    <global offwidth="1920" offheight="1088"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.82 0.84 0.86" rgb2="0.62 0.65 0.68"/>
    <texture name="sky" type="skybox" builtin="gradient" width="512" height="512"
             rgb1="0.55 0.70 0.90" rgb2="0.95 0.97 1.0"/>
    <material name="floor" texture="grid" texrepeat="2 2" texuniform="true"/>
    <material name="body" rgba="0.20 0.40 0.75 1"/>
    <material name="front" rgba="0.90 0.25 0.20 1"/>
    <material name="tire" rgba="0.12 0.12 0.12 1"/>
    <material name="hub" rgba="0.85 0.75 0.20 1"/>
    <material name="axle" rgba="0.5 0.5 0.5 1"/>
  </asset>
  <worldbody>
    <geom name="{FLOOR_NAME}" type="plane" size="0 0 0.5" material="floor"{floor_tilt} {contact}
          contype="1" conaffinity="1"/>
    <body name="{BODY_NAME}" pos="{_fmt(0.0, 0.0, R)}">
      <freejoint name="root"/>
      <inertial pos="{_fmt(0.0, 0.0, L)}" mass="{p.body_mass!r}"
                diaginertia="{_fmt(p.body_inertia_xx, p.body_inertia_yy, p.body_inertia_zz)}"/>
      {_camera(CAMERA_NAME, 35.0, 15.0, 2.5, 0.45 * L)}
      {_camera(SIDE_CAMERA_NAME, 0.0, 10.0, 2.5, 0.45 * L)}
      <light name="fill" mode="trackcom" directional="true" pos="0 0 5" dir="0.2 0.3 -1"
             diffuse="0.45 0.45 0.45" castshadow="false"/>
      <light name="sun" mode="trackcom" pos="0.8 -0.8 5" dir="-0.16 0.16 -1" cutoff="60"
             exponent="0" castshadow="true" diffuse="0.35 0.35 0.35"/>
      <geom name="body_box" type="box" size="{_fmt(*body_half)}" pos="{_fmt(0.0, 0.0, L)}"
            material="body" contype="1" conaffinity="1" mass="0"/>
      <geom type="box" size="{_fmt(0.01, 0.6 * body_half[1], 0.08 * L)}"
            pos="{_fmt(body_half[0] + 0.01, 0.0, 1.7 * L)}" material="front"
            contype="0" conaffinity="0" mass="0"/>
      <geom type="cylinder" fromto="{_fmt(0.0, -W / 2.0, 0.0, 0.0, W / 2.0, 0.0)}" size="0.015"
            material="axle" contype="0" conaffinity="0" mass="0"/>{"".join(wheels)}
    </body>
  </worldbody>
  <actuator>
    <motor name="right_motor" joint="{HINGE_NAMES[0]}" gear="-1" {ctrl}/>
    <motor name="left_motor" joint="{HINGE_NAMES[1]}" gear="-1" {ctrl}/>
  </actuator>
</mujoco>
"""
