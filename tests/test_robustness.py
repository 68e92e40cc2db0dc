"""Tests of the robustness study: parameter draws, judging, intervals, Dask = local."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twip.disturbances import Push
from twip.exceptions import ConfigError
from twip.params import RobotParams
from twip.robustness import (
    SPREAD_FIELDS,
    draw_plant_params,
    format_table,
    judge,
    read_results,
    run_study,
    run_trial,
    summarize,
    wilson_interval,
)


def test_parameter_draws_are_rigid_bodies_within_the_spread():
    """Every draw is a valid robot and each spread field is within ±20 % of nominal."""
    nominal = RobotParams(body_inertia_xx=1.0, body_inertia_yy=0.6, body_inertia_zz=0.45)
    rng = np.random.default_rng(0)
    for _ in range(300):
        params = draw_plant_params(nominal, rng)  # RobotParams validates the triple
        for name in SPREAD_FIELDS:
            assert 0.8 <= getattr(params, name) / getattr(nominal, name) <= 1.2
    assert params.wheel_distance == nominal.wheel_distance


def test_wilson_interval_known_values():
    """Wilson 95 % intervals: 0/10 -> [0, 0.278], 10/10 -> [0.722, 1], 50/100 symmetric."""
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)
    low, high = wilson_interval(10, 10)
    assert low == pytest.approx(0.7225, abs=1e-4) and high == pytest.approx(1.0)
    low, high = wilson_interval(50, 100)
    assert 0.5 - low == pytest.approx(high - 0.5)


@settings(max_examples=200, deadline=None)
@given(data=st.data(), trials=st.integers(1, 10_000))
def test_wilson_interval_is_the_closed_form_score_interval(data, trials):
    """The interval (scipy's binomtest) equals Wilson's closed form to round-off, in [0, 1]."""
    successes = data.draw(st.integers(0, trials))
    z = 1.959963984540054  # the 97.5 % normal quantile
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials**2)) / (1 + z * z / trials)
    low, high = wilson_interval(successes, trials)
    assert low == pytest.approx(max(0.0, centre - half), abs=1e-15)
    assert high == pytest.approx(min(1.0, centre + half), abs=1e-15)
    assert 0.0 <= low <= p <= high <= 1.0


def test_judge_on_synthetic_runs():
    """A push is recovered only if the hold starts within 2.5 s; the end speed counts."""
    t = np.arange(0, 20, 0.01)
    pushes = [Push((120, 0, 0), (0, 0, 1), 2.0, 0.1), Push((25, 0, 0), (0, 0, 1), 14.0, 3.0)]
    phi = np.zeros_like(t)
    v = np.zeros_like(t)
    assert judge(t, phi, v, pushes, False)[0]
    late = phi.copy()
    late[(t > 2.0) & (t < 4.7)] = 0.1  # settles 2.6 s after the push's end
    success, recovered, _ = judge(t, late, v, pushes, False)
    assert not success and recovered == [False]
    fast = v.copy()
    fast[(t >= 16.5) & (t < 16.6)] = 0.25
    success, recovered, speed = judge(t, phi, fast, pushes, False)
    assert not success and recovered == [True] and speed == pytest.approx(0.25)
    assert not judge(t, phi, v, pushes, True)[0]


def test_trials_are_seeded_and_paired():
    """The same trial repeats exactly; its parameter draw is the same in every spread row."""
    a = run_trial("lqr", "params", 3)
    b = run_trial("lqr", "params", 3)
    c = run_trial("lqr", "combined", 3)
    assert a.factors == b.factors == c.factors and a.factors
    assert (a.success, a.recovered, a.constant_push_speed) == (
        b.success, b.recovered, b.constant_push_speed)
    with pytest.raises(ConfigError, match="nominal"):
        run_trial("lqr", "nope", 0)


def _strip(records):
    return sorted(json.dumps({k: v for k, v in r.items() if k != "wall_time"}, sort_keys=True)
                   for r in records)


def test_distributed_run_equals_local_run_and_resumes(tmp_path):
    """A LocalCluster on 127.0.0.1 gives the local results; a rerun adds nothing."""
    distributed = pytest.importorskip("dask.distributed")
    options = {"controllers": ["lqr"], "conditions": ["nominal", "sensed-combined"],
               "trials": 2}
    local = run_study(tmp_path / "local.jsonl", **options)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = run_study(tmp_path / "dask.jsonl", client=client, **options)
        again = run_study(tmp_path / "dask.jsonl", client=client, **options)
    assert len(local) == 4 and again == []
    assert _strip(local) == _strip(remote) == _strip(read_results(tmp_path / "dask.jsonl"))
    rows = summarize(read_results(tmp_path / "dask.jsonl"))
    assert {r["condition"] for r in rows} == {"nominal", "sensed-combined"}
    assert "lqr" in format_table(rows)


def test_cli_bench_robustness_writes_results(tmp_path, capsys):
    """`twip bench robustness --local` appends JSON lines and writes the markdown table."""
    from twip.cli import main

    argv = ["bench", "robustness", "--local", "--trials", "1", "--controllers", "lqr",
            "--conditions", "nominal", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert len(read_results(tmp_path / "robustness.jsonl")) == 1
    assert "| builtin | nominal |" in (tmp_path / "robustness.md").read_text()
    assert main(argv) == 0  # resumed: nothing new
    assert len(read_results(tmp_path / "robustness.jsonl")) == 1
    assert "trials per minute" in capsys.readouterr().out


def test_table_never_rounds_a_failure_away():
    """199 of 200 reads 99.5 %, not 100 %; 200 of 200 reads 100 %."""
    rows = summarize([{"plant": "builtin", "condition": "nominal", "controller": "lqr",
                       "trial": i, "success": i > 0, "fell": False, "wall_time": 1.0}
                      for i in range(200)])
    assert "99.5 % [97, 100] n=200" in format_table(rows)
    rows = summarize([{"plant": "builtin", "condition": "nominal", "controller": "lqr",
                       "trial": i, "success": True, "fell": False, "wall_time": 1.0}
                      for i in range(200)])
    assert "| 100 % [98, 100] n=200, 0 fell |" in format_table(rows)


@pytest.mark.parametrize("plant", ["mujoco", "pybullet"])
def test_true_state_rows_on_the_engines_see_it_as_twip_run_does(plant):
    """Rows without sensors: contact-aware sensing on MuJoCo and PyBullet, before the noise.

    The built-in plant (whose wheels never leave the ground) and the sensed rows (their
    own estimator) get none.
    """
    pytest.importorskip(plant)
    from twip.closed_loop import SensingChain
    from twip.contact_sensing import ContactAwareSensing
    from twip.ground_aware import GroundAwareEstimator
    from twip.robustness import GaussianNoise, build_trial

    nominal = build_trial("dmd-mpc-ground", "nominal", 0, plant)
    assert isinstance(nominal.sensing, ContactAwareSensing)
    assert nominal.sensing.airborne_speed == "body"
    spread = build_trial("dmd-mpc-ground", "params", 3, plant)  # the spread robot's own
    assert isinstance(spread.sensing, ContactAwareSensing)
    assert spread.sensing.params == spread.plant_params != RobotParams()
    noisy = build_trial("dmd-mpc-ground", "noise", 0, plant)
    assert isinstance(noisy.sensing, SensingChain)
    assert [type(stage) for stage in noisy.sensing.stages] == [ContactAwareSensing,
                                                               GaussianNoise]
    sensed = build_trial("dmd-mpc-ground", "sensed-combined", 0, plant)
    assert isinstance(sensed.sensing, GroundAwareEstimator)
    assert build_trial("dmd-mpc-ground", "nominal", 0, "builtin").sensing is None
