r"""How much of the friction cone the ground gives, learned from the slides the sensors see.

The friction cone on the measured load (`twip.ground_aware`, ``cone_in_plan``) bounds
each wheel's ground force by $\mu_s \hat n_j$, with $\hat n_j$ from the nominal masses
and the IMU: on a lighter robot, or a floor more slippery than μ_s, the ground gives
less, and the wheel slides at a force the cone still admits. A slide is the measurement:
a wheel that starts to slide while its torque drives the slide (the wheel's torque
$-\tau_j$ along its slip, $\tau_j s_j < 0$; ``tau`` the torque on the body) carried at
most its ground force $|\tau_j|/\hat R$ (the wheel's own inertia takes a part of the
torque, so this is an upper bound), so the ground's effective share of the cone is

$$ r_j = \frac{|\tau_j| / \hat R}{\mu_s \hat n_j} , $$

the largest $|\tau_j|$ of the last few commands (the detector flags a tick or two
late, and the command acts one delay later). [`GripEstimate`][twip.grip_estimate.GripEstimate]
keeps a factor $c \in [c_\text{min}, 1]$ on the cone's load: on such a slide onset
$c \leftarrow \max(c_\text{min}, \min(c, m\,r_j))$ ($m$ the ``margin``), and on every
tick (sliding or not) $c$ returns towards 1 with time constant ``restore`` (the ground
may grip better elsewhere; a slide caused by a hop or a landing, where the load itself
is off, is forgotten).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError

FloatArray = NDArray[np.float64]


class GripEstimate:
    """The factor on the friction cone's load, lowered by each slide the torque drove.

    Args:
        floor: Smallest factor c_min (> 0, ≤ 1).
        margin: Factor m on a slide's share r_j (≤ 1 stays below the slide's force).
        restore: Time constant in [s] of the factor's return to 1 (on every tick).
        window: Commands (ticks) whose largest torque a slide onset is read against.

    Attributes:
        factor: The factor c on the cone's load now.
        slides: Slide onsets that lowered the factor (not those that found it at the
            floor already).
    """

    def __init__(self, *, floor: float = 0.6, margin: float = 1.0, restore: float = 5.0,
                 window: int = 4) -> None:
        for name, value in (("grip_floor", floor), ("grip_estimate_margin", margin),
                            ("grip_restore", restore)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ParameterError(name, value, "a number")
        if not (math.isfinite(floor) and 0.0 < floor <= 1.0):
            raise ParameterError("grip_floor", floor, "a factor in (0, 1]")
        if not (math.isfinite(margin) and margin > 0.0):
            raise ParameterError("grip_estimate_margin", margin, "a factor > 0")
        if not (restore > 0.0):
            raise ParameterError("grip_restore", restore, "a time > 0 s (inf: never)")
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
            raise ParameterError("grip_window", window, "a number of ticks >= 1")
        self.floor = float(floor)
        self.margin = float(margin)
        self.restore = float(restore)
        self.window = int(window)
        self.reset()

    def reset(self) -> None:
        """Start at the full cone (c = 1), no slide seen."""
        self.factor = 1.0
        self.slides = 0
        self._torques: deque[FloatArray] = deque(maxlen=self.window)
        self._was_sliding = np.zeros(2, dtype=bool)

    def update(self, sliding: FloatArray, slip: FloatArray, cone_force: float, radius: float,
               dt: float) -> float:
        """Take this tick's slide flags (before this tick's command); return the factor.

        Args:
            sliding: Per wheel ``[right, left]``: whether it slides now.
            slip: Per wheel, the encoder speed minus the IMU's in [m/s].
            cone_force: The cone's force μ_s n̂_j of one wheel at c = 1 in [N].
            radius: The wheel radius R̂ the controller uses in [m].
            dt: Time since the last tick in [s].
        """
        flags = np.asarray(sliding, dtype=bool)
        onset = flags & ~self._was_sliding
        self._was_sliding = flags.copy()
        if dt > 0.0 and math.isfinite(self.restore):
            self.factor += (1.0 - self.factor) * min(dt / self.restore, 1.0)
        if np.any(onset) and self._torques and cone_force > 0.0 and radius > 0.0:
            recent = np.asarray(self._torques)
            s = np.asarray(slip, dtype=np.float64)
            for j in np.flatnonzero(onset):
                # the commands that drove this wheel's slide: tau_j s_j < 0
                driving = np.abs(recent[:, j])[recent[:, j] * s[j] < 0.0]
                if driving.size == 0:
                    continue
                share = float(driving.max()) / radius / cone_force
                lowered = max(self.floor, self.margin * share)
                if lowered < self.factor:
                    self.factor = lowered
                    self.slides += 1
        return self.factor

    def command(self, tau: FloatArray) -> None:
        """Record the tick's command ``tau`` (2,) in [N·m] (the torque on the body)."""
        tau = np.asarray(tau, dtype=np.float64)
        if tau.shape == (2,) and np.all(np.isfinite(tau)):
            self._torques.append(tau.copy())


__all__ = ["GripEstimate"]
