r"""The robustness study: seeded, paired trials of every controller under every condition.

The task (issue 11, "The study's task"): released at 0.1 rad; four 120 N, 100 ms pushes
at the top of the body at 2, 5, 8 and 11 s (direction and a ±3 cm lateral offset drawn
from the trial's seed); then 25 N from 14 s to 17 s; 20 s in all. A trial succeeds when
the robot does not fall, every push is *recovered* (|φ| < 0.05 rad and |v| < 0.15 m/s
held for 0.5 s, starting within 2.5 s of the push's end) and |v| < 0.2 m/s over the last
second of the constant push; all judged on the *true* state.

A [`Condition`][twip.robustness.Condition] is what differs from the ideal: Gaussian noise on the
measured
pitch and rates, an actuation delay, the plant's parameters spread (body mass, the three
body inertias, CoM height, wheel radius, wheel mass and motor friction each × U(0.8,
1.2), inertia triples that no rigid body has redrawn; the controller keeps the nominal
parameters), the sensors of [`twip.sensors`][twip.sensors] with an estimator of
[`twip.estimation`][twip.estimation], latency compensation and the disturbance observer of
[`twip.compensation`][twip.compensation]. Trial ``i`` draws its pushes, its parameters and its noise
from
seed ``i`` in every row and for every controller (paired). On MuJoCo and PyBullet the rows
on the true state (no sensors) see it through
[`ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing], as ``twip run`` does
there, but with the body's own speed in the air (``airborne_speed="body"``; ``twip run``
holds the last grounded speed), before any noise.

[`run_study`][twip.robustness.run_study] runs the trials on Dask distributed (a ``LocalCluster`` on
127.0.0.1 by
default, or the scheduler at an address), appends each result as one JSON line as it
finishes (a rerun skips what the file already holds), and [`summarize`][twip.robustness.summarize]
gives the
success rates with Wilson 95 % intervals.
"""

from __future__ import annotations

import inspect
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.closed_loop import SensingChain, run_closed_loop
from twip.compensation import LatencyCompensator, wrap_model_error
from twip.contact_sensing import default_sensing
from twip.control import Controller, ControllerWrapper
from twip.controllers import build_controller
from twip.disturbances import Push
from twip.estimation import build_sensing
from twip.exceptions import ConfigError, ParameterError, TwipError
from twip.grip_estimate import GripEstimate
from twip.ground_aware import (
    GroundAwareController,
    GroundAwareEstimator,
    SlipDetector,
    build_ground_sensing,
)
from twip.load_estimate import LoadEstimate
from twip.model import State
from twip.params import RobotParams
from twip.plants import build_plant
from twip.references import CommandReference, ReferenceGenerator
from twip.scenarios import PushSpec, Scenario
from twip.scenarios import scenario_sensing as scenario_sensing  # re-exported
from twip.sensors import SensorSettings
from twip.simulation import Observation, Plant

FloatArray = NDArray[np.float64]

#: The study's task as a scenario.
STUDY_TASK: Scenario = Scenario(
    name="robustness",
    description=(
        "Issue 11's robustness task: released at 0.1 rad; four 120 N, 100 ms pushes at the "
        "top of the body at 2, 5, 8, 11 s, each forward or backward at random and offset "
        "sideways within +-0.03 m (seeded); 25 N forward from 14 s to 17 s; 20 s."
    ),
    duration=20.0,
    initial_pitch=0.1,
    pushes=(
        PushSpec(times=(2.0, 5.0, 8.0, 11.0), force=120.0, duration=0.1, direction="random",
                 lateral_offset=0.03),
        PushSpec(times=(14.0,), force=25.0, duration=3.0, direction="forward"),
    ),
)

#: Recovery thresholds: pitch [rad], speed [m/s], hold [s], deadline after the push [s].
RECOVERY_PITCH: float = 0.05
RECOVERY_SPEED: float = 0.15
RECOVERY_HOLD: float = 0.5
RECOVERY_DEADLINE: float = 2.5
#: Speed bound over the last second of the constant push in [m/s].
CONSTANT_PUSH_SPEED: float = 0.2

#: Plant parameters the spread scales, each by an independent U(0.8, 1.2) factor.
SPREAD_FIELDS: tuple[str, ...] = (
    "body_mass", "body_inertia_xx", "body_inertia_yy", "body_inertia_zz", "axle_to_com",
    "wheel_radius", "wheel_mass", "motor_viscous_friction",
)
SPREAD: tuple[float, float] = (0.8, 1.2)


def draw_plant_params(nominal: RobotParams, rng: np.random.Generator) -> RobotParams:
    """Return the plant's parameters: each of `SPREAD_FIELDS` × U(0.8, 1.2).

    Inertia triples that violate the triangle inequality (no rigid body has them) are
    redrawn (the three inertia factors together).
    """
    factors = dict(zip(SPREAD_FIELDS, rng.uniform(*SPREAD, len(SPREAD_FIELDS)), strict=True))
    inertia = ("body_inertia_xx", "body_inertia_yy", "body_inertia_zz")
    while True:
        values = {name: getattr(nominal, name) * factors[name] for name in SPREAD_FIELDS}
        moments = sorted(values[name] for name in inertia)
        if moments[2] <= moments[0] + moments[1]:
            return nominal.replace(**values)
        factors.update(zip(inertia, rng.uniform(*SPREAD, 3), strict=True))


@dataclass(frozen=True)
class Condition:
    """One row of the study: what differs from the ideal loop.

    Attributes:
        name: Row name.
        noise: Gaussian noise (pitch σ in [rad], rate σ in [rad/s]) on the true state, or
            None.
        actuation_delay: Actuation delay in [s].
        spread: Whether the plant's parameters are spread
            ([`draw_plant_params`][twip.robustness.draw_plant_params]).
        sensing: Sensors and estimator settings, or None for the true state.
        compensate: Whether the controller predicts over latency and delay.
        offset_free: Whether the disturbance observer wraps the controller.
    """

    name: str
    noise: tuple[float, float] | None = None
    actuation_delay: float = 0.0
    spread: bool = False
    sensing: SensorSettings | None = None
    compensate: bool = False
    offset_free: bool = False


_SENSED = SensorSettings(estimator="complementary")

#: The rows of the study, in the order of issue 11's table, then the sensed rows.
CONDITIONS: dict[str, Condition] = {c.name: c for c in (
    Condition("nominal"),
    Condition("noise", noise=(0.005, 0.02)),
    Condition("delay", actuation_delay=0.01),
    Condition("params", spread=True),
    Condition("combined", noise=(0.005, 0.02), actuation_delay=0.01, spread=True),
    Condition("delay-compensated", actuation_delay=0.01, compensate=True),
    Condition("sensed-combined", actuation_delay=0.01, spread=True, sensing=_SENSED,
              compensate=True),
    Condition("sensed-combined-offset-free", actuation_delay=0.01, spread=True,
              sensing=_SENSED, compensate=True, offset_free=True),
)}

#: Plant settings of the study: the compiled integrator for the built-in plant.
PLANT_SETTINGS: dict[str, dict[str, Any]] = {"builtin": {"method": "RK45-compiled"}}

#: Controller variants of the study: name -> (registered controller, settings,
#: reference options). ``position_reference`` is a reference option where
#: [`CommandReference`][twip.references.CommandReference] has that field, else a controller setting.
VARIANTS: dict[str, tuple[str, dict[str, Any], dict[str, Any]]] = {
    "dmd-mpc-absolute": ("dmd-mpc", {}, {"position_reference": "absolute"}),
    "wholebody-mpc-absolute": ("wholebody-mpc", {}, {"position_reference": "absolute"}),
    # the station-keeping scenario's own settings: absolute positions and the feedforward
    # of the known motor friction and rolling resistance
    "dmd-mpc-station": ("dmd-mpc", {"friction_feedforward": True},
                        {"position_reference": "absolute"}),
    # offset-free: the paper's relative positions, the disturbance observer of
    # twip.compensation in every row, and (19) leaning against its estimate
    # (MPCConfig.disturbance_lean)
    "dmd-mpc-offset-free": ("dmd-mpc", {}, {}),
    # offset-free with the observer's mass-matrix corrections (inertia_correction), and
    # where the robot has sensors, the wheel radius estimated online from the IMU and the
    # encoders and the controller rescaled by it (twip.estimation.WheelRadiusEstimator,
    # twip.compensation.WheelRadiusCorrection); (19) unbounded (feedback_lean_limit = inf):
    # the bound of the default design costs the steady push under parameter spread
    # (docs/robots.md), and these designs are the ones for model error
    "dmd-mpc-adaptive": ("dmd-mpc", {"feedback_lean_limit": math.inf}, {}),
    # adaptive, and where the robot has sensors, aware of the ground (twip.ground_aware):
    # slip and lift-off detected from the IMU against the encoders; while a wheel slides
    # the observer and the wheel-radius estimate hold, the yaw loop holds while one
    # wheel carries the robot; (19) unbounded, as the adaptive design
    "dmd-mpc-ground": ("dmd-mpc", {"feedback_lean_limit": math.inf}, {}),
}

#: Variants that wrap the [`DisturbanceObserver`][twip.compensation.DisturbanceObserver] in every
#: row.
OFFSET_FREE_VARIANTS: frozenset[str] = frozenset({"dmd-mpc-offset-free", "dmd-mpc-adaptive",
                                                  "dmd-mpc-ground"})
#: Variants that estimate the wheel radius in the rows with sensors.
WHEEL_RADIUS_VARIANTS: frozenset[str] = frozenset({"dmd-mpc-adaptive", "dmd-mpc-ground"})
#: Variants whose disturbance observer carries the mass-matrix corrections.
INERTIA_VARIANTS: frozenset[str] = frozenset({"dmd-mpc-adaptive", "dmd-mpc-ground"})
#: Variants aware of the ground in the rows with sensors
#: ([`twip.ground_aware`][twip.ground_aware]).
GROUND_VARIANTS: frozenset[str] = frozenset({"dmd-mpc-ground"})
#: The ground-aware variants' settings, the same on every engine: the
#: [`SlipDetector`][twip.ground_aware.SlipDetector]'s, the estimator's ``hold_speed``,
#: ``radius_hold`` and ``radius_rollback``, the rest
#: [`GroundAwareController`][twip.ground_aware.GroundAwareController]'s: the friction cone
#: on the measured load in the plan (``cone_in_plan``; the torque bound μ_s n̂/2 R in the
#: plan and on the command off), the wheel-radius estimate put back 15 ticks on a slide's
#: first flagged tick, and (19)'s lean clipped to atan(μ_s), the steepest braking lean the
#: friction holds (``lean_limit``, the MPC's ``pitch_reference_limit`` in the rows with
#: sensors) (chosen on trials 0–99, docs/robustness.md), and the heading from the
#: gyroscope alone while a wheel slides (``gyro_heading``: the yaw estimate's odometry pull
#: re-based; chosen on the failing trials of 0–399 and trials 0–99), the cone's load
#: from the robot's own motion (``load_estimate``: a
#: [`LoadEstimate`][twip.load_estimate.LoadEstimate] of the mass from the momentum
#: balance, on the nominal robot) with ``cone_margin`` 1.05 (chosen on trials 600–799),
#: and both wheels' cones at the lesser wheel's share of it (``cone_split="lesser"``: the
#: load a turn shifts between the wheels, from the rigid model's roll balance; chosen on
#: trials 1000–1199).
#: ``horizon``: the
#: plan's horizon N in the rows with sensors (the MPC's ``horizon``; ``None`` keeps the
#: variant's, the paper's N = 6). Opt-in and measured,
#: not adopted: the yaw rate from the gyroscope while sliding (``gyro_yaw``), the grip
#: estimate (``grip_estimate``: `twip.grip_estimate`), the plan's motor-speed
#: limit in the plant's units or scaled (``speed_in_plan``, ``speed_factor``), the
#: gripping wheel's share in single support (``single_support``).
GROUND_SETTINGS: dict[str, Any] = {
    "slip_speed": 0.25, "time_constant": 0.3, "hold": 0.1, "max_slide": 0.4,
    "hold_speed": False, "radius_hold": 1.0, "traction": False, "hold_observer": True,
    "hold_yaw": True, "grip_limit": False, "grip_in_plan": False, "rollback": 3,
    "grip_margin": 1.0, "cone_in_plan": True, "cone_margin": 1.05, "grip_on_slide": False,
    "grip_hold": 0.0, "radius_rollback": 15, "speed_in_plan": False, "speed_factor": 1.0,
    "grip_estimate": False, "grip_floor": 0.6, "grip_estimate_margin": 1.0,
    "grip_restore": 5.0, "grip_window": 4, "single_support": "mean", "lean_limit": "friction",
    "gyro_heading": True, "gyro_yaw": False, "horizon": None, "load_estimate": True,
    "cone_split": "lesser",
}

#: Controllers of the study (today's settings), then the variants.
STUDY_CONTROLLERS: tuple[str, ...] = ("dmd-mpc", "lqr", "wholebody-mpc", "dmd-mpc-absolute",
                                      "dmd-mpc-station", "dmd-mpc-offset-free",
                                      "dmd-mpc-adaptive")


def build_study_controller(name: str, params: RobotParams,
                           settings: Mapping[str, Mapping[str, Any]] | None = None
                           ) -> Controller:
    """Return the controller ``name``: a registered one or a `VARIANTS` entry."""
    base, extra, reference = VARIANTS.get(name, (name, {}, {}))
    merged = {**extra, **dict((settings or {}).get(name, {}))}
    if "position_reference" not in _reference_fields():
        merged.update(reference)
    return build_controller(base, params, merged)


def _reference_fields() -> set[str]:
    import dataclasses

    return {f.name for f in dataclasses.fields(CommandReference)}


def _ground_mpc_settings(controller: str, settings: Mapping[str, Mapping[str, Any]] | None
                         ) -> dict[str, Mapping[str, Any]]:
    """The MPC settings of a ground-aware variant in a row with sensors (`GROUND_SETTINGS`).

    The cone on the measured load (``cone_in_plan``: set each tick by
    [`GroundAwareController`][twip.ground_aware.GroundAwareController]) and (19)'s lean
    clipped to what the friction holds (``lean_limit``), and the plan's horizon
    (``horizon``, when set); without sensors the variant's MPC is as its `VARIANTS` entry.
    """
    own = dict((settings or {}).get(controller, {}))
    if GROUND_SETTINGS["cone_in_plan"]:
        own["friction_load"] = "measured"
    if GROUND_SETTINGS["lean_limit"] is not None:
        own["pitch_reference_limit"] = GROUND_SETTINGS["lean_limit"]
    if GROUND_SETTINGS["horizon"] is not None:
        own["horizon"] = GROUND_SETTINGS["horizon"]
    return {**dict(settings or {}), controller: own}


def build_study_reference(name: str, params: RobotParams) -> CommandReference:
    """Return the station-keeping reference of the controller ``name`` (zero commands)."""
    options = dict(VARIANTS.get(name, (name, {}, {}))[2])
    fields = _reference_fields()
    options = {k: v for k, v in options.items() if k in fields}
    if "wheel_radius" in fields:
        options["wheel_radius"] = params.wheel_radius
    return CommandReference(com_height=params.axle_to_com, **options)


class GaussianNoise:
    """``Sensing``: the true state plus white Gaussian noise on the pitch and the rates.

    Args:
        pitch_sigma: σ of the pitch noise in [rad].
        rate_sigma: σ of the noise on φ̇, θ̇_r, θ̇_l in [rad/s].
        seed: Seed of the noise.
    """

    def __init__(self, pitch_sigma: float, rate_sigma: float, seed: int = 0) -> None:
        self.pitch_sigma, self.rate_sigma, self.seed = pitch_sigma, rate_sigma, seed
        self._rng = np.random.default_rng(seed)

    def reset(self, observation: Observation) -> None:
        """Restart the noise."""
        del observation
        self._rng = np.random.default_rng(self.seed)

    def measure(self, observation: Observation) -> Observation:
        """Return the observation with noise added."""
        state = np.array(observation.state, dtype=np.float64)
        state[State.PHI] += self.pitch_sigma * self._rng.standard_normal()
        state[[State.DPHI, State.DTHETA_R, State.DTHETA_L]] += (
            self.rate_sigma * self._rng.standard_normal(3))
        return Observation(time=observation.time, state=state, ground=observation.ground,
                           slip=observation.slip, applied_torque=observation.applied_torque)


# --- stand-ins for the loop's sensing= and actuation_delay= ----------------------------------
class SensedController(ControllerWrapper):
    """A controller that sees ``sensing.measure(observation)`` instead of the observation.

    The stand-in for ``run_closed_loop(..., sensing=)`` on a loop without it: the
    sensing is reset on the first tick after [`reset`][twip.robustness.SensedController.reset] (the
    plant's reset
    observation).
    """

    def __init__(self, controller: Controller, sensing: Any) -> None:
        super().__init__(controller)
        self.sensing = sensing
        self._fresh = True

    def reset(self) -> None:
        """Reset the controller; the sensing is reset at the next tick."""
        super().reset()
        self._fresh = True

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Measure, then control."""
        if self._fresh:
            self.sensing.reset(observation)
            self._fresh = False
        return self.controller.control(self.sensing.measure(observation), reference)


class DelayedPlant:
    """A plant whose torques act ``delay`` seconds after they are commanded (exactly).

    The stand-in for ``run_closed_loop(..., actuation_delay=)``: a command given at the
    plant's time t acts from t + delay until the next command's activation; each step is
    split at the activation times, so the delay is exact to the plant's integration.

    Args:
        plant: The wrapped plant.
        delay: Actuation delay in [s], >= 0.
    """

    def __init__(self, plant: Plant, delay: float) -> None:
        if not (math.isfinite(delay) and delay >= 0.0):
            raise ParameterError("actuation_delay", delay, "a delay >= 0 s")
        self.plant, self.delay = plant, float(delay)
        self.params = plant.params
        self._queue: list[tuple[float, FloatArray]] = []

    @property
    def time(self) -> float:
        """Plant time in [s]."""
        return self.plant.time

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Reset the plant; the torque before the first command is zero."""
        self._queue = [(float(time) - 1.0, np.zeros(2))]
        return self.plant.reset(state, time)

    def observe(self) -> Observation:
        """Observe the wrapped plant."""
        return self.plant.observe()

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Queue ``tau`` for ``time + delay`` and step over ``duration`` in [s]."""
        t0 = self.plant.time
        t1 = t0 + duration
        self._queue.append((t0 + self.delay, np.asarray(tau, dtype=np.float64).copy()))
        tol = 1e-12 * max(1.0, abs(t1))
        edges = [t0, *(t for t, _ in self._queue if t0 + tol < t < t1 - tol), t1]
        observation = None
        for a, b in pairwise(edges):
            active = [u for t, u in self._queue if t <= a + tol]
            observation = self.plant.step(active[-1], b - a, pushes)
        # keep the command active at t1 and the later ones
        while len(self._queue) > 1 and self._queue[1][0] <= t1 + tol:
            self._queue.pop(0)
        assert observation is not None
        return observation


def _loop_accepts(name: str) -> bool:
    return name in inspect.signature(run_closed_loop).parameters


# --- one trial ---------------------------------------------------------------------------------
@dataclass
class TrialResult:
    """The outcome of one trial (one JSON line of the study).

    Attributes:
        controller, condition, plant, trial: What ran.
        success: Whether every criterion held.
        fell: Whether the robot fell; fall_time its time in [s] or None.
        recovered: Per 120 N push, whether it was recovered in time.
        constant_push_speed: max |v| over the last second of the constant push in [m/s].
        error: The exception that ended the run, or None.
        rejected: Measurements the estimator rejected.
        fallbacks: Ticks whose torque came from a fallback policy.
        wall_time: Wall time of the trial in [s].
        factors: Parameter factors of the plant (empty without spread).
        fall_reason: Why the robot counted as fallen (pitch or a lifted wheel), or None.
    """

    controller: str
    condition: str
    plant: str
    trial: int
    success: bool
    fell: bool
    fall_time: float | None
    recovered: list[bool]
    constant_push_speed: float
    error: str | None = None
    rejected: int = 0
    fallbacks: int = 0
    wall_time: float = 0.0
    factors: dict[str, float] = field(default_factory=dict)
    fall_reason: str | None = None

    @property
    def key(self) -> tuple[str, str, str, int]:
        """(controller, condition, plant, trial)."""
        return (self.controller, self.condition, self.plant, self.trial)


def judge(t: FloatArray, phi: FloatArray, v: FloatArray, pushes: Sequence[Push],
          fell: bool) -> tuple[bool, list[bool], float]:
    """Judge a trial on the true state: (success, recovered per short push, end speed).

    Args:
        t: Tick times in [s].
        phi: True pitch in [rad].
        v: True forward speed in [m/s].
        pushes: The pushes (those of 0.1 s are the impulses, the longest is the constant).
        fell: Whether the robot fell.
    """
    period = float(t[1] - t[0]) if len(t) > 1 else 0.01
    hold = round(RECOVERY_HOLD / period)
    ok = (np.abs(phi) < RECOVERY_PITCH) & (np.abs(v) < RECOVERY_SPEED)
    short = [p for p in pushes if p.duration < 1.0]
    long = [p for p in pushes if p.duration >= 1.0]
    recovered = []
    for p in short:
        window = np.flatnonzero((t >= p.end - 1e-9) & (t <= p.end + RECOVERY_DEADLINE + 1e-9))
        good = False
        for k in window:
            if k + hold <= len(ok) and np.all(ok[k:k + hold]):
                good = True
                break
        recovered.append(good)
    speed = 0.0
    for p in long:
        mask = (t >= p.end - 1.0 - 1e-9) & (t < p.end - 1e-9)
        speed = float(np.max(np.abs(v[mask]))) if np.any(mask) else math.inf
    success = (not fell) and all(recovered) and speed < CONSTANT_PUSH_SPEED
    return success, recovered, speed


def _trial_seed(trial: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([11, trial])


@dataclass
class TrialSetup:
    """The parts of one trial's closed loop, built from its seed (see `build_trial`).

    Attributes:
        condition: The row.
        plant: The plant the loop steps (wrapped in a `DelayedPlant` where the loop has no
            ``actuation_delay``).
        controller: The controller the loop calls (all wrappers applied).
        reference: The station-keeping reference.
        pushes: The trial's pushes.
        options: Further keyword arguments of
            [`run_closed_loop`][twip.closed_loop.run_closed_loop] (``sensing``,
            ``actuation_delay``).
        sensing: The loop's sensing (None for the true state).
        plant_params: The plant's (possibly spread) parameters.
        factors: The spread's factors per parameter (empty without spread).
    """

    condition: Condition
    plant: Plant
    controller: Any
    reference: CommandReference
    pushes: tuple[Push, ...]
    options: dict[str, Any]
    sensing: Any
    plant_params: RobotParams
    factors: dict[str, float]


def build_trial(controller: str, condition: str | Condition, trial: int,
                plant: str = "builtin", *, task: Scenario = STUDY_TASK,
                settings: Mapping[str, Mapping[str, Any]] | None = None) -> TrialSetup:
    """Build one trial's loop (arguments as [`run_trial`][twip.robustness.run_trial]).

    Raises:
        ConfigError: If the condition is unknown.
    """
    cond = CONDITIONS.get(condition) if isinstance(condition, str) else condition
    if cond is None:
        raise ConfigError(f"unknown condition {condition!r}; valid choices are: "
                          f"{', '.join(CONDITIONS)}")
    seeds = _trial_seed(trial).spawn(3)
    nominal = task.build_params()
    plant_params = nominal
    factors: dict[str, float] = {}
    if cond.spread:
        plant_params = draw_plant_params(nominal, np.random.default_rng(seeds[0]))
        factors = {n: getattr(plant_params, n) / getattr(nominal, n) for n in SPREAD_FIELDS}
    scenario = task.replace(seed=int(seeds[1].generate_state(1)[0]))
    pushes = tuple(p for p in scenario.build_pushes(nominal) if p.start < task.duration)
    noise_seed = int(seeds[2].generate_state(1)[0])
    if cond.sensing is not None and controller in GROUND_VARIANTS:
        settings = _ground_mpc_settings(controller, settings)
    ctrl = build_study_controller(controller, nominal, settings)
    sensing: Any = None
    latency = 0.0
    ground_control: dict[str, Any] = {}
    if cond.sensing is not None:
        sensor_settings = cond.sensing.replace(
            seed=noise_seed, estimate_wheel_radius=controller in WHEEL_RADIUS_VARIANTS)
        if controller in GROUND_VARIANTS:
            ground = dict(GROUND_SETTINGS)
            held = {"hold_speed": bool(ground.pop("hold_speed")),
                    "radius_hold": float(ground.pop("radius_hold")),
                    "radius_rollback": int(ground.pop("radius_rollback")),
                    "gyro_heading": bool(ground.pop("gyro_heading")),
                    "gyro_yaw": bool(ground.pop("gyro_yaw"))}
            for name in ("traction", "hold_observer", "hold_yaw", "grip_limit", "grip_in_plan",
                         "grip_on_slide"):
                ground_control[name] = bool(ground.pop(name))
            ground_control["rollback"] = int(ground.pop("rollback"))
            for name in ("grip_margin", "cone_margin", "grip_hold"):
                ground_control[name] = float(ground.pop(name))
            ground_control["cone_in_plan"] = bool(ground.pop("cone_in_plan"))
            ground_control["speed_in_plan"] = bool(ground.pop("speed_in_plan"))
            ground_control["single_support"] = str(ground.pop("single_support"))
            ground_control["cone_split"] = str(ground.pop("cone_split"))
            ground_control["speed_factor"] = float(ground.pop("speed_factor"))
            ground.pop("lean_limit")  # the MPC's (_ground_mpc_settings)
            ground.pop("horizon")
            grip = GripEstimate(floor=float(ground.pop("grip_floor")),
                                margin=float(ground.pop("grip_estimate_margin")),
                                restore=float(ground.pop("grip_restore")),
                                window=ground.pop("grip_window"))
            if bool(ground.pop("grip_estimate")):
                ground_control["grip_estimate"] = grip
            if bool(ground.pop("load_estimate")):
                ground_control["load_estimate"] = LoadEstimate(nominal)
            sensing = build_ground_sensing(sensor_settings, plant_params, nominal,
                                           detector=SlipDetector(nominal, **ground), **held)
        else:
            sensing = build_sensing(sensor_settings, plant_params, nominal)
        latency = cond.sensing.latency
    elif cond.noise is not None:
        sensing = GaussianNoise(*cond.noise, seed=noise_seed)
    if cond.compensate:
        ctrl = LatencyCompensator(ctrl, nominal, measurement_latency=latency,
                                  actuation_delay=cond.actuation_delay)
    # the delay the compensator knows is known to the observer's prediction as well
    ctrl = wrap_model_error(ctrl, nominal,
                            observer=cond.offset_free or controller in OFFSET_FREE_VARIANTS,
                            inertia_correction=controller in INERTIA_VARIANTS,
                            sensing=sensing)
    if isinstance(sensing, GroundAwareEstimator):
        ctrl = GroundAwareController(ctrl, sensing, nominal, **ground_control)
    # the rows on the true state: wheels in the air not trusted (as `twip run`), the
    # body's speed there (`twip run` holds the grounded one)
    contact = (default_sensing(plant, plant_params, airborne_speed="body")
               if cond.sensing is None else None)
    if contact is not None:
        sensing = contact if sensing is None else SensingChain(contact, sensing)
    the_plant: Plant = build_plant(plant, plant_params, dict(PLANT_SETTINGS.get(plant, {})))
    options: dict[str, Any] = {}
    loop_plant: Plant = the_plant
    loop_controller: Any = ctrl
    if sensing is not None:
        if _loop_accepts("sensing"):
            options["sensing"] = sensing
        else:
            loop_controller = SensedController(ctrl, sensing)
    if cond.actuation_delay:
        if _loop_accepts("actuation_delay"):
            options["actuation_delay"] = cond.actuation_delay
        else:
            loop_plant = DelayedPlant(the_plant, cond.actuation_delay)
    return TrialSetup(cond, loop_plant, loop_controller, build_study_reference(controller, nominal),
                      pushes, options, sensing, plant_params, factors)


def run_trial(controller: str, condition: str | Condition, trial: int,
              plant: str = "builtin", *, task: Scenario = STUDY_TASK,
              settings: Mapping[str, Mapping[str, Any]] | None = None) -> TrialResult:
    """Run one trial and judge it (the unit of work of the study).

    Args:
        controller: Controller name.
        condition: A [`Condition`][twip.robustness.Condition] or the name of one in
            [`CONDITIONS`][twip.robustness.CONDITIONS].
        trial: Trial index; seeds the pushes, the parameter draw and the noise.
        plant: Plant name, a key of [`PLANTS`][twip.plants.PLANTS] (``"builtin"``,
            ``"mujoco"``, ``"pybullet"``).
        task: The task.
        settings: Controller settings by controller name.

    Raises:
        ConfigError: If the condition is unknown.
    """
    setup = build_trial(controller, condition, trial, plant, task=task, settings=settings)
    cond, pushes, factors, sensing = setup.condition, setup.pushes, setup.factors, setup.sensing
    start = time.perf_counter()
    error = None
    try:
        log = run_closed_loop(setup.plant, setup.controller, setup.reference, task.duration,
                              pushes=pushes, initial_state=task.initial_state(),
                              **setup.options)
    except TwipError as exc:  # the run ended badly: a failure of this trial
        return TrialResult(controller, cond.name, plant, trial, False, False, None, [], math.inf,
                           error=f"{type(exc).__name__}: {exc}", factors=factors,
                           wall_time=time.perf_counter() - start)
    wall = time.perf_counter() - start
    error = getattr(log, "error", None)
    R = setup.plant_params.wheel_radius
    v = 0.5 * R * (log["dtheta_r"] + log["dtheta_l"])
    fell = bool(log.fell) or error is not None
    success, recovered, speed = judge(log["t"], log["phi"], v, pushes, fell)
    rejected = int(getattr(sensing, "rejected", 0) or 0)
    return TrialResult(
        controller=controller, condition=cond.name, plant=plant, trial=trial,
        success=bool(success), fell=bool(log.fell), fall_time=log.fall_time,
        recovered=recovered, constant_push_speed=speed,
        error=None if error is None else str(error), rejected=rejected,
        fallbacks=int(np.nansum(log["fallback"])), wall_time=wall, factors=factors,
        fall_reason=log.fall_reason,
    )


# --- the study -------------------------------------------------------------------------------
def wilson_interval(successes: int, trials: int, confidence: float = 0.95
                    ) -> tuple[float, float]:
    """Return the Wilson score interval (low, high) of a success rate (95 % by default).

    ``scipy.stats.binomtest(successes, trials).proportion_ci(method="wilson")``; no
    trials give (0, 1).
    """
    if trials <= 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    interval = binomtest(successes, trials).proportion_ci(confidence_level=confidence,
                                                          method="wilson")
    return (float(interval.low), float(interval.high))


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """Return the results in a JSON-lines file (none if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut off by an interrupted run
                continue
    return out


def _key(record: Mapping[str, Any]) -> tuple[str, str, str, int]:
    return (record["controller"], record["condition"], record["plant"], int(record["trial"]))


def _run_task(args: tuple[str, str, int, str]) -> dict[str, Any]:
    import warnings

    warnings.simplefilter("ignore", RuntimeWarning)
    controller, condition, trial, plant = args
    return asdict(run_trial(controller, condition, trial, plant))


def start_client(scheduler: str | None = None, workers: int = 2) -> Any:
    """Return a Dask client: to ``scheduler`` if given, else a new LocalCluster on 127.0.0.1.

    Raises:
        ImportError: If Dask distributed is not installed (names the extra).
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise ImportError("the robustness study needs Dask distributed: "
                          "pip install 'twip-mpc[study]' (dask[distributed])") from exc
    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", processes=True)
    return Client(cluster)


def run_study(
    path: str | Path,
    *,
    controllers: Iterable[str] = STUDY_CONTROLLERS,
    conditions: Iterable[str] = tuple(CONDITIONS),
    trials: int = 200,
    first_trial: int = 0,
    plants: Iterable[str] = ("builtin",),
    client: Any = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the missing trials on Dask and append each result to ``path`` as it finishes.

    Trials are interleaved (trial-major), so that every row grows evenly and an
    interrupted study leaves comparable rows.

    Args:
        path: JSON-lines file of results (created if missing; existing results kept).
        controllers: Controller names.
        conditions: Condition names (keys of [`CONDITIONS`][twip.robustness.CONDITIONS]).
        plants: Plant names.
        trials: Trials per row (indices ``first_trial .. first_trial + trials - 1``).
        first_trial: First trial index.
        client: A ``dask.distributed.Client``; None runs in this process (no Dask).
        progress: Called with each new result.

    Returns:
        The new results.
    """
    for name in conditions:
        if name not in CONDITIONS:
            raise ConfigError(f"unknown condition {name!r}; valid choices are: "
                              f"{', '.join(CONDITIONS)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    done = {_key(r) for r in read_results(path)}
    tasks = [(c, cond, i, p) for i in range(first_trial, first_trial + trials)
             for p in plants for cond in conditions for c in controllers
             if (c, cond, p, i) not in done]
    new: list[dict[str, Any]] = []

    def keep(record: dict[str, Any]) -> None:
        with path.open("a") as handle:
            handle.write(json.dumps(record) + "\n")
        new.append(record)
        if progress is not None:
            progress(record)

    if client is None:
        for task in tasks:
            keep(_run_task(task))
        return new
    from dask.distributed import as_completed

    futures = client.map(_run_task, tasks, pure=False)
    for future in as_completed(futures):
        keep(future.result())
    return new


def summarize(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Return one row per (plant, condition, controller): trials, successes, falls, Wilson."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["plant"], r["condition"], r["controller"]), []).append(r)
    order = {name: i for i, name in enumerate(CONDITIONS)}
    rows = []
    for (plant, condition, controller), rs in sorted(
            groups.items(), key=lambda kv: (kv[0][0], order.get(kv[0][1], 99), kv[0][2])):
        n = len(rs)
        wins = sum(bool(r["success"]) for r in rs)
        falls = sum(bool(r["fell"]) or r.get("error") is not None for r in rs)
        low, high = wilson_interval(wins, n)
        rows.append({"plant": plant, "condition": condition, "controller": controller,
                     "trials": n, "successes": wins, "falls": falls, "rate": wins / n,
                     "low": low, "high": high,
                     "wall_time": float(np.mean([r["wall_time"] for r in rs]))})
    return rows


def _percent(successes: int, trials: int) -> str:
    """A success rate in %, to one decimal where whole percents would round to 0 or 100."""
    text = f"{100 * successes / trials:.0f}"
    if text in ("0", "100") and 0 < successes < trials:
        text = f"{100 * successes / trials:.1f}"
    return text


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Return the summary as a markdown table: success % [Wilson 95 %] (falls) per cell."""
    controllers = sorted({r["controller"] for r in rows})
    keys = []
    for r in rows:
        if (r["plant"], r["condition"]) not in keys:
            keys.append((r["plant"], r["condition"]))
    cell = {(r["plant"], r["condition"], r["controller"]): r for r in rows}
    lines = ["| plant | condition | " + " | ".join(controllers) + " |",
             "|---|---|" + "---:|" * len(controllers)]
    for plant, condition in keys:
        cells = []
        for c in controllers:
            found = cell.get((plant, condition, c))
            cells.append("—" if found is None else
                         f"{_percent(found['successes'], found['trials'])} % "
                         f"[{100 * found['low']:.0f}, {100 * found['high']:.0f}] "
                         f"n={found['trials']}, {found['falls']} fell")
        lines.append(f"| {plant} | {condition} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def engine_disagreement(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Return how the plants (engines) disagree on the same trials, pair by pair.

    For each (condition, controller) and each pair of plants (a, b) that both ran it:
    the paired trials (the same trial index on both: the same pushes, parameters and
    noise), in how many the outcome differs (success on one, failure on the other), in
    how many exactly one of the two fell, and the median over the pairs where both
    finished of the constant-push speed's difference b − a in [m/s] (NaN if none).

    Args:
        records: Trial results (dicts as [`read_results`][twip.robustness.read_results] returns
            them).

    Returns:
        Rows with the keys ``condition``, ``controller``, ``plants`` (a, b), ``paired``,
        ``outcome_differs``, ``fall_differs``, ``median_speed_difference``.
    """
    by_key: dict[tuple[str, str], dict[str, dict[int, Mapping[str, Any]]]] = {}
    for r in records:
        row = by_key.setdefault((r["condition"], r["controller"]), {})
        row.setdefault(r["plant"], {})[int(r["trial"])] = r
    order = {name: i for i, name in enumerate(CONDITIONS)}
    out = []
    for (condition, controller), plants in sorted(
            by_key.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0][1])):
        names = sorted(plants)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                trials = sorted(set(plants[a]) & set(plants[b]))
                if not trials:
                    continue
                pairs = [(plants[a][k], plants[b][k]) for k in trials]
                speeds = [float(rb["constant_push_speed"]) - float(ra["constant_push_speed"])
                          for ra, rb in pairs
                          if math.isfinite(float(ra["constant_push_speed"]))
                          and math.isfinite(float(rb["constant_push_speed"]))]
                out.append({
                    "condition": condition, "controller": controller, "plants": (a, b),
                    "paired": len(pairs),
                    "outcome_differs": sum(bool(ra["success"]) != bool(rb["success"])
                                           for ra, rb in pairs),
                    "fall_differs": sum(bool(ra["fell"]) != bool(rb["fell"])
                                        for ra, rb in pairs),
                    "median_speed_difference": float(np.median(speeds)) if speeds else math.nan,
                })
    return out


def format_disagreement(rows: Sequence[Mapping[str, Any]]) -> str:
    """Return `engine_disagreement`'s rows as a markdown table."""
    lines = ["| condition | controller | plants a / b | paired | outcome differs | "
             "one fell | median Δ constant-push speed b − a [m/s] |",
             "|---|---|---|---:|---:|---:|---:|"]
    for r in rows:
        a, b = r["plants"]
        lines.append(f"| {r['condition']} | {r['controller']} | {a} / {b} | {r['paired']} | "
                     f"{r['outcome_differs']} | {r['fall_differs']} | "
                     f"{r['median_speed_difference']:+.3f} |")
    return "\n".join(lines)
