r"""The MuJoCo plant: the robot as a rigid multibody with soft wheel–ground contacts.

:class:`MujocoPlant` implements the :class:`twip.simulation.Plant` protocol on a MuJoCo
model generated from :class:`twip.params.RobotParams` by :func:`build_mjcf`. Unlike the
built-in :class:`twip.simulation.TWIPPlant`, nothing here assumes rolling without
slipping: the wheels touch the ground through frictional contacts, so the plant can
slip, lift a wheel and fall over, and it reports the contact forces and slip speeds
it actually sees.

Model (all in the paper's conventions, Section II):

* **Body**: a free joint whose frame origin is the axle midpoint, with x forward,
  y left (along the axle) and z along the body's long axis; mass :math:`m_b` at
  :math:`(0, 0, L)` with principal inertia :math:`(I_{xx}, I_{yy}, I_{zz})`.
* **Wheels**: hinge joints about the body's y axis at :math:`y = \mp W/2` (right,
  left); mass :math:`m_w`, inertia :math:`I_{wd}` about a diameter and :math:`I_w`
  about the axle. Each hinge's damping is the motor friction :math:`b`: it acts on the
  hinge speed :math:`\dot\theta_j - \dot\phi`, :math:`-b(\dot\theta_j - \dot\phi)` on
  the wheel and :math:`+b(\dot\theta_j - \dot\phi)` on the body, as in eq. (2).
* **Motors**: a motor actuator on each hinge with gear −1, so that the control is the
  paper's :math:`\tau_j` on the body (the hinge's positive torque acts on the child,
  the wheel; the wheel receives :math:`-\tau_j`).
* **Contact**: each wheel touches the ground through a sphere of radius R (hidden; a
  cylinder is drawn). A sphere–plane contact is a single point straight below the
  wheel centre, so the rolling radius is R and the robot turns on the spot freely
  (no torsional friction), as the paper's point contacts; a cylinder's line contact
  would drag when the robot yaws. Sliding friction :math:`\mu_s` on a pyramidal cone.
  A stiff contact: time constant 1 ms (``solref``; MuJoCo's default is 20 ms) with
  MuJoCo's default impedance (``solimp`` d = 0.9), so that a wheel sinks 0.7 µm at
  rest; MuJoCo's no-slip solver makes static friction hard (no creep). The plant
  converges to the rolling model as the time constant goes to zero: the open-loop
  difference from :class:`~twip.simulation.TWIPPlant` is proportional to it (see
  ``benchmarks/compare_plants_openloop.py``).
* **Integration**: RK4 at 0.5 ms by default (MuJoCo's default Euler is first order).
  Torques are held constant over a step (zero-order hold) and every push start and
  end falls on a substep boundary: each interval between two such times is cut into
  equal substeps no longer than ``timestep``.

Observation: pitch φ is the rotation of the body about the axle, yaw ψ the heading of
the axle (the body orientation is :math:`R_z(\psi) R_x(\rho) R_y(\phi)`, with a roll ρ
that the soft contacts keep ~0); θ_j = φ + hinge angle; x, y the axle midpoint. The
ground forces are the wheels' contact forces resolved in the heading frame, and the
slip is the speed of the wheel's material point at the contact.

Rendering: :meth:`MujocoPlant.record` attaches a :class:`VideoRecorder` that renders
frames offscreen at a chosen rate while the plant steps; :func:`save_video` writes them
as MP4 (imageio with imageio-ffmpeg) or GIF (Pillow). Offscreen rendering needs an
OpenGL backend: without a display, this module selects EGL (``MUJOCO_GL=egl``) unless
``MUJOCO_GL`` is already set. MuJoCo reads the variable when it is first imported, so
a program that imports ``mujoco`` itself before this module must set it. On Debian,
EGL needs ``libegl1 libegl-mesa0 libgl1-mesa-dri``.

This is the only module of twip that imports MuJoCo.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

if (
    "MUJOCO_GL" not in os.environ
    and sys.platform.startswith("linux")
    and not os.environ.get("DISPLAY")
    and not os.environ.get("WAYLAND_DISPLAY")
):
    # Headless Linux: MuJoCo's default (GLFW) needs a display; EGL renders offscreen.
    # MuJoCo reads this variable when it is first imported.
    os.environ["MUJOCO_GL"] = "egl"

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        'twip.plants.mujoco needs MuJoCo, which is not installed: pip install "twip-mpc[mujoco]"'
    ) from exc

from twip.disturbances import Push, breakpoints, push_rows
from twip.exceptions import ParameterError, ShapeError, TwipError
from twip.model import STATE_SIZE, GroundForces, State
from twip.params import RobotParams
from twip.simulation import IntegrationError, Observation, check_state

FloatArray = NDArray[np.float64]

#: Integrators accepted by :class:`MujocoPlant` (MuJoCo's names).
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
#: Names of the MJCF elements, for users of :attr:`MujocoPlant.model`.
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


class RenderError(TwipError, RuntimeError):
    """Offscreen rendering is unavailable (no OpenGL backend) or failed."""


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def default_solref(timestep: float) -> tuple[float, float]:
    """Return the default contact ``solref`` for ``timestep`` in [s].

    A critically damped contact with the time constant :data:`MIN_TIME_CONSTANT`, or two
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
) -> str:
    """Return the MJCF (MuJoCo XML) text of the robot on a flat floor.

    The file can be opened on its own, e.g. ``python -m mujoco.viewer --mjcf=robot.xml``.

    Args:
        params: Robot parameters.
        timestep: Integration timestep in [s].
        integrator: One of :data:`INTEGRATORS`.
        solref: Contact ``solref``: time constant in [s] and damping ratio; None for
            :func:`default_solref`.
        solimp: Contact ``solimp``: d_min, d_max, width in [m], midpoint, power.
        noslip_iterations: Iterations of MuJoCo's no-slip solver (0 disables it).
        saturate: Give the motors a control range of ``±params.max_torque``.
    """
    if solref is None:
        solref = default_solref(timestep)
    p = params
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
  <option timestep="{timestep!r}" integrator="{integrator}" gravity="{_fmt(0.0, 0.0, -p.gravity)}"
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
    <geom name="{FLOOR_NAME}" type="plane" size="0 0 0.5" material="floor" {contact}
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


def _wrap(angle: float) -> float:
    """Return ``angle`` in [rad] wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class MujocoPlant:
    """The robot simulated by MuJoCo, behind the :class:`twip.simulation.Plant` protocol.

    Args:
        params: Robot parameters (the defaults if None).
        timestep: Largest integration substep in [s]; a step of the plant is cut into
            equal substeps no longer than this, with push edges on substep boundaries.
        integrator: MuJoCo integrator, one of :data:`INTEGRATORS`; RK4 by default.
        solref: Contact ``solref`` (time constant in [s], damping ratio); None for
            :func:`default_solref` (1 ms at the default timestep). A time constant
            must be at least ``2 * timestep`` (MuJoCo would soften it silently).
        solimp: Contact ``solimp`` (d_min, d_max, width in [m], midpoint, power).
        noslip_iterations: Iterations of MuJoCo's no-slip solver, which removes the
            creep of the soft friction (the wheels still slide once the friction cone
            is exceeded); 0 disables it.
        saturate: Clip torques to ``±params.max_torque`` as a real motor would.

    Attributes:
        params: Robot parameters.
        xml: The MJCF text of the model (see :func:`build_mjcf`).
        model: The ``mujoco.MjModel``.
        data: The ``mujoco.MjData`` (read it, but change the state through :meth:`reset`).
        static_sink: Depth in [m] the wheels sink into the floor at rest upright; the
            plant is reset at that depth so that it starts in equilibrium.
        recorder: The attached :class:`VideoRecorder`, or None.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        timestep: float = 0.0005,
        integrator: str = "RK4",
        solref: Sequence[float] | None = None,
        solimp: Sequence[float] = DEFAULT_SOLIMP,
        noslip_iterations: int = DEFAULT_NOSLIP_ITERATIONS,
        saturate: bool = True,
    ) -> None:
        self.params = params if params is not None else RobotParams()
        if isinstance(timestep, bool) or not (
            isinstance(timestep, (int, float)) and math.isfinite(timestep) and timestep > 0
        ):
            raise ParameterError("timestep", timestep, "a substep > 0 s (0.0005 s recommended)")
        if integrator not in INTEGRATORS:
            raise ParameterError("integrator", integrator, f"one of {', '.join(INTEGRATORS)}")
        if (
            isinstance(noslip_iterations, bool)
            or not isinstance(noslip_iterations, int)
            or (noslip_iterations < 0)
        ):
            raise ParameterError("noslip_iterations", noslip_iterations, "an integer >= 0")
        solref = tuple(float(v) for v in (default_solref(timestep) if solref is None else solref))
        solimp = tuple(float(v) for v in solimp)
        if len(solref) != 2 or not all(math.isfinite(v) for v in solref):
            raise ParameterError("solref", solref, "2 finite numbers (time constant [s], ratio)")
        if solref[0] > 0 and solref[0] < 2.0 * timestep:
            raise ParameterError(
                "solref",
                solref,
                f"a contact time constant >= 2 × timestep = {2.0 * timestep:g} s "
                "(MuJoCo would silently soften it); lower the timestep or raise solref[0]",
            )
        if len(solimp) not in (3, 5) or not all(math.isfinite(v) for v in solimp):
            raise ParameterError("solimp", solimp, "3 or 5 finite numbers")
        self.timestep = float(timestep)
        self.integrator = integrator
        self.saturate = saturate
        self.xml = build_mjcf(
            self.params,
            timestep=self.timestep,
            integrator=integrator,
            solref=solref,
            solimp=solimp,
            noslip_iterations=noslip_iterations,
            saturate=saturate,
        )
        self.solref = solref
        self.solimp = solimp
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, BODY_NAME)
        self._wheels = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in WHEEL_NAMES]
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in HINGE_NAMES]
        self._hinge_qpos = [int(m.jnt_qposadr[j]) for j in joints]
        self._hinge_dof = [int(m.jnt_dofadr[j]) for j in joints]
        self._contact_geoms = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in CONTACT_GEOM_NAMES
        ]
        self._floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_NAME)
        self._jacp = np.zeros((3, m.nv))
        self._force6 = np.zeros(6)
        self._time = 0.0
        self._phi = 0.0
        self._psi = 0.0
        self._applied = np.zeros(2)
        self.recorder: VideoRecorder | None = None
        self.static_sink = self._find_static_sink()
        self.reset(np.zeros(STATE_SIZE))

    # --- protocol -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Current plant time in [s]."""
        return self._time

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Put the plant in ``state`` (9,) at ``time`` in [s] and observe it.

        The wheels roll without slipping in the state set (the axle moves at
        v = R(θ̇_r + θ̇_l)/2, turning at ψ̇ = R(θ̇_r − θ̇_l)/W) and sink
        :attr:`static_sink` into the floor.

        Raises:
            ShapeError: If ``state`` is not a finite (9,) array.
        """
        state = check_state(state)
        self._time = float(time)
        self._applied = np.zeros(2)
        self._set_state(state, self.static_sink)
        self.data.ctrl[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        if self.recorder is not None:
            self.recorder.restart(self._time)
        return self.observe()

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Simulate ``duration`` in [s] with torques ``tau`` in [N·m] held constant.

        Args:
            tau: Motor torques ``[τ_r, τ_l]`` on the body in [N·m].
            duration: Step length in [s].
            pushes: Pushes on the body; each one acts over exactly its window.

        Raises:
            ShapeError: If ``tau`` is not two finite numbers.
            ParameterError: If ``duration`` is not positive.
            IntegrationError: If MuJoCo's integration diverged.
        """
        torque = np.array(tau, dtype=np.float64)
        if torque.shape != (2,) or not np.all(np.isfinite(torque)):
            raise ShapeError(f"torques {torque!r}: expected 2 finite numbers [tau_r, tau_l] in N·m")
        if not duration > 0:
            raise ParameterError("duration", duration, "a step duration > 0 s")
        if self.saturate:
            torque = np.clip(torque, -self.params.max_torque, self.params.max_torque)
        m, d = self.model, self.data
        d.ctrl[:] = torque
        warnings_before = self._instability_warnings()
        t0, t1 = self._time, self._time + float(duration)
        edges = breakpoints(pushes, t0, t1)
        for a, b in itertools.pairwise(edges):
            rows = push_rows(pushes, 0.5 * (a + b))
            count = max(1, math.ceil((b - a) / self.timestep - 1e-9))
            m.opt.timestep = (b - a) / count
            if len(rows) == 0 and self.recorder is None:
                d.xfrc_applied[:] = 0.0
                mujoco.mj_step(m, d, nstep=count)
            else:
                for k in range(count):
                    self._apply_pushes(rows)
                    mujoco.mj_step(m, d)
                    if self.recorder is not None:
                        self.recorder.update(a + (k + 1) * (b - a) / count)
        m.opt.timestep = self.timestep
        # on bad accelerations MuJoCo warns and resets the data (which also rewinds d.time)
        warned = self._instability_warnings() > warnings_before
        if warned or abs(d.time - t1) > 1e-6 or not np.all(np.isfinite(d.qvel)):
            raise IntegrationError(
                f"MuJoCo's integration diverged on [{t0}, {t1}] s (bad positions, velocities or "
                "accelerations; MuJoCo reset the data): lower the timestep or soften the "
                "contact (solref)"
            )
        self._time = t1
        d.time = t1
        self._applied = torque
        # observe under the pushes that act from t1 on, as TWIPPlant does
        self._apply_pushes(push_rows(pushes, t1))
        warmstart = d.qacc_warmstart.copy()
        mujoco.mj_forward(m, d)
        d.qacc_warmstart[:] = warmstart
        return self.observe()

    def observe(self) -> Observation:
        """Return the current observation in the paper's conventions."""
        state, heading = self._read_state()
        return Observation(
            time=self._time,
            state=state,
            ground=self._ground_forces(heading),
            slip=self._slip_speeds(),
            applied_torque=self._applied.copy(),
        )

    # --- rendering --------------------------------------------------------------------------
    def record(
        self,
        fps: float = 30.0,
        width: int = 640,
        height: int = 480,
        camera: str = CAMERA_NAME,
        shadows: bool = True,
    ) -> VideoRecorder:
        """Attach and return a :class:`VideoRecorder` that renders while the plant steps.

        Args:
            fps: Frames per second of simulated time, in [Hz].
            width: Image width in pixels (16 to 1920).
            height: Image height in pixels (16 to 1088).
            camera: Name of an MJCF camera. Both follow the robot's CoM but keep their
                world direction (they do not turn with ψ): ``"track"`` looks from the
                front right of a robot heading along +x, ``"side"`` from its right (−y).
            shadows: Render shadows (about twice the time with software OpenGL).

        Raises:
            RenderError: If no OpenGL backend is available.
        """
        self.stop_recording()
        self.recorder = VideoRecorder(
            self, fps=fps, width=width, height=height, camera=camera, shadows=shadows
        )
        return self.recorder

    def stop_recording(self) -> VideoRecorder | None:
        """Detach the recorder, free its OpenGL context and return it (with its frames)."""
        recorder, self.recorder = self.recorder, None
        if recorder is not None:
            recorder.close()
        return recorder

    def render(
        self,
        width: int = 640,
        height: int = 480,
        camera: str = CAMERA_NAME,
        shadows: bool = True,
    ) -> NDArray[np.uint8]:
        """Return one image (height, width, 3) of ``uint8`` of the current state.

        Arguments as in :meth:`record`.

        Raises:
            RenderError: If no OpenGL backend is available.
        """
        renderer = _make_renderer(self.model, width, height, camera, shadows)
        try:
            renderer.update_scene(self.data, camera=camera)
            return renderer.render().copy()
        finally:
            renderer.close()

    # --- internals -------------------------------------------------------------------------
    def _instability_warnings(self) -> int:
        """Return how many times MuJoCo found bad positions, velocities or accelerations."""
        warning = self.data.warning
        return sum(
            int(warning[kind].number)
            for kind in (
                mujoco.mjtWarning.mjWARN_BADQPOS,
                mujoco.mjtWarning.mjWARN_BADQVEL,
                mujoco.mjtWarning.mjWARN_BADQACC,
            )
        )

    def _set_state(self, state: FloatArray, sink: float) -> None:
        """Write ``state`` into ``data.qpos``/``qvel`` (without mj_forward)."""
        p, d = self.params, self.data
        R, W = p.wheel_radius, p.wheel_distance
        psi, phi = float(state[State.PSI]), float(state[State.PHI])
        dphi = float(state[State.DPHI])
        dtheta = state[[State.DTHETA_R, State.DTHETA_L]]
        theta = state[[State.THETA_R, State.THETA_L]]
        v = 0.5 * R * float(dtheta[0] + dtheta[1])
        yaw_rate = R / W * float(dtheta[0] - dtheta[1])
        quat = np.array([math.cos(psi / 2.0), 0.0, 0.0, math.sin(psi / 2.0)])
        pitch = np.array([math.cos(phi / 2.0), 0.0, math.sin(phi / 2.0), 0.0])
        orientation = np.zeros(4)
        mujoco.mju_mulQuat(orientation, quat, pitch)
        d.qpos[:] = self.model.qpos0
        d.qvel[:] = 0.0
        d.qpos[0:3] = (state[State.X], state[State.Y], R - sink)
        d.qpos[3:7] = orientation
        c, s = math.cos(psi), math.sin(psi)
        d.qvel[0:3] = (v * c, v * s, 0.0)
        omega_world = np.array([-dphi * s, dphi * c, yaw_rate])
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, orientation)
        d.qvel[3:6] = rotation.reshape(3, 3).T @ omega_world  # free joint: local angular rate
        for j in range(2):
            d.qpos[self._hinge_qpos[j]] = theta[j] - phi
            d.qvel[self._hinge_dof[j]] = dtheta[j] - dphi
        d.act[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.time = self._time
        self._phi, self._psi = phi, psi

    def _find_static_sink(self) -> float:
        """Return the wheels' sink in [m] at which the upright robot at rest is in balance."""
        m, d = self.model, self.data
        low, high = 0.0, 0.2 * self.params.wheel_radius
        for _ in range(60):
            mid = 0.5 * (low + high)
            self._set_state(np.zeros(STATE_SIZE), mid)
            mujoco.mj_forward(m, d)
            if d.qacc[2] < 0.0:  # still falling: sink deeper
                low = mid
            else:
                high = mid
        return 0.5 * (low + high)

    def _read_state(self) -> tuple[FloatArray, FloatArray]:
        """Return the state (9,) and the heading rotation (3, 3) (columns forward, left, up)."""
        d = self.data
        rotation = d.xmat[self._body].reshape(3, 3)
        axle = rotation[:, 1]
        psi = self._psi + _wrap(math.atan2(-axle[0], axle[1]) - self._psi)
        c, s = math.cos(psi), math.sin(psi)
        forward = np.array([c, s, 0.0])
        left = np.array([-s, c, 0.0])
        heading = np.column_stack([forward, left, _UP])
        # R = R_z(ψ) R_x(ρ) R_y(φ): the first row of R_z(ψ)ᵀR is (cos φ, 0, sin φ)
        top = forward @ rotation
        phi = self._phi + _wrap(math.atan2(top[2], top[0]) - self._phi)
        self._phi, self._psi = phi, psi
        omega = rotation @ d.qvel[3:6]  # world angular velocity of the body
        roll_cos = math.sqrt(max(1.0 - axle[2] ** 2, 1e-12))
        dphi = float(omega @ left) / roll_cos
        state = np.zeros(STATE_SIZE)
        state[State.X], state[State.Y] = d.qpos[0], d.qpos[1]
        state[State.PSI] = psi
        state[State.PHI] = phi
        state[State.DPHI] = dphi
        for j, (pos, rate) in enumerate(
            ((State.THETA_R, State.DTHETA_R), (State.THETA_L, State.DTHETA_L))
        ):
            state[pos] = phi + d.qpos[self._hinge_qpos[j]]
            state[rate] = dphi + d.qvel[self._hinge_dof[j]]
        return state, heading

    def _wheel_contacts(self) -> list[list[int]]:
        """Return, per wheel, the indices of its active contacts with the floor."""
        d = self.data
        found: list[list[int]] = [[], []]
        for i in range(d.ncon):
            contact = d.contact[i]
            pair = (int(contact.geom1), int(contact.geom2))
            if self._floor not in pair:
                continue
            for j, geom in enumerate(self._contact_geoms):
                if geom in pair:
                    found[j].append(i)
        return found

    def _ground_forces(self, heading: FloatArray) -> GroundForces:
        """Return the floor's forces on the wheels in the heading frame."""
        m, d = self.model, self.data
        tangential, normal, lateral = np.zeros(2), np.zeros(2), 0.0
        for j, indices in enumerate(self._wheel_contacts()):
            for i in indices:
                mujoco.mj_contactForce(m, d, i, self._force6)
                frame = d.contact[i].frame.reshape(3, 3)  # rows: normal, tangent 1, tangent 2
                force = frame.T @ self._force6[:3]  # on geom2, from geom1, in world axes
                if int(d.contact[i].geom1) != self._floor:
                    force = -force  # the wheel is geom1: the floor's force is the opposite
                local = heading.T @ force
                tangential[j] += local[0]
                lateral += local[1]
                normal[j] += local[2]
        return GroundForces(tangential=tangential, normal=normal, lateral=float(lateral))

    def _slip_speeds(self) -> FloatArray:
        """Return the tangential speed in [m/s] of each wheel's material at its contact."""
        m, d = self.model, self.data
        slip = np.zeros(2)
        for j, indices in enumerate(self._wheel_contacts()):
            for i in indices[:1]:
                contact = d.contact[i]
                mujoco.mj_jac(m, d, self._jacp, None, contact.pos, self._wheels[j])
                velocity = self._jacp @ d.qvel
                normal = contact.frame[:3]
                tangent = velocity - (velocity @ normal) * normal
                slip[j] = float(np.linalg.norm(tangent))
        return slip

    def _apply_pushes(self, rows: FloatArray) -> None:
        """Set ``data.xfrc_applied`` on the body to the wrench of the pushes ``rows``."""
        d = self.data
        wrench = d.xfrc_applied[self._body]
        wrench[:] = 0.0
        if len(rows) == 0:
            return
        rotation = d.xmat[self._body].reshape(3, 3)
        axle = rotation[:, 1]
        psi = math.atan2(-axle[0], axle[1])
        c, s = math.cos(psi), math.sin(psi)
        heading = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        origin = d.xpos[self._body]
        com = d.xipos[self._body]
        for row in rows:
            force = heading @ row[:3]
            point = origin + rotation @ row[3:]
            wrench[:3] += force
            wrench[3:] += np.cross(point - com, force)


# --- rendering -------------------------------------------------------------------------------


def _make_renderer(
    model: mujoco.MjModel, width: int, height: int, camera: str, shadows: bool
) -> mujoco.Renderer:
    """Return a ``mujoco.Renderer`` or raise :class:`RenderError` naming the fix."""
    for name, value, limit in (("width", width, 1920), ("height", height, 1088)):
        if isinstance(value, bool) or not isinstance(value, int) or not 16 <= value <= limit:
            raise ParameterError(name, value, f"an image {name} of 16 to {limit} pixels")
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        raise ParameterError(
            "camera", camera, f"a camera of the model: {CAMERA_NAME!r} or {SIDE_CAMERA_NAME!r}"
        )
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # MuJoCo raises FatalError, ImportError, RuntimeError, ...
        backend = os.environ.get("MUJOCO_GL", "unset, i.e. glfw")
        raise RenderError(
            f"offscreen rendering is unavailable with MUJOCO_GL={backend}: {exc}. Without a "
            "display, set MUJOCO_GL=egl before mujoco is first imported, with EGL installed "
            "(Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri), or "
            "MUJOCO_GL=osmesa with libosmesa6"
        ) from exc
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
    return renderer


class VideoRecorder:
    """Offscreen frames of a :class:`MujocoPlant`, taken at a fixed rate while it steps.

    A frame is taken when the recorder starts (and after each reset of the plant), then
    at the first substep boundary at or after each multiple of ``1/fps`` of simulated
    time; a step longer than the frame period yields one frame, not a burst.

    Args:
        plant: The plant to film; usually made with :meth:`MujocoPlant.record`.
        fps: Frames per second of simulated time, in [Hz].
        width: Image width in pixels.
        height: Image height in pixels.
        camera: Name of an MJCF camera of the plant's model.
        shadows: Render shadows.

    Attributes:
        frames: The images taken, each (height, width, 3) of ``uint8``.
        times: Simulated time of each frame in [s].

    Raises:
        RenderError: If no OpenGL backend is available.
    """

    def __init__(
        self,
        plant: MujocoPlant,
        fps: float = 30.0,
        width: int = 640,
        height: int = 480,
        camera: str = CAMERA_NAME,
        shadows: bool = True,
    ) -> None:
        if isinstance(fps, bool) or not (
            isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0
        ):
            raise ParameterError("fps", fps, "a frame rate > 0 Hz")
        self.plant = plant
        self.fps = float(fps)
        self.camera = camera
        self.frames: list[NDArray[np.uint8]] = []
        self.times: list[float] = []
        self._renderer: mujoco.Renderer | None = _make_renderer(
            plant.model, width, height, camera, shadows
        )
        self._start = plant.time
        self._count = 0
        self.update(plant.time)

    def restart(self, time: float) -> None:
        """Start the frame clock again at ``time`` in [s] (after a reset), keeping the frames."""
        if self.times and self.times[-1] == time:
            # the plant was reset at the time of the last frame: show the new state instead
            self.frames.pop()
            self.times.pop()
        self._start = time
        self._count = 0
        self.update(time)

    def update(self, time: float) -> None:
        """Take a frame if the plant's ``time`` in [s] reached the next frame time."""
        if time + 1e-9 >= self._start + self._count / self.fps:
            self.capture(time)
            self._count = math.floor((time + 1e-9 - self._start) * self.fps) + 1

    def capture(self, time: float | None = None) -> NDArray[np.uint8]:
        """Render the plant now, store the frame (at ``time`` in [s]) and return it.

        Raises:
            RenderError: If the recorder was closed.
        """
        if self._renderer is None:
            raise RenderError("the recorder is closed: start a new one with plant.record()")
        self._renderer.update_scene(self.plant.data, camera=self.camera)
        frame = self._renderer.render().copy()
        self.frames.append(frame)
        self.times.append(self.plant.time if time is None else float(time))
        return frame

    def save(self, path: str | Path) -> Path:
        """Write the frames to ``path`` (``.mp4`` or ``.gif``); see :func:`save_video`."""
        return save_video(path, self.frames, self.fps)

    def close(self) -> None:
        """Free the OpenGL context; the frames are kept and can still be saved."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def save_video(path: str | Path, frames: Sequence[NDArray[np.uint8]], fps: float) -> Path:
    """Write ``frames`` to ``path`` at ``fps`` in [Hz] and return the path.

    ``.mp4`` needs imageio and imageio-ffmpeg (H.264); ``.gif`` needs Pillow (its frame
    durations are rounded to 10 ms). Pillow comes with ``pip install "twip-mpc[mujoco]"``,
    the MP4 encoder with ``pip install "twip-mpc[video]"``.

    Raises:
        ParameterError: If there are no frames or the suffix is not .mp4 or .gif.
        ImportError: If the writer's package is missing (the message names the install).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ParameterError("path", str(path), "a video file name ending in .mp4 or .gif")
    if not frames:
        raise ParameterError("frames", 0, "at least one frame (record while stepping)")
    if not (math.isfinite(fps) and fps > 0):
        raise ParameterError("fps", fps, "a frame rate > 0 Hz")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as exc:
            raise ImportError(
                'writing MP4 needs imageio and imageio-ffmpeg: pip install "twip-mpc[video]"'
            ) from exc
        try:
            writer = imageio.get_writer(
                path,
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=1,
                pixelformat="yuv420p",
            )
        except Exception as exc:  # imageio raises ValueError/RuntimeError without ffmpeg
            raise ImportError(
                f'writing MP4 needs imageio-ffmpeg ({exc}): pip install "twip-mpc[video]"'
            ) from exc
        with writer:
            for frame in frames:
                image = np.asarray(frame)
                # H.264 in yuv420p needs even sizes: drop a last odd row or column
                writer.append_data(image[: image.shape[0] // 2 * 2, : image.shape[1] // 2 * 2])
        return path
    try:
        from PIL import Image
    except ImportError as exc:
        raise ImportError('writing GIF needs Pillow: pip install "twip-mpc[mujoco]"') from exc
    images = [Image.fromarray(np.asarray(frame)) for frame in frames]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0
    )
    return path


__all__ = [
    "BODY_NAME",
    "CAMERA_NAME",
    "DEFAULT_NOSLIP_ITERATIONS",
    "DEFAULT_SOLIMP",
    "INTEGRATORS",
    "MIN_TIME_CONSTANT",
    "SIDE_CAMERA_NAME",
    "MujocoPlant",
    "RenderError",
    "VideoRecorder",
    "build_mjcf",
    "default_solref",
    "save_video",
]
