"""What one control tick hands to either QP formulation: the frozen-pitch model and data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class TickData:
    """Numbers that change every tick, shared by the condensed and the sparse QP.

    Attributes:
        phi_c: Measured pitch φ_c in [rad], frozen over the horizon.
        gain_z: OLQP gain a* of (22g) in [m/rad].
        gain_s: OLQP gain b* of (22i) in [m/rad].
        state: Measured stacked state (20,) ``[x_b, x_r, x_l]``, the initial condition (20).
        reference: Body reference (N, 8) for k = 1..N, its pitch column from (19).
        acceleration: (10, 10) map from the stacked input to the accelerations, at φ_c.
        kinematics: (m, 10) kinematic relations (22) on the coordinates, at φ_c.
    """

    phi_c: float
    gain_z: float
    gain_s: float
    state: FloatArray
    reference: FloatArray
    acceleration: FloatArray
    kinematics: FloatArray


def mismatch_schedule(form: str, steps: int) -> FloatArray:
    r"""Return γ_k, how the measurement's kinematic mismatch enters step k = 1..N−1.

    With the velocity form imposed for k = 2..N, the first step absorbs the mismatch
    :math:`K\dot p_1` of the measured rates: γ = (1, 0, 0, ...). With the position
    form, :math:`K\dot p_{k+1} = -K\dot p_k`, so γ_k = 2(−1)^{k−1}.
    """
    if form == "velocity":
        gamma = np.zeros(steps)
        gamma[0] = 1.0
        return gamma
    return 2.0 * (-1.0) ** np.arange(steps)
