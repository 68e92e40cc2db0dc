"""Fill twip's kernel cache: what the background worker of a first ``twip run`` runs.

Kept apart from `twip._jit` (which every compiled module imports) because it runs a
scenario: importing the scenarios from `twip._jit` would close an import circle.
"""

from __future__ import annotations

from twip import _jit


def warm_cache() -> None:
    """Compile what a run needs into the cache, then mark the folder warm.

    Runs 0.05 s of station keeping on the built-in plant (the DMD-MPC step, the
    disturbance observer, the plant), then on MuJoCo if it is installed. The
    background worker of a first ``twip run`` calls it;
    ``python -c "import twip._warmup as w; w.warm_cache()"`` does the same by hand.
    """
    import dataclasses
    import importlib.util

    from twip.scenarios import SCENARIOS, run_scenario

    scenario = dataclasses.replace(SCENARIOS["station-keeping"], duration=0.05)
    run_scenario(scenario)
    if importlib.util.find_spec("mujoco") is not None:
        run_scenario(scenario.replace(plant="mujoco"))
    if _jit.CACHE_FOLDER is not None:
        (_jit.CACHE_FOLDER / _jit.WARM_STAMP).write_text("compiled\n")
