"""twip: model predictive control of two-wheeled inverted pendulum robots.

An implementation of Shen & Hong, *Model Predictive Control Using Dynamic Model
Decomposition Applied to Two-Wheeled Inverted Pendulum Mobile Robot*: a full-order
3-D simulator, the decomposed body and wheel models, and the quadratic-programming
MPC that uses the wheel reaction forces as inputs.
"""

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
from twip.simulation import Observation, Plant, TWIPPlant, make_state

__version__ = "0.1.0"

__all__ = [
    "INPUT_MATRIX",
    "ConfigError",
    "GroundForces",
    "Observation",
    "ParameterError",
    "Plant",
    "Push",
    "RobotParams",
    "ScenarioError",
    "ShapeError",
    "SolverError",
    "State",
    "TWIPModel",
    "TWIPPlant",
    "TwipError",
    "__version__",
    "make_state",
]
