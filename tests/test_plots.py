"""Tests of the figures: they run headless and show what they should."""

import pytest

pytest.importorskip("matplotlib")

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt

from twip import plots
from twip.scenarios import get_scenario, run_scenario


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def pushed_run():
    return run_scenario(get_scenario("station-keeping").with_overrides(controller="lqr",
                                                                       duration=2.5))


@pytest.fixture(scope="module")
def path_run():
    return run_scenario(get_scenario("path-following").with_overrides(controller="lqr",
                                                                      duration=2.0))


def test_time_series_has_four_labelled_panels(pushed_run):
    """Fig. 2 layout: pitch, yaw, velocity, torque panels with units, shaded pushes."""
    fig = plots.plot_time_series(pushed_run.log, pushed_run.pushes, max_torque=12.0)
    axes = fig.axes
    assert len(axes) == 4
    labels = [ax.get_ylabel() for ax in axes]
    assert all("[" in label for label in labels)
    assert "pitch" in labels[0] and "yaw" in labels[1] and "velocity" in labels[2]
    assert axes[-1].get_xlabel() == "time t [s]"
    assert all(ax.get_legend() is not None for ax in axes)
    assert len(axes[0].patches) >= len(pushed_run.pushes)  # shaded windows
    assert any("120 N" in text.get_text() for text in axes[0].texts)


def test_yaw_rate_panel(pushed_run):
    """Fig. 4 layout shows the yaw rate."""
    fig = plots.plot_time_series(pushed_run.log, yaw="rate")
    assert "yaw rate" in fig.axes[1].get_ylabel()


def test_path_figure_has_equal_axes(path_run):
    """Fig. 5 layout: reference and actual path on equal axes with robot outlines."""
    fig = plots.plot_path(path_run.log, path_run.path, path_run.params)
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert len(ax.patches) >= 3 * 6  # two wheels and an arrow per snapshot


def test_save_figures_and_animation(path_run, tmp_path):
    """save_figures writes the PNGs and a GIF."""
    written = plots.save_figures(path_run.log, tmp_path, path=path_run.path,
                                 params=path_run.params, animate=True)
    assert {p.name for p in written} == {"time_series.png", "path.png", "limits.png",
                                         "solver.png", "position.png", "animation.gif"}
    assert all(p.stat().st_size > 1000 for p in written)


def test_bad_yaw_panel_raises(pushed_run):
    """An unknown yaw panel kind raises ValueError."""
    with pytest.raises(ValueError, match="angle"):
        plots.plot_time_series(pushed_run.log, yaw="heading")
