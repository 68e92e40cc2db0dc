"""The paper's experiments (Section IV) as data, by name, and how to run one.

A [`Scenario`][twip.scenarios.Scenario] is a frozen record: duration, initial pitch, pushes,
reference,
robot-parameter overrides, controller name and settings, and the seed of its random
pushes, and the plant it runs on (``"builtin"`` or ``"mujoco"``, see
[`twip.plants`][twip.plants]). [`SCENARIOS`][twip.scenarios.SCENARIOS] holds the built-in ones by
name; every scenario
can be saved to and loaded from TOML (a ``[scenario]`` table), and a run's
``config.toml`` (the scenario plus the full ``[robot]`` table, see
[`build_run_config`][twip.scenarios.build_run_config]) reproduces it exactly. Where the paper leaves
a choice open,
the definition's ``description`` says what was chosen.

[`run_scenario`][twip.scenarios.run_scenario] returns a [`ScenarioRun`][twip.scenarios.ScenarioRun]
holding the closed-loop log
([`RunLog`][twip.closed_loop.RunLog]).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.adapter import warn_if_default_controller
from twip.closed_loop import RunLog, run_closed_loop
from twip.config_io import (
    check_tables,
    read_toml,
    record_from_dict,
    record_to_dict,
    write_toml,
)
from twip.contact_sensing import default_sensing
from twip.control import Controller
from twip.controllers import CONTROLLERS, DEFAULT_CONTROLLER, build_controller
from twip.disturbances import Push, check_push_force
from twip.exceptions import ConfigError, ParameterError, ScenarioError
from twip.params import ROBOT_TABLE, RobotParams
from twip.paths import ArcPath, PurePursuitReference, build_yaw_rate_reference
from twip.plants import DEFAULT_PLANT, PLANTS, build_plant
from twip.references import (
    POSITION_REFERENCES,
    CommandReference,
    Profile,
    ReferenceGenerator,
    RelativePositions,
)
from twip.scenario_build import (
    build_loop_sensing,
    build_run_pushes,
    plant_name,
    wrap_run_controller,
)
from twip.scenario_build import push_scale as push_scale  # re-exported
from twip.scenario_build import scale_push_forces as scale_push_forces  # re-exported
from twip.simulation import Plant, make_state
from twip.tuning import MPC_FIELDS, Tuning, default_tuning

FloatArray = NDArray[np.float64]

#: TOML table that holds a scenario.
SCENARIO_TABLE: str = "scenario"
#: Push directions: the sign of the forward force, or a seeded random sign.
PUSH_DIRECTIONS: tuple[str, ...] = ("forward", "backward", "random")
#: Kinds of reference a scenario can ask for.
REFERENCE_KINDS: tuple[str, ...] = ("command", "path", "path-feedback")


def _check_number(name: str, value: object, *, minimum: float | None = None,
                  strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(name, value, "a finite number")
    value = float(value)
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ParameterError(name, value, f"a number {'>' if strict else '>='} {minimum:g}")
    return value


@dataclass(frozen=True)
class PushSpec:
    """A train of equal pushes at the given start times, as data.

    Attributes:
        times: Start time of each push in [s].
        force: Force magnitude in [N], horizontal, along the heading.
        duration: Duration of each push in [s].
        direction: ``"forward"``, ``"backward"``, or ``"random"`` (each push forward
            or backward with probability 1/2, drawn from the scenario's seed).
        height: Application point along the body's long axis in [m]; None for the
            top of the body, 2L.
        lateral_offset: Each push's point is offset sideways by a uniform random
            amount within ± this, in [m] (0: on the centre line).
    """

    times: tuple[float, ...]
    force: float
    duration: float
    direction: str = "forward"
    height: float | None = None
    lateral_offset: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.times, (str, bytes)) or not isinstance(self.times, (tuple, list)):
            raise ParameterError(
                "pushes.times", self.times,
                "a list of start times in [s], e.g. times = [0.2] for one push",
            )
        times = tuple(_check_number("pushes.times", t, minimum=0.0) for t in self.times)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "force", check_push_force("pushes.force", self.force))
        object.__setattr__(
            self,
            "duration",
            _check_number("pushes.duration", self.duration, minimum=0.0, strict=True),
        )
        if self.direction not in PUSH_DIRECTIONS:
            raise ParameterError("pushes.direction", self.direction, f"one of {PUSH_DIRECTIONS}")
        if self.height is not None:
            object.__setattr__(self, "height", _check_number("pushes.height", self.height))
        object.__setattr__(
            self,
            "lateral_offset",
            _check_number("pushes.lateral_offset", self.lateral_offset, minimum=0.0),
        )

    def build(self, params: RobotParams, rng: np.random.Generator) -> list[Push]:
        """Return the pushes, drawing random directions and offsets from ``rng``."""
        height = 2.0 * params.axle_to_com if self.height is None else self.height
        out = []
        for start in self.times:
            sign = {"forward": 1.0, "backward": -1.0}.get(self.direction)
            if sign is None:
                sign = 1.0 if rng.random() < 0.5 else -1.0
            offset = 0.0
            if self.lateral_offset:
                offset = rng.uniform(-self.lateral_offset, self.lateral_offset)
            out.append(
                Push(
                    force=(sign * self.force, 0.0, 0.0),
                    point=(0.0, float(offset), height),
                    start=start,
                    duration=self.duration,
                )
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        """Return the spec as a TOML-ready dict."""
        return record_to_dict(self)

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> PushSpec:
        """Build a spec from a dict (``times``, ``force`` and ``duration`` required)."""
        return record_from_dict(cls, mapping, where="[[scenario.pushes]]")


def _profile_to_dict(profile: Profile) -> dict[str, list[float]]:
    return {"times": list(profile.times), "values": list(profile.values)}


def _profile_from_dict(mapping: Any, where: str) -> Profile:
    if isinstance(mapping, Profile):
        return mapping
    if isinstance(mapping, (int, float)) and not isinstance(mapping, bool):
        return Profile.constant(float(mapping))
    return record_from_dict(Profile, mapping, where=where)


@dataclass(frozen=True)
class ReferenceSpec:
    """What the robot is asked to do.

    Attributes:
        kind: ``"command"``: forward-velocity and yaw-rate profiles;
            ``"path"``: the paper's open-loop conversion of ``path`` into a yaw-rate
            reference at constant speed (no position feedback);
            ``"path-feedback"``: pure pursuit on the measured position.
        forward_velocity: Forward-velocity command in [m/s] (kind ``"command"``).
        yaw_rate: Yaw-rate command in [rad/s] (kind ``"command"``).
        path: The path (path kinds).
        speed: Forward speed along the path in [m/s] (path kinds).
        start_time: Time the robot sets off along the path in [s] (path kinds).
        lookahead: Pure-pursuit lookahead in [m] (kind ``"path-feedback"``).
        position_reference: ``"relative"`` (the default): the position reference is the
            measured body position plus the commanded increments over the horizon (no
            position memory); ``"absolute"``: the integral of the command since t = 0
            (integral action: the robot returns to where it was pushed from). See
            [`twip.references.CommandReference`][twip.references.CommandReference].
    """

    kind: str = "command"
    forward_velocity: Profile = field(default_factory=Profile)
    yaw_rate: Profile = field(default_factory=Profile)
    path: ArcPath = field(default_factory=ArcPath)
    speed: float = 0.5
    start_time: float = 1.0
    lookahead: float = 0.4
    position_reference: str = "relative"

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ParameterError("reference.kind", self.kind, f"one of {REFERENCE_KINDS}")
        if self.position_reference not in POSITION_REFERENCES:
            raise ParameterError("reference.position_reference", self.position_reference,
                                 f"one of {', '.join(POSITION_REFERENCES)}")
        for name in ("speed", "start_time", "lookahead"):
            object.__setattr__(self, name, _check_number(f"reference.{name}", getattr(self, name)))

    @property
    def uses_path(self) -> bool:
        """Whether the reference follows [`path`][twip.scenarios.ReferenceSpec]."""
        return self.kind != "command"

    def build(self, params: RobotParams) -> ReferenceGenerator:
        """Return the reference generator for a robot of ``params``."""
        height = params.axle_to_com
        if self.kind == "command":
            return CommandReference.for_robot(params, self.forward_velocity, self.yaw_rate,
                                              position_reference=self.position_reference)
        if self.kind == "path":
            return dataclasses.replace(
                build_yaw_rate_reference(self.path, params, self.speed, self.start_time),
                position_reference=self.position_reference)
        generator = PurePursuitReference(self.path, self.speed, self.start_time,
                                         self.lookahead, height)
        if self.position_reference == "relative":
            # the positions relative to the measurement, as the controllers used to make them
            return RelativePositions(generator, params.wheel_radius, height)
        return generator

    def to_dict(self) -> dict[str, Any]:
        """Return the fields that matter for `kind` as a TOML-ready dict."""
        if self.kind == "command":
            return {
                "kind": self.kind,
                "forward_velocity": _profile_to_dict(self.forward_velocity),
                "yaw_rate": _profile_to_dict(self.yaw_rate),
                "position_reference": self.position_reference,
            }
        out: dict[str, Any] = {
            "kind": self.kind,
            "position_reference": self.position_reference,
            "speed": self.speed,
            "start_time": self.start_time,
            "path": self.path.to_dict(),
        }
        if self.kind == "path-feedback":
            out["lookahead"] = self.lookahead
        return out

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> ReferenceSpec:
        """Build a spec from a dict; missing keys take the defaults."""
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"[scenario.reference]: expected a table, got {mapping!r}")
        values = dict(mapping)
        for key in ("forward_velocity", "yaw_rate"):
            if key in values:
                values[key] = _profile_from_dict(values[key], f"[scenario.reference.{key}]")
        if "path" in values and not isinstance(values["path"], ArcPath):
            values["path"] = ArcPath.from_dict(values["path"])
        return record_from_dict(cls, values, where="[scenario.reference]")


@dataclass(frozen=True)
class Scenario:
    """One experiment: everything needed to run it again.

    Attributes:
        name: Short name (the registry key), e.g. ``"station-keeping"``.
        description: What the scenario shows and the choices made where the paper
            is silent.
        duration: Simulated duration in [s].
        initial_pitch: Pitch the robot is released at, at rest, in [rad].
        pushes: Push trains (see [`PushSpec`][twip.scenarios.PushSpec]).
        reference: What the robot is asked to do.
        robot: Overrides of [`RobotParams`][twip.params.RobotParams] fields (SI units).
        controller: Controller name, a key of
            [`twip.controllers.CONTROLLERS`][twip.controllers.CONTROLLERS].
        controller_settings: Settings per controller name (the one for
            [`controller`][twip.scenarios.Scenario] is used; a missing one means the defaults).
        seed: Seed of the random pushes.
        plant: Plant name, a key of [`twip.plants.PLANTS`][twip.plants.PLANTS].
        plant_settings: Settings per plant name (keyword arguments of its
            constructor; the one for [`plant`][twip.scenarios.Scenario] is used, a missing one means
            the
            defaults).
        scale_pushes: Scale every push force by the ratio of the robot's weight to the
            paper's robot's ([`push_scale`][twip.scenarios.push_scale]; 1 for the paper's robot),
            and the
            pushes' sideways offsets by the ratio of the tracks. The scenarios' pushes
            are sized for the paper's 20 kg robot with a 0.5 m track.
        sensing: Sensor, estimator and delay settings (the ``[scenario.sensing]``
            table, fields of [`twip.sensors.SensorSettings`][twip.sensors.SensorSettings]); empty:
            the
            controller sees the true state without delay.
        disturbance_observer: Wrap the controller in the offset-free
            [`twip.compensation.DisturbanceObserver`][twip.compensation.DisturbanceObserver] (on its
            own parameters): a
            constant force and pitch couple on the body are estimated from the
            prediction error and handed to ``set_disturbance``, which the DMD-MPC
            predicts and leans against (``disturbance_lean``). Only for a controller
            with ``set_disturbance`` (the DMD-MPC); others run without it. Not in the
            paper.
        observer_inertia_correction: The disturbance observer also carries three
            corrections of the mass matrix (``inertia_correction`` of
            [`DisturbanceObserver`][twip.compensation.DisturbanceObserver]): against a plant whose
            inertia, CoM height or wheel radius differ from the controller's. Only with
            ``disturbance_observer``.
        tuning: Overrides of the robot's tuning (the ``[tuning]`` table of a
            robot.toml; fields of [`Tuning`][twip.tuning.Tuning]); the rest derives
            from the robot ([`default_tuning`][twip.tuning.default_tuning]).
    """

    name: str
    description: str
    duration: float
    initial_pitch: float = 0.0
    pushes: tuple[PushSpec, ...] = ()
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    robot: Mapping[str, float] = field(default_factory=dict, hash=False)
    controller: str = DEFAULT_CONTROLLER
    controller_settings: Mapping[str, Mapping[str, Any]] = field(
        default_factory=dict, hash=False
    )
    seed: int = 0
    plant: str = DEFAULT_PLANT
    plant_settings: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, hash=False)
    scale_pushes: bool = True
    sensing: Mapping[str, Any] = field(default_factory=dict, hash=False)
    disturbance_observer: bool = False
    observer_inertia_correction: bool = False
    tuning: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError("scenario.name", self.name, "a non-empty string")
        object.__setattr__(
            self,
            "duration",
            _check_number("scenario.duration", self.duration, minimum=0.0, strict=True),
        )
        object.__setattr__(
            self, "initial_pitch", _check_number("scenario.initial_pitch", self.initial_pitch)
        )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError("scenario.seed", self.seed, "an integer >= 0")
        object.__setattr__(self, "pushes", tuple(self.pushes))
        object.__setattr__(self, "robot", dict(self.robot))
        object.__setattr__(self, "controller_settings", check_tables(
            self.controller_settings, "scenario.controller_settings", "the controller's settings"))
        if not isinstance(self.plant, str) or not self.plant:
            raise ParameterError("scenario.plant", self.plant, "a plant name")
        object.__setattr__(self, "plant_settings", check_tables(
            self.plant_settings, "scenario.plant_settings", "the plant's settings"))
        object.__setattr__(self, "sensing", dict(self.sensing))
        for name in ("scale_pushes", "disturbance_observer", "observer_inertia_correction"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"scenario.{name}", getattr(self, name), "true or false")
        if self.sensing:
            self.build_sensor_settings()  # validate now
        object.__setattr__(self, "tuning", dict(self.tuning))
        if self.tuning:
            default_tuning(RobotParams(), self.tuning)  # validate now
        if self.observer_inertia_correction and not self.disturbance_observer:
            raise ParameterError("scenario.observer_inertia_correction", True,
                                 "false, or disturbance_observer = true (it corrects the "
                                 "observer)")

    # --- building the run ----------------------------------------------------------------
    def build_params(self) -> RobotParams:
        """Return the robot parameters: the defaults with `robot` applied."""
        return RobotParams.from_dict(dict(self.robot))

    def build_pushes(self, params: RobotParams | None = None) -> tuple[Push, ...]:
        """Return the pushes, random parts drawn from `seed`, sorted by start."""
        params = params if params is not None else self.build_params()
        rng = np.random.default_rng(self.seed)
        pushes = [push for spec in self.pushes for push in spec.build(params, rng)]
        return tuple(sorted(pushes, key=lambda p: p.start))

    def build_reference(self, params: RobotParams | None = None) -> ReferenceGenerator:
        """Return the reference generator."""
        return self.reference.build(params if params is not None else self.build_params())

    def build_path(self) -> ArcPath | None:
        """Return the path the robot follows, or None."""
        return self.reference.path if self.reference.uses_path else None

    def settings(self) -> dict[str, Any]:
        """Return the settings of [`controller`][twip.scenarios.Scenario] (empty: the defaults)."""
        return dict(self.controller_settings.get(self.controller, {}))

    def build_controller(self, params: RobotParams | None = None) -> Controller:
        """Return a new controller [`controller`][twip.scenarios.Scenario] with `settings`."""
        params = params if params is not None else self.build_params()
        overrides = ({k: v for k, v in self.tuning.items() if k in MPC_FIELDS}
                     if self.controller == "dmd-mpc" else {})
        return build_controller(self.controller, params, {**overrides, **self.settings()})

    def build_tuning(self, params: RobotParams | None = None) -> Tuning:
        """Return the tuning of ``params`` (default: the scenario's robot), overrides applied."""
        return default_tuning(params if params is not None else self.build_params(), self.tuning)

    def build_plant(self, params: RobotParams | None = None) -> Plant:
        """Return a new plant `plant` with its settings and the robot parameters.

        Raises:
            ConfigError: If the plant is not registered or its settings are invalid.
            ImportError: If the plant needs a missing optional package (MuJoCo).
        """
        params = params if params is not None else self.build_params()
        return build_plant(self.plant, params, dict(self.plant_settings.get(self.plant, {})))

    def build_sensor_settings(self) -> Any:
        """Return the [`twip.sensors.SensorSettings`][twip.sensors.SensorSettings] of `sensing`.

        Raises:
            ConfigError: On an unknown key.
            ParameterError: On an invalid value.
        """
        from twip.sensors import SensorSettings

        return SensorSettings.from_dict(dict(self.sensing))

    def initial_state(self) -> NDArray[np.float64]:
        """Return the full initial state (9,): at rest, pitched by `initial_pitch`."""
        return make_state(self.initial_pitch)

    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def with_overrides(
        self,
        *,
        controller: str | None = None,
        seed: int | None = None,
        duration: float | None = None,
        solver: str | None = None,
        plant: str | None = None,
    ) -> Scenario:
        """Return a copy with command-line overrides applied.

        ``solver`` is written into the settings of the (possibly new) controller as
        ``settings["solver"]``.

        Raises:
            ConfigError: If ``controller`` or ``plant`` is not registered.
        """
        changes: dict[str, Any] = {}
        if controller is not None:
            if controller not in CONTROLLERS:
                raise ConfigError(
                    f"unknown controller {controller!r}; valid choices are: "
                    f"{', '.join(sorted(CONTROLLERS))}"
                )
            changes["controller"] = controller
        if plant is not None:
            if plant not in PLANTS:
                raise ConfigError(
                    f"unknown plant {plant!r}; valid choices are: {', '.join(sorted(PLANTS))}"
                )
            changes["plant"] = plant
        if seed is not None:
            changes["seed"] = seed
        if duration is not None:
            changes["duration"] = duration
        scenario = self.replace(**changes) if changes else self
        if solver is not None:
            settings = {k: dict(v) for k, v in scenario.controller_settings.items()}
            settings.setdefault(scenario.controller, {})["solver"] = solver
            scenario = scenario.replace(controller_settings=settings)
        return scenario

    # --- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Return the scenario as a TOML-ready dict (the ``[scenario]`` table)."""
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "initial_pitch": self.initial_pitch,
            "seed": self.seed,
            "controller": self.controller,
            "plant": self.plant,
            "reference": self.reference.to_dict(),
        }
        if self.pushes:
            out["pushes"] = [spec.to_dict() for spec in self.pushes]
        if self.robot:
            out["robot"] = dict(self.robot)
        if self.controller_settings:
            out["controller_settings"] = {k: dict(v) for k, v in self.controller_settings.items()}
        if self.plant_settings:
            out["plant_settings"] = {k: dict(v) for k, v in self.plant_settings.items()}
        if not self.scale_pushes:
            out["scale_pushes"] = False
        if self.sensing:
            out["sensing"] = self.build_sensor_settings().to_dict()
        if self.disturbance_observer:
            out["disturbance_observer"] = True
        if self.observer_inertia_correction:
            out["observer_inertia_correction"] = True
        if self.tuning:
            out["tuning"] = dict(self.tuning)
        return out

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> Scenario:
        """Build a scenario from a ``[scenario]`` table.

        Raises:
            ConfigError: On unknown or missing keys.
            ParameterError: On invalid values.
        """
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"[{SCENARIO_TABLE}]: expected a table, got {mapping!r}")
        values = dict(mapping)
        if "pushes" in values:
            pushes = values["pushes"]
            if not isinstance(pushes, list):
                raise ConfigError(
                    "[scenario] pushes: expected an array of tables [[scenario.pushes]]"
                )
            values["pushes"] = tuple(PushSpec.from_dict(p) for p in pushes)
        if "reference" in values:
            values["reference"] = ReferenceSpec.from_dict(values["reference"])
        for key in ("robot", "controller_settings", "plant_settings", "sensing"):
            if key in values and not isinstance(values[key], Mapping):
                raise ConfigError(f"[scenario.{key}]: expected a table, got {values[key]!r}")
        return record_from_dict(cls, values, where=f"[{SCENARIO_TABLE}]")

    def to_toml(self, path: str | Path) -> None:
        """Write the scenario to ``path`` as a ``[scenario]`` table."""
        write_toml(path, {SCENARIO_TABLE: self.to_dict()})

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Read a scenario from a TOML file's ``[scenario]`` table.

        A ``[robot]`` table, as in a run's ``config.toml``, replaces the scenario's
        robot overrides (it holds every parameter of the run).

        Raises:
            ConfigError: If the file cannot be read or has no ``[scenario]`` table.
        """
        document = read_toml(path)
        if SCENARIO_TABLE not in document:
            raise ConfigError(
                f"config file {str(path)!r} has no [{SCENARIO_TABLE}] table; "
                f"tables found: {', '.join(document) or 'none'}. Add [{SCENARIO_TABLE}] with "
                f'name = "station-keeping" (or another built-in scenario: {", ".join(SCENARIOS)})'
                f" to run this file's settings in that scenario"
            )
        scenario = cls.from_dict(inherit_builtin(document[SCENARIO_TABLE]))
        if ROBOT_TABLE in document:
            robot = document[ROBOT_TABLE]
            RobotParams.from_dict(robot)  # validate now, with the [robot] table's name
            scenario = scenario.replace(robot=dict(robot))
        return scenario


# --- the built-in scenarios ----------------------------------------------------------------
_STATION_KEEPING = Scenario(
    name="station-keeping",
    description=(
        "Fig. 2/3: balance in place after release at phi = 0.1 rad; 120 N pushes for "
        "100 ms at the top of the body (0, y, 2L) every 2 s from t = 2 s to t = 12 s "
        "inclusive (6 pushes; 'until t = 12 s' read as including 12 s), each forward or "
        "backward at random and offset sideways uniformly within +-0.03 m (a yaw "
        "disturbance), seeded; then a constant 25 N forward push at the top of the body "
        "from 14 s to 18 s; 20 s in all. Station keeping holds its ground offset-free: "
        "the disturbance observer (twip.compensation) estimates the constant force and "
        "pitch couple on the body (the push, and the friction the model lacks), the "
        "MPC predicts them and (19) leans against them (disturbance_lean), so the robot "
        "stops under the 25 N push instead of rolling with it; positions are the "
        "paper's relative ones (with absolute ones the robot drives back after each "
        "push and is still moving at the next)."
    ),
    duration=20.0,
    initial_pitch=0.1,
    pushes=(
        PushSpec(
            times=(2.0, 4.0, 6.0, 8.0, 10.0, 12.0),
            force=120.0,
            duration=0.1,
            direction="random",
            lateral_offset=0.03,
        ),
        PushSpec(times=(14.0,), force=25.0, duration=4.0, direction="forward"),
    ),
    disturbance_observer=True,
)

_VELOCITY_TRACKING = Scenario(
    name="velocity-tracking",
    description=(
        "Fig. 4: forward-velocity steps of 0.45 m/s at 1, 3 and 5 s up to 1.35 m/s, held "
        "until 8 s and ramped to zero by 9 s; from 11 s a constant -0.5 m/s to the end "
        "with a triangular yaw-rate reference from 0 at 11 s to a peak of 0.5 rad/s at "
        "15 s and back to 0 at 19 s (the amplitude is not in the paper); motor viscous "
        "friction 0.05 N m s/rad and the rolling resistance (reacted by the ground, so "
        "the body leans into the motion at constant speed: 0.94 deg at 1.4 m/s) in the "
        "plant; 20 s."
    ),
    duration=20.0,
    reference=ReferenceSpec(
        kind="command",
        forward_velocity=Profile(
            (0.0, 1.0, 1.0, 3.0, 3.0, 5.0, 5.0, 8.0, 9.0, 11.0, 11.0),
            (0.0, 0.0, 0.45, 0.45, 0.9, 0.9, 1.35, 1.35, 0.0, 0.0, -0.5),
        ),
        yaw_rate=Profile((0.0, 11.0, 15.0, 19.0), (0.0, 0.0, 0.5, 0.0)),
    ),
)

_PATH_DESCRIPTION = (
    "four quarter circles of radius 1.43 m, left, right, right, left, from the origin "
    "heading +x (an S-like bump 5.72 m long and 2.86 m high; the paper's Fig. 5 shape "
    "is not in the text), driven at 0.5 m/s from t = 1 s (8.98 m, 18 s), then stop; 21 s."
)

_PATH_FOLLOWING = Scenario(
    name="path-following",
    description=(
        "Fig. 5/6: the path converted open loop into a yaw-rate reference of +-v/r "
        "per arc, no position feedback (like the paper): " + _PATH_DESCRIPTION
    ),
    duration=21.0,
    reference=ReferenceSpec(kind="path", path=ArcPath(), speed=0.5, start_time=1.0),
)

_PATH_FOLLOWING_FEEDBACK = Scenario(
    name="path-following-feedback",
    description=(
        "Fig. 5/6 with position feedback (not in the paper): pure pursuit on the "
        "measured x, y with a 0.4 m lookahead sets the yaw-rate reference: " + _PATH_DESCRIPTION
    ),
    duration=21.0,
    reference=ReferenceSpec(
        kind="path-feedback", path=ArcPath(), speed=0.5, start_time=1.0, lookahead=0.4
    ),
)

#: Slope of the ``incline`` scenario in [rad] (5°).
INCLINE_SLOPE: float = math.radians(5.0)

_INCLINE = Scenario(
    name="incline",
    description=(
        "Section IV-A's claim that resisting a constant push means operating on an "
        "inclined plane (not a figure of the paper): on a 5 deg slope rising along +x, "
        "released at rest upright in the world (phi = 5 deg from the plane's normal), "
        "climb at 0.5 m/s (ramps of 1 s from 1 s and 6 s), stop and hold from 7 s to "
        "11 s, descend at -0.5 m/s from 12 s, stop at 17 s; 20 s. The controller's "
        "model is flat: the slope acts on it as a constant push. Absolute position "
        "reference and friction feedforward, as in station-keeping. State in the "
        "plane's coordinates (x along the slope)."
    ),
    duration=20.0,
    initial_pitch=INCLINE_SLOPE,
    reference=ReferenceSpec(
        kind="command",
        forward_velocity=Profile(
            (0.0, 1.0, 2.0, 6.0, 7.0, 11.0, 12.0, 16.0, 17.0),
            (0.0, 0.0, 0.5, 0.5, 0.0, 0.0, -0.5, -0.5, 0.0),
        ),
        position_reference="absolute",
    ),
    controller_settings={"dmd-mpc": {"friction_feedforward": True}},
    plant_settings={"builtin": {"incline": INCLINE_SLOPE}, "mujoco": {"incline": INCLINE_SLOPE},
                    "pybullet": {"incline": INCLINE_SLOPE}},
)

#: The built-in scenarios by name.
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (_STATION_KEEPING, _VELOCITY_TRACKING, _PATH_FOLLOWING, _PATH_FOLLOWING_FEEDBACK,
              _INCLINE)
}


def inherit_builtin(table: Any) -> Any:
    """Return a ``[scenario]`` table completed from the built-in scenario it names.

    A partial scenario file, ``name = "station-keeping"`` and a few keys, inherits every
    key it leaves out from the built-in scenario of that name; sub-tables (``reference``,
    ``robot``, ``controller_settings``, ``plant_settings``) are merged key by key, arrays
    (``pushes``) are replaced whole (``pushes = []`` for none). A table whose name is
    not built in is returned unchanged (it must then give every required key).
    """
    if not isinstance(table, Mapping) or table.get("name") not in SCENARIOS:
        return table
    return _merge(SCENARIOS[table["name"]].to_dict(), table)


def inherited_keys(table: Any) -> tuple[str, ...]:
    """Return the top-level keys a ``[scenario]`` table inherits (see `inherit_builtin`)."""
    if not isinstance(table, Mapping) or table.get("name") not in SCENARIOS:
        return ()
    return tuple(k for k in SCENARIOS[table["name"]].to_dict() if k not in table)


def _merge(base: Mapping[str, Any], overlay: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def register_scenario(scenario: Scenario, *, overwrite: bool = False) -> None:
    """Add ``scenario`` to [`SCENARIOS`][twip.scenarios.SCENARIOS] under its name.

    Raises:
        ScenarioError: If the name is taken and ``overwrite`` is False.
    """
    if scenario.name in SCENARIOS and not overwrite:
        raise ScenarioError(f"a scenario named {scenario.name!r} is already registered")
    SCENARIOS[scenario.name] = scenario


def get_scenario(name: str) -> Scenario:
    """Return the registered scenario ``name``.

    Raises:
        ScenarioError: If there is none (the message lists the valid names).
    """
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ScenarioError(
            f"unknown scenario {name!r}; valid choices are: {', '.join(SCENARIOS)}"
        ) from None


@dataclass
class ScenarioRun:
    """A finished run of a scenario and what it was built from.

    Attributes:
        scenario: The scenario as run (overrides applied;
            [`Scenario.plant`][twip.scenarios.Scenario] names
            the plant it ran on).
        params: Robot parameters of the plant and the controller.
        pushes: The pushes that start within the duration, random parts drawn.
        path: The path, or None.
        controller: The controller after the run.
        log: The closed-loop log, with the slip speeds.
        plant: The plant after the run.
        push_scale: Factor applied to the scenario's push forces
            ([`push_scale`][twip.scenarios.push_scale]).
        sensing: The sensing between plant and controller (None: perfect); on MuJoCo
            a [`twip.contact_sensing.ContactAwareSensing`][twip.contact_sensing.ContactAwareSensing]
            by default.
        actuation: The stage between controller and plant (None, the default: the
            torques pass; e.g. an
            [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive], opt-in).
    """

    scenario: Scenario
    params: RobotParams
    pushes: tuple[Push, ...]
    path: ArcPath | None
    controller: Controller
    log: RunLog
    plant: Plant | None = None
    push_scale: float = 1.0
    sensing: Any = None
    actuation: Any = None


def scenario_sensing(scenario: Scenario, plant_params: RobotParams, controller: Controller
                     ) -> tuple[Any, float, Controller]:
    """Return ``(sensing, actuation_delay, controller)`` for a scenario's ``[sensing]`` table.

    The sensing is None for the true state; the controller is wrapped by a
    [`LatencyCompensator`][twip.compensation.LatencyCompensator] when
    ``compensate_latency`` is set (see
    [`build_loop_sensing`][twip.scenario_build.build_loop_sensing]). For
    [`run_scenario`][twip.scenarios.run_scenario] to pass on to the loop (``sensing=``,
    ``actuation_delay=``).
    """
    settings = scenario.build_sensor_settings() if scenario.sensing else None
    return build_loop_sensing(settings, plant_params, scenario.build_params(), controller)


def run_scenario(
    scenario: Scenario,
    *,
    plant: Plant | None = None,
    controller: Controller | None = None,
    progress: Callable[[float, float], None] | None = None,
    **loop_options: Any,
) -> ScenarioRun:
    """Build and run a scenario in the closed loop.

    The parts are built in the order of [`twip.scenario_build`][twip.scenario_build]
    (plant, controller, pushes, sensing, model-error wrappers), then
    [`run_closed_loop`][twip.closed_loop.run_closed_loop] runs them.

    Args:
        scenario: The scenario.
        plant: The plant; built by [`Scenario.build_plant`][twip.scenarios.Scenario.build_plant]
            (the plant
            [`Scenario.plant`][twip.scenarios.Scenario] with the scenario's robot parameters) if
            None. A
            given built-in or MuJoCo plant sets the plant name of the returned
            scenario.
        controller: The controller; built from the scenario if None.
        progress: Called after every tick with ``(time, duration)`` in [s].
        **loop_options: Further keyword arguments of
            [`run_closed_loop`][twip.closed_loop.run_closed_loop] (``sensing``, ``actuation``
            (none by default, e.g. an
            [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive]), ``actuation_delay``,
            ``clock``, ``observers``).

    Raises:
        ConfigError: If the scenario's plant is not registered.
        ImportError: If the plant needs a missing optional package (MuJoCo).
    """
    params = scenario.build_params()
    if plant is None:
        plant = scenario.build_plant(params)
    else:
        name = plant_name(plant, scenario.plant)
        if name != scenario.plant:
            scenario = scenario.replace(plant=name)
    controller = controller if controller is not None else scenario.build_controller(params)
    # the robot the plant simulates (an imported model knows its own parameters)
    robot = getattr(plant, "params", params)
    warn_if_default_controller(getattr(controller, "params", None), robot)
    tuning = scenario.build_tuning(robot)  # pushes: in the simulated robot's scales
    pushes, scale = build_run_pushes(scenario.build_pushes(params), scenario.duration, tuning,
                                     scale_pushes=scenario.scale_pushes)
    if scenario.sensing and loop_options.get("sensing") is None:  # [scenario.sensing]
        sensing, delay, controller = scenario_sensing(scenario, plant.params, controller)
        loop_options = {**loop_options, "sensing": sensing}
        loop_options.setdefault("actuation_delay", delay)
    controller = wrap_run_controller(
        controller, params, observer=scenario.disturbance_observer,
        inertia_correction=scenario.observer_inertia_correction,
        sensing=loop_options.get("sensing"),
        tuning=scenario.build_tuning(getattr(controller, "params", params)))
    if loop_options.get("sensing") is None:  # MuJoCo runs: do not trust wheels in the air
        loop_options["sensing"] = default_sensing(scenario.plant, robot)
    path = scenario.build_path()
    log = run_closed_loop(
        plant,
        controller,
        scenario.build_reference(params),
        scenario.duration,
        pushes=pushes,
        initial_state=scenario.initial_state(),
        progress=progress,
        path=path,
        **loop_options,
    )
    return ScenarioRun(scenario, params, pushes, path, controller, log, plant, push_scale=scale,
                       sensing=loop_options["sensing"], actuation=loop_options.get("actuation"))


def resolved_settings(controller: Controller, fallback: Mapping[str, Any]) -> dict[str, Any]:
    """Return the controller's full settings (its ``config`` record), else ``fallback``."""
    config = getattr(controller, "config", None)
    if config is not None and dataclasses.is_dataclass(config) and not isinstance(config, type):
        return record_to_dict(config)
    return dict(fallback)


def build_run_config(run: ScenarioRun) -> dict[str, Any]:
    """Return the document of a run's ``config.toml``: ``[scenario]`` and ``[robot]``.

    The active controller's settings are its full resolved settings, and ``[robot]``
    holds every parameter, so that ``twip run --config config.toml`` repeats the run
    exactly even if defaults change.
    """
    scenario = run.scenario
    settings = {k: dict(v) for k, v in scenario.controller_settings.items()}
    settings[scenario.controller] = resolved_settings(run.controller, scenario.settings())
    scenario = scenario.replace(controller_settings=settings)
    return {SCENARIO_TABLE: scenario.to_dict(), ROBOT_TABLE: run.params.to_dict()}
