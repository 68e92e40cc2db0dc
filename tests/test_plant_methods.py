"""The compiled RK45 integrator (the plant's default) equals solve_ivp's RK45 on every scenario."""

from __future__ import annotations

import numpy as np
import pytest

from twip.params import RobotParams
from twip.scenarios import SCENARIOS, run_scenario
from twip.simulation import TWIPPlant

#: The plant state columns of the log compared between the two integrators.
STATE_COLUMNS = ("x", "y", "psi", "phi", "theta_r", "theta_l", "dphi", "dtheta_r", "dtheta_l")


def test_default_method_is_the_compiled_rk45() -> None:
    """TWIPPlant integrates with RK45-compiled unless told otherwise; solve_ivp stays selectable."""
    assert TWIPPlant().method == "RK45-compiled"
    assert TWIPPlant(RobotParams(), method="RK45").method == "RK45"


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_compiled_rk45_equals_solve_ivp_on_every_scenario(name: str) -> None:
    """The whole closed-loop run agrees with solve_ivp RK45 to 1e-6 in every state column.

    1e-6 of the column's largest magnitude (at least 1): the integrators' own relative
    tolerance. They choose their first step differently, so they agree to the
    integration tolerance, not to rounding, and an error made while a wheel spins at
    17 rad/s during a 120 N push persists after it slows (station keeping: 4e-6 rad/s).
    """
    runs = {}
    for method in ("RK45", "RK45-compiled"):
        settings = dict(SCENARIOS[name].plant_settings.get("builtin", {}), method=method)
        scenario = SCENARIOS[name].replace(plant="builtin",
                                           plant_settings={"builtin": settings})
        runs[method] = run_scenario(scenario).log
    a, b = runs["RK45"], runs["RK45-compiled"]
    assert len(a["t"]) == len(b["t"]) and a.fell == b.fell
    for column in STATE_COLUMNS:
        scale = max(1.0, float(np.max(np.abs(a[column]))))
        np.testing.assert_allclose(b[column], a[column], rtol=0, atol=1e-6 * scale,
                                   err_msg=column)
