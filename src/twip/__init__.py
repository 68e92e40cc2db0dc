"""twip: model predictive control of two-wheeled inverted pendulum robots.

An implementation of Shen & Hong, *Model Predictive Control Using Dynamic Model
Decomposition Applied to Two-Wheeled Inverted Pendulum Mobile Robot*: a full-order
3-D simulator, the decomposed body and wheel models, and the quadratic-programming
MPC that uses the wheel reaction forces as inputs.
"""

from twip.closed_loop import RunLog, run_closed_loop
from twip.controllers import CONTROLLERS, LQRController, build_controller
from twip.disturbances import Push
from twip.exceptions import (
    ConfigError,
    ParameterError,
    ScenarioError,
    ShapeError,
    SolverError,
    TwipError,
)
from twip.model import INPUT_MATRIX, GroundForces, State, TWIPModel
from twip.params import RobotParams
from twip.paths import ArcPath
from twip.scenarios import SCENARIOS, Scenario, get_scenario, run_scenario
from twip.simulation import Observation, Plant, TWIPPlant, make_state

#: The package's version (the one source: pyproject.toml reads it from here).
__version__ = "0.2.0"
#: The name of the distribution on the package index (``pip install twip-mpc``); the
#: import package and the command are ``twip``. ``twip`` on the index is an unrelated project.
DISTRIBUTION: str = "twip-mpc"

__all__ = [
    "CONTROLLERS",
    "DISTRIBUTION",
    "INPUT_MATRIX",
    "SCENARIOS",
    "ArcPath",
    "ConfigError",
    "GroundForces",
    "LQRController",
    "Observation",
    "ParameterError",
    "Plant",
    "Push",
    "RobotParams",
    "RunLog",
    "Scenario",
    "ScenarioError",
    "ShapeError",
    "SolverError",
    "State",
    "TWIPModel",
    "TWIPPlant",
    "TwipError",
    "__version__",
    "build_controller",
    "get_scenario",
    "make_state",
    "run_closed_loop",
    "run_scenario",
]
