"""Snapshots of the MPC's predicted trajectory during a run, for the figures.

[`PredictionRecorder`][twip.predictions.PredictionRecorder] wraps a controller: it passes every call
through and, at
the first tick at or after each of a few chosen times, keeps a copy of the body
trajectory the controller predicted then (``controller.last.body_states``, the (N, 8)
``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]`` of the DMD-MPC). Controllers without a
prediction (LQR) are passed through and leave no snapshot.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Prediction:
    """One predicted body trajectory.

    Attributes:
        time: Time of the tick that planned it in [s].
        sampling_period: The prediction's step Δt in [s]: row k is at ``time + k Δt``.
        body_states: (N, 8) predicted ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]`` (SI units).
    """

    time: float
    sampling_period: float
    body_states: FloatArray

    @property
    def times(self) -> FloatArray:
        """The (N,) times of the rows in [s]."""
        return np.asarray(self.time + self.sampling_period * np.arange(len(self.body_states)),
                          dtype=np.float64)


class PredictionRecorder:
    """A controller that records the wrapped controller's predictions at given times.

    Args:
        controller: The controller to wrap (every attribute is the wrapped one's).
        times: When to take a snapshot, in [s] (the first tick at or after each).
    """

    def __init__(self, controller: Any, times: Sequence[float]) -> None:
        self.controller = controller
        self.times = sorted(float(t) for t in times)
        self.predictions: list[Prediction] = []
        self._next = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.controller, name)

    def reset(self) -> None:
        """Reset the wrapped controller and forget the snapshots."""
        self.controller.reset()
        self.predictions = []
        self._next = 0

    def control(self, observation: Any, reference: Any) -> FloatArray:
        """Return the wrapped controller's torques; snapshot its prediction when due."""
        tau = self.controller.control(observation, reference)
        due = False
        while (self._next < len(self.times)
               and observation.time >= self.times[self._next] - 1e-9):
            self._next += 1
            due = True
        if due:
            self._snapshot(float(observation.time))
        return tau

    def _snapshot(self, time: float) -> None:
        last = getattr(self.controller, "last", None)
        states = getattr(last, "body_states", None)
        config = getattr(self.controller, "config", None)
        period = getattr(config, "sampling_period", None)
        if states is None or period is None or not getattr(last, "success", False):
            return
        states = np.array(states, dtype=np.float64)
        if states.size and np.all(np.isfinite(states)):
            self.predictions.append(Prediction(time, float(period), states))


def snapshot_times(duration: float, pushes: Sequence[Any] = (), count: int = 6) -> list[float]:
    """Return a few times worth showing: just after the release and around each push.

    Args:
        duration: The run's duration in [s].
        pushes: The run's pushes (objects with ``start`` and ``end`` in [s]).
        count: Most snapshots.
    """
    times = [0.0]
    for push in pushes:
        times += [push.start, push.end + 0.1]
    times = sorted({round(t, 6) for t in times if 0.0 <= t < duration})
    if len(times) > count:
        keep = np.linspace(0, len(times) - 1, count).round().astype(int)
        times = [times[i] for i in sorted(set(keep))]
    return times
