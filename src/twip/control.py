"""The controller protocol: how any controller meets any plant in the closed loop."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from twip.references import ReferenceGenerator
from twip.simulation import Observation

FloatArray = NDArray[np.float64]


@dataclass
class StepInfo:
    """What a controller reports about its last step.

    Attributes:
        status: Solver status in words (``"solved"``, ``"infeasible"``, ...); ``"n/a"``
            for controllers without an optimization.
        success: Whether the step's optimization succeeded (True without one).
        fallback: Whether the torques came from the fallback policy.
        build_time_us: Time to build or update the problem in [µs].
        solve_time_us: Time in the solver in [µs].
    """

    status: str = "n/a"
    success: bool = True
    fallback: bool = False
    build_time_us: float = 0.0
    solve_time_us: float = 0.0


@runtime_checkable
class Controller(Protocol):
    """A feedback law that maps an observation and a reference to motor torques."""

    #: Short name, e.g. ``"dmd-mpc"`` or ``"lqr"``.
    name: str
    #: Period at which [`control`][twip.control.Controller.control] is called, in [s].
    control_period: float

    def reset(self) -> None:
        """Forget all internal state (warm starts, previous plans, counters)."""
        ...

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Return motor torques ``[τ_r, τ_l]`` in [N·m] on the body."""
        ...

    @property
    def info(self) -> StepInfo:
        """Report of the last call to [`control`][twip.control.Controller.control]."""
        ...


class ControllerWrapper:
    """Base of a controller that wraps another one (sensing, latency, offset-free wrappers).

    It takes the wrapped controller's name and control period, reports its
    [`info`][twip.control.ControllerWrapper.info], resets it, and forwards every other attribute to
    it
    (``last_pitch_reference``, ``set_disturbance``, ``config``, ...). A subclass
    overrides `control` and extends [`reset`][twip.control.ControllerWrapper.reset].

    Args:
        controller: The wrapped controller.
    """

    def __init__(self, controller: Controller) -> None:
        self.controller = controller
        self.name = getattr(controller, "name", type(controller).__name__)
        self.control_period = controller.control_period

    def reset(self) -> None:
        """Reset the wrapped controller."""
        self.controller.reset()

    @property
    def info(self) -> StepInfo:
        """The wrapped controller's report."""
        return self.controller.info

    @property
    def last_pitch_reference(self) -> float:
        """The wrapped controller's ``last_pitch_reference`` (AttributeError if it has none).

        Forwarded as `__getattr__` would, without its failed lookup first: the loop reads
        it every tick.
        """
        return self.controller.last_pitch_reference  # type: ignore[attr-defined, no-any-return]

    def __getattr__(self, name: str) -> Any:
        inner = self.__dict__.get("controller")
        if inner is None:
            raise AttributeError(name)
        return getattr(inner, name)


class ShiftedPlan:
    """The fallback policy of the MPCs: the last good plan, shifted by its age.

    After a failed QP the controller applies the torques that the last successful plan
    had scheduled for now: step ``age // (Δt / T)`` of it (the last step once the plan
    runs out), zero when there is no plan yet.

    Args:
        sampling_period: The plan's step Δt in [s].
        control_period: The control loop's period T in [s].
    """

    def __init__(self, sampling_period: float, control_period: float) -> None:
        self.ticks_per_step = max(round(sampling_period / control_period), 1)
        self.clear()

    def clear(self) -> None:
        """Forget the plan."""
        self._plan: FloatArray | None = None
        self._age = 0

    def store(self, plan: FloatArray) -> None:
        """Keep a new plan of torques (steps, 2) in [N·m], made now."""
        self._plan = np.array(plan, dtype=np.float64)
        self._age = 0

    def next_torque(self) -> FloatArray:
        """Return the fallback torques for the next tick (and age the plan by one tick)."""
        if self._plan is None:
            return np.zeros(2)
        self._age += 1
        index = min(self._age // self.ticks_per_step, len(self._plan) - 1)
        return self._plan[index].copy()
