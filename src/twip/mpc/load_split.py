r"""Per-wheel friction: fix the split of the vertical load from the roll-moment balance.

The paper's model has no roll, so the split $v_r - v_l$ of the vertical load
between the wheels is free in QP (24): only the load on both wheels is determined.
The two friction cones (23b) then reduce to one cone on the sum,
$|f_r + f_l| \le \mu_s(n_r + n_l)$, and the plan may put a tangential force on
a wheel whose real normal force is far smaller (in a fast turn, the inner wheel's).

With ``MPCConfig(load_split="centripetal")`` the split is fixed, at every step of the
horizon, to the value the roll-moment balance gives at the measured speed v and yaw
rate ω in steady turning (no pitch or yaw acceleration): about the forward axis
through the axle midpoint, the ground's lateral force $(m_b + 2m_w) v\omega$
at depth R, the body's centripetal inertia $m_b v\omega$ at height
$L\cos\phi$ and the wheels' gyroscopic moment $2 I_w v\omega/R$ must be
balanced by the normal forces W/2 either side:

$$
n_r - n_l = v_r - v_l = \frac{2}{W}\,v\,\omega\,
    \left(R\,(m_b + 2m_w) + m_b L\cos\phi + \frac{2 I_w}{R}\right)
$$

(a left turn forward, ω v > 0, loads the right, outer, wheel). These are the terms
of [`twip.model.TWIPModel.ground_forces`][twip.model.TWIPModel.ground_forces] with the accelerations
set to zero.
Each cone is then imposed on its own wheel's normal force (wheel j's
$n_j = v_j + m_w g$, (14b)).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from twip.params import RobotParams

FloatArray = NDArray[np.float64]

#: Choices of ``MPCConfig.load_split``: ``"free"`` (the paper: a QP variable with a tiny
#: weight) or ``"centripetal"`` (fixed from the roll-moment balance, this module).
LOAD_SPLITS: tuple[str, ...] = ("free", "centripetal")


def compute_load_split(params: RobotParams, phi: float, speed: float, yaw_rate: float) -> float:
    """Return $v_r - v_l$ in [N] of the module docstring.

    Args:
        params: Robot parameters.
        phi: Pitch in [rad].
        speed: Forward speed v of the axle midpoint in [m/s].
        yaw_rate: Yaw rate ω in [rad/s], positive turning left.
    """
    p = params
    arm = (p.wheel_radius * p.total_mass + p.body_mass * p.axle_to_com * math.cos(phi)
           + 2.0 * p.wheel_inertia / p.wheel_radius)
    return 2.0 / p.wheel_distance * speed * yaw_rate * arm


def fix_condensed_load_split(lower: FloatArray, upper: FloatArray, free_count: int,
                             steps: int, split: float) -> None:
    """Fix ξ_k[2] = v_r − v_l of every step of the condensed QP to ``split`` in [N] (lb = ub)."""
    index = np.arange(steps) * free_count + 2
    lower[index] = split
    upper[index] = split
