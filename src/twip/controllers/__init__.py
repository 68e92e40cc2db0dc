"""Controllers behind the [`twip.control.Controller`][twip.control.Controller] protocol, by name.

[`CONTROLLERS`][twip.controllers.CONTROLLERS] maps a name to a factory ``factory(params, settings)
-> Controller``;
[`build_controller`][twip.controllers.build_controller] looks a name up and builds it. ``"dmd-mpc"``
(the paper's
controller, [`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC]) is the default and is imported lazily,
so that
the baselines work without it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from twip.control import Controller
from twip.controllers.lqr import LQRConfig, LQRController
from twip.exceptions import ConfigError
from twip.params import RobotParams

#: A controller factory: robot parameters and a settings dict in, a controller out.
ControllerFactory = Callable[[RobotParams, dict[str, Any]], Controller]

#: Name of the controller used when none is given: the paper's DMD-MPC.
DEFAULT_CONTROLLER: str = "dmd-mpc"


def _build_lqr(params: RobotParams, settings: dict[str, Any]) -> Controller:
    return LQRController(params, LQRConfig.from_dict(settings))


# --- dmd-mpc: lazy import slot --------------------------------------------------------
# The paper's controller lives in twip/mpc.py as DMDMPC(params, config) with
# config = twip.mpc.MPCConfig.from_dict(settings). It is imported here, at build time,
# so that the registry, the CLI and the LQR work before and without it.
def _build_dmd_mpc(params: RobotParams, settings: dict[str, Any]) -> Controller:
    try:
        from twip.mpc import DMDMPC, MPCConfig
    except ImportError as exc:
        if exc.name not in ("twip.mpc", None):
            raise
        raise ConfigError(
            "controller 'dmd-mpc' is not available: twip.mpc (DMDMPC, MPCConfig) cannot be "
            f"imported ({exc}); use --controller lqr"
        ) from exc
    from twip.tuning import mpc_defaults

    # the robot's tuning (twip.tuning: the paper's values for the paper's robot) where
    # the settings leave a value out
    return DMDMPC(params, MPCConfig.from_dict({**mpc_defaults(params), **settings}))


def _build_wholebody_mpc(params: RobotParams, settings: dict[str, Any]) -> Controller:
    from twip.controllers.wholebody_mpc import build_wholebody_mpc

    return build_wholebody_mpc(params, settings)


def _build_dmd_mpc_cvxpy(params: RobotParams, settings: dict[str, Any]) -> Controller:
    from twip.controllers.cvxpy_dmd import build_cvxpy_dmd_mpc

    return build_cvxpy_dmd_mpc(params, settings)


#: Registered controllers by name.
CONTROLLERS: dict[str, ControllerFactory] = {
    "dmd-mpc": _build_dmd_mpc,
    "dmd-mpc-cvxpy": _build_dmd_mpc_cvxpy,
    "lqr": _build_lqr,
    "wholebody-mpc": _build_wholebody_mpc,
}


def build_controller(
    name: str, params: RobotParams, settings: dict[str, Any] | None = None
) -> Controller:
    """Return a new controller by name.

    Args:
        name: A key of [`CONTROLLERS`][twip.controllers.CONTROLLERS].
        params: Robot parameters the controller is designed for.
        settings: Controller settings (weights, solver, ...); the defaults if None.

    Raises:
        ConfigError: If ``name`` is not registered (the message lists the valid names),
            or if the settings are invalid for that controller.
    """
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise ConfigError(
            f"unknown controller {name!r}; valid choices are: {', '.join(sorted(CONTROLLERS))}"
        ) from None
    return factory(params, dict(settings or {}))


__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROLLER",
    "ControllerFactory",
    "LQRConfig",
    "LQRController",
    "build_controller",
]
