"""The parts of a scenario's closed loop, built from its record: pushes, sensing, wrappers.

[`run_scenario`][twip.scenarios.run_scenario] builds a run in this order, then hands it to
[`run_closed_loop`][twip.closed_loop.run_closed_loop]:

1. the plant ([`Scenario.build_plant`][twip.scenarios.Scenario.build_plant]; a given
   plant names the scenario's plant, [`plant_name`][twip.scenario_build.plant_name]);
2. the controller (given, or
   [`Scenario.build_controller`][twip.scenarios.Scenario.build_controller]);
3. the pushes that start within the run, scaled to the robot the plant simulates
   ([`build_run_pushes`][twip.scenario_build.build_run_pushes]);
4. the sensors, estimator and delays of ``[scenario.sensing]``, the controller wrapped in
   a latency compensator when asked
   ([`build_loop_sensing`][twip.scenario_build.build_loop_sensing]);
5. the model-error wrappers: the disturbance observer, the wheel-radius correction
   ([`wrap_run_controller`][twip.scenario_build.wrap_run_controller]);
6. without sensing, the plant's default one: contact-aware on MuJoCo
   ([`default_sensing`][twip.contact_sensing.default_sensing]).

Every function here takes the parts it needs, not the scenario, so that this module
does not depend on [`twip.scenarios`][twip.scenarios] (which uses it).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from twip.actuator_health import ActuatorHealth
from twip.compensation import LatencyCompensator, wrap_model_error
from twip.control import Controller
from twip.disturbances import Push
from twip.estimation import build_sensing
from twip.params import RobotParams
from twip.plants import DEFAULT_PLANT
from twip.sensors import SensorSettings
from twip.simulation import Plant, TWIPPlant
from twip.tuning import IMPULSIVE_DURATION, Tuning, default_tuning


def plant_name(plant: Plant, default: str = DEFAULT_PLANT) -> str:
    """Return the registered name of ``plant`` (``"builtin"``, ``"mujoco"``, ...) or ``default``."""
    if isinstance(plant, TWIPPlant):
        return "builtin"
    if type(plant).__name__ == "MujocoPlant" and type(plant).__module__ == "twip.plants.mujoco":
        return "mujoco"
    if type(plant).__name__ == "ImportedMujocoPlant":  # the user's model file (--model)
        return "mujoco"
    if (type(plant).__name__ == "PybulletPlant"
            and type(plant).__module__ == "twip.plants.pybullet"):
        return "pybullet"
    if type(plant).__name__ == "ImportedPybulletPlant":  # the user's URDF (--model)
        return "pybullet"
    return default


def push_scale(params: RobotParams) -> float:
    """Return the robot's weight over the paper's robot's: the factor of the pushes."""
    return default_tuning(params).push_force_scale


def scale_push_forces(
    pushes: tuple[Push, ...], scale: float, lateral_scale: float = 1.0,
    duration_scale: float = 1.0,
) -> tuple[Push, ...]:
    """Return ``pushes`` with every force times ``scale``, sideways offsets times ``lateral_scale``.

    The point's height is already the robot's (2L by default); the sideways offset of the
    station-keeping pushes (±0.03 m, a yaw disturbance) is sized for the paper's 0.5 m
    track and scales with the robot's track W. The duration of every impulsive push
    ([`IMPULSIVE_DURATION`][twip.tuning.IMPULSIVE_DURATION] or shorter) is times
    ``duration_scale`` (the start times are kept; a steady push keeps its duration).
    """
    if scale == 1.0 and lateral_scale == 1.0 and duration_scale == 1.0:
        return tuple(pushes)
    return tuple(
        dataclasses.replace(
            p,
            force=(scale * p.force[0], scale * p.force[1], scale * p.force[2]),
            point=(p.point[0], lateral_scale * p.point[1], p.point[2]),
            duration=(duration_scale * p.duration if p.duration <= IMPULSIVE_DURATION
                      else p.duration),
        )
        for p in pushes
    )


def build_run_pushes(pushes: tuple[Push, ...], duration: float, tuning: Tuning, *,
                     scale_pushes: bool) -> tuple[tuple[Push, ...], float]:
    """Return the pushes that start within ``duration``, scaled to the robot, and the scale.

    Args:
        pushes: The scenario's pushes, sorted by start.
        duration: The run's duration in [s].
        tuning: The simulated robot's tuning
            ([`default_tuning`][twip.tuning.default_tuning]): its push force, sideways
            offset and impulsive-duration scales.
        scale_pushes: Scale the forces, the sideways offsets and the impulsive pushes'
            durations by the tuning's scales; False: keep them (scale 1).

    Returns:
        The pushes and the force scale (1.0 when not scaled).
    """
    within = tuple(p for p in pushes if p.start < duration)
    if not scale_pushes:
        return within, 1.0
    scale = tuning.push_force_scale
    return (scale_push_forces(within, scale, tuning.push_lateral_scale,
                              tuning.push_duration_scale), scale)


def build_loop_sensing(settings: SensorSettings | None, plant_params: RobotParams,
                       nominal: RobotParams, controller: Controller
                       ) -> tuple[Any, float, Controller]:
    """Return ``(sensing, actuation_delay, controller)`` of a ``[scenario.sensing]`` table.

    Args:
        settings: The sensor, estimator and delay settings; None: the true state, no
            delay.
        plant_params: The parameters of the robot the plant simulates (where the sensors
            sit).
        nominal: The controller's (nominal) parameters (what the estimator assumes).
        controller: The controller.

    Returns:
        The sensing for the loop (None for the true state), the actuation delay in [s],
        and the controller, wrapped by a
        [`LatencyCompensator`][twip.compensation.LatencyCompensator] when
        ``compensate_latency`` is set.
    """
    if settings is None:
        return None, 0.0, controller
    sensing = build_sensing(settings, plant_params, nominal)
    if settings.compensate_latency:
        controller = LatencyCompensator(controller, nominal,
                                        measurement_latency=settings.latency,
                                        actuation_delay=settings.actuation_delay)
    return sensing, settings.actuation_delay, controller


def wrap_run_controller(controller: Controller, params: RobotParams, *, observer: bool,
                        inertia_correction: bool, sensing: Any,
                        tuning: Tuning | None = None,
                        actuator_health: bool = False) -> Controller:
    """Return the controller in the model-error wrappers of a run.

    Offset-free on the controller's view: a controller that cannot take the estimate
    (no ``set_disturbance``: the LQR, the whole-body MPC) runs without the observer; the
    observer knows the delay a latency compensator compensates; the estimated wheel
    radius goes outermost (see [`wrap_model_error`][twip.compensation.wrap_model_error]).

    Args:
        controller: The controller (possibly in a latency compensator).
        params: The scenario's robot parameters, used when the controller has none.
        observer: The scenario's ``disturbance_observer``.
        inertia_correction: The scenario's ``observer_inertia_correction``.
        sensing: The loop's sensing, or None.
        tuning: The controller's robot's tuning (the observer's settings); None: derived
            from its parameters.
        actuator_health: Wrap the result in
            [`ActuatorHealth`][twip.actuator_health.ActuatorHealth] (outermost: the
            observer then sees the torques that act), each wheel's effectiveness
            estimated and compensated.
    """
    nominal = getattr(controller, "params", params)
    wrapped = wrap_model_error(
        controller, nominal,
        observer=observer and callable(getattr(controller, "set_disturbance", None)),
        inertia_correction=inertia_correction, sensing=sensing, tuning=tuning)
    if actuator_health:
        wrapped = ActuatorHealth.for_robot(wrapped, nominal, tuning)
    return wrapped
