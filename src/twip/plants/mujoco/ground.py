r"""The ground of the MuJoCo plant beyond contact: rolling resistance and the incline.

* **Rolling resistance**: the same law as the built-in plant
  ([`twip.model.TWIPModel.rolling_resistance`][twip.model.TWIPModel.rolling_resistance]): on wheel j
  a couple
  $-R F_j$ about its axle, $F_j = c_v v_j + C_{rr}(m g\cos\alpha/2)
  \tanh(v_j/v_\epsilon)$, $v_j = R\dot\theta_j$, applied through
  ``data.xfrc_applied`` of the wheel's body before every substep (by the compiled
  [`twip.plants.mujoco.forces.substep_wrenches`][twip.plants.mujoco.forces.substep_wrenches]), so
  that the world (the ground)
  reacts it, not the robot's body. It acts only while the wheel touches the floor
  (sampled at the start of each interval of a plant step).
* **Incline**: by default (``slope="floor"``) the floor geom is tilted, rising by α
  along the world's x axis, under vertical gravity: the world frame is
  $P^\top$-rotated into the floor's frame, $P = R_y(-\alpha)$ (columns:
  uphill, left, the floor's normal), and the plant reads and writes its state in the
  floor's frame. With ``slope="gravity"`` the floor stays MuJoCo's xy plane and
  gravity is tilted, $g(-\sin\alpha, 0, -\cos\alpha)$: the same physics seen
  in the floor's frame, a second implementation the tests compare with the first.
  Either way the plant's observation is in the floor's frame (x, y in the plane, ψ
  from its x axis, φ from its normal), as [`twip.simulation.TWIPPlant`][twip.simulation.TWIPPlant]'s
  is.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError
from twip.params import RobotParams
from twip.plants.mujoco import forces as kernels

FloatArray = NDArray[np.float64]


def check_incline(incline: object) -> float:
    """Return ``incline`` in [rad] as a float, or raise `ParameterError`."""
    if (isinstance(incline, bool) or not isinstance(incline, (int, float))
            or not math.isfinite(incline) or abs(incline) >= 0.5 * math.pi):
        raise ParameterError(
            "incline", incline, "a slope angle in (-pi/2, pi/2) rad (0.0873 rad is 5 degrees)"
        )
    return float(incline)


#: How the MuJoCo plant makes a slope: a tilted floor geom, or tilted gravity.
SLOPE_MODES: tuple[str, ...] = ("floor", "gravity")


def check_slope(slope: object) -> str:
    """Return ``slope`` if it is one of `SLOPE_MODES`, or raise `ParameterError`."""
    if slope not in SLOPE_MODES:
        raise ParameterError("slope", slope, f"one of {', '.join(SLOPE_MODES)}")
    return str(slope)


def gravity_vector(gravity: float, incline: float) -> tuple[float, float, float]:
    """Return gravity in [m/s²] in the floor's frame of a floor rising by ``incline`` [rad]."""
    return (-gravity * math.sin(incline), 0.0, -gravity * math.cos(incline))


def plane_rotation(incline: float) -> FloatArray:
    """Return P (3, 3): the floor's axes (uphill, left, normal) as world columns, R_y(−α)."""
    c, s = math.cos(incline), math.sin(incline)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


class RollingResistance:
    """The rolling-resistance couples of the module docstring, on the wheels.

    The law is evaluated by the compiled kernels of
    [`twip.plants.mujoco.forces`][twip.plants.mujoco.forces]
    (which the plant calls once per substep, pushes included); this object holds its
    constants and which wheels touch the floor.

    Args:
        params: Robot parameters (rolling-resistance fields, wheel radius, masses).
        incline: Slope of the floor in [rad] (the Coulomb part's static load).
        body: MuJoCo id of the robot's body.
        wheels: MuJoCo ids of the wheel bodies ``[right, left]``.
        hinge_dofs: DoF addresses of the hinges ``[right, left]``.
        floor: MuJoCo id of the floor geom.
        contact_geoms: MuJoCo ids of the wheels' contact geoms ``[right, left]``.

    Attributes:
        ids: The kernels' ``ids`` (int64, see
            [`twip.plants.mujoco.forces.ID_SIZE`][twip.plants.mujoco.forces.ID_SIZE]).
        geometry: The kernels' ``geometry`` with the rolling law's constants (the floor
            and push frames are the identity and zero here; the plant fills them in).
    """

    def __init__(self, params: RobotParams, incline: float, body: int, wheels: list[int],
                 hinge_dofs: list[int], floor: int = -1,
                 contact_geoms: list[int] | None = None) -> None:
        p = params
        self.radius = p.wheel_radius
        self.viscous = p.rolling_resistance_viscous
        self.coulomb = (p.rolling_resistance_coefficient * p.total_mass * p.gravity
                        * math.cos(incline) / 2.0)
        self.speed = p.rolling_resistance_speed
        self.active = self.viscous > 0.0 or self.coulomb > 0.0
        self._floor = floor
        self._contact_geoms = list(contact_geoms or [-2, -2])
        self.ids = np.zeros(kernels.ID_SIZE, dtype=np.int64)
        self.ids[kernels.ID_BODY] = body
        self.ids[kernels.ID_WHEEL_R], self.ids[kernels.ID_WHEEL_L] = wheels
        self.ids[kernels.ID_DOF_R], self.ids[kernels.ID_DOF_L] = hinge_dofs
        self.ids[kernels.ID_ROLLING] = int(self.active)
        self.ids[kernels.ID_FLOOR] = floor
        self.ids[kernels.ID_GEOM_R], self.ids[kernels.ID_GEOM_L] = self._contact_geoms
        self.geometry = kernels.build_geometry(np.eye(3), np.eye(3), np.zeros(3), self.radius,
                                              self.viscous, self.coulomb, self.speed)
        #: Whether each wheel ``[right, left]`` touches the floor (1.0 or 0.0); sampled
        #: by [`update_contacts`][twip.plants.mujoco.ground.RollingResistance.update_contacts]
        #: (or by the compiled step), in place.
        self.in_contact = np.ones(2)

    def update_contacts(self, data: mujoco.MjData) -> None:
        """Sample whether each wheel's contact geom touches the floor now."""
        self.in_contact[:] = kernels.floor_contacts(data.contact.geom, self._floor,
                                                   *self._contact_geoms)

    def forces(self, data: mujoco.MjData, lead: float = 0.0) -> FloatArray:
        """Return ``[F_r, F_l]`` in [N] at the velocities ``lead`` [s] ahead (in contact or not).

        The velocities are extrapolated by the last accelerations, ``qvel + lead·qacc``:
        with ``lead`` half a substep the couple held over the substep is the midpoint
        value (second order in the substep instead of first).
        """
        return kernels.rolling_forces(data.xmat, data.qvel, data.qacc, self.geometry, self.ids,
                                     float(lead))

    def apply(self, data: mujoco.MjData, lead: float = 0.0) -> None:
        """Set the wheels' ``xfrc_applied`` torques to the couples.

        Zero for a wheel that was not touching the floor at the last
        [`update_contacts`][twip.plants.mujoco.ground.RollingResistance.update_contacts]. ``lead``
        in [s] as in [`forces`][twip.plants.mujoco.ground.RollingResistance.forces] (half the coming
        substep when stepping).
        """
        kernels.rolling_couples(data.xfrc_applied, data.xmat, data.qvel, data.qacc,
                               self.geometry, self.ids, self.in_contact, float(lead))
