"""The README's example runs and prints what the README says; its headline figures hold.

Every figure checked here is read from README.md (or the docs page that states it), so
the test fails if the text or the code drifts: change one, re-measure, change the other.
A figure is compared as the text rounds it (``1.44`` s: to two decimals).
"""

from __future__ import annotations

import contextlib
import io
import re
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from twip.metrics import compute_metrics
from twip.scenarios import SCENARIOS, run_scenario

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
NUMBER = r"([−-]?\d+\.\d+)"


def section(text: str, heading: str) -> str:
    """Return the body of the markdown section ``heading`` (up to the next heading)."""
    match = re.search(rf"^#+ {re.escape(heading)}\n(.*?)(?=^#+ |\Z)", text, re.S | re.M)
    assert match, f"README.md has no section {heading!r}"
    return match.group(1)


def stated(text: str, pattern: str, where: str) -> list[str]:
    """Return the numbers the first match of ``pattern`` captures in ``text``."""
    match = re.search(pattern, re.sub(r"\s+", " ", text))
    assert match, f"{where} no longer states {pattern!r}: update this test with the text"
    return [group.replace("−", "-") for group in match.groups()]


def as_stated(value: float, text: str) -> str:
    """Format ``value`` with as many decimals as ``text`` shows."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return f"{value:.{decimals}f}"


@cache
def run(name: str):
    """Run the built-in scenario ``name`` on its defaults (once per test session)."""
    return run_scenario(SCENARIOS[name])


def test_fifteen_lines_print_what_the_readme_says():
    """The README's "Fifteen lines" example runs and prints the line stated below it."""
    body = section(README.read_text(encoding="utf-8"), "Fifteen lines")
    code = re.search(r"```python\n(.*?)```", body, re.S)
    assert code, "the Fifteen lines section has no python code block"
    statement = re.search(r"prints `([^`]*)`", body[code.end():])
    assert statement, "the Fifteen lines section no longer states what the example prints"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code.group(1), str(README), "exec"), {"__name__": "__readme__"})
    assert printed.getvalue().strip() == statement.group(1)


def test_station_keeping_headline_figures():
    """Recovery after each push, the lean, speed and drift under the 25 N push (README)."""
    text = README.read_text(encoding="utf-8")
    low, high = stated(text, rf"recovered \([^)]*\) {NUMBER}–{NUMBER} s after it ends",
                       "README.md")
    lean, speed, moved = stated(
        text, rf"leans {NUMBER} rad into it and stops \(largest speed over its last second "
        rf"{NUMBER} m/s, {NUMBER} m from where the push found it\)", "README.md")
    result = run("station-keeping")
    log = result.log
    assert not log.fell
    short = [p for p in result.pushes if p.duration <= 1.0]
    (long,) = [p for p in result.pushes if p.duration > 1.0]
    recoveries = compute_metrics(log, result.pushes)["recovery_times"][: len(short)]
    assert len(short) == 6 and all(r is not None for r in recoveries)
    assert [as_stated(min(recoveries), low), as_stated(max(recoveries), high)] == [low, high]
    t, end = log["t"], long.start + long.duration
    last = (t >= end - 1.0) & (t <= end)
    assert as_stated(float(np.mean(log["phi"][last])), lean) == lean
    assert as_stated(float(np.max(np.abs(log["v"][last]))), speed) == speed
    drift = float(log["x"][last][-1] - log["x"][t >= long.start][0])
    assert as_stated(abs(drift), moved) == moved
    tutorial = (ROOT / "docs" / "tutorials" / "station-keeping.md").read_text(encoding="utf-8")
    (speed_doc,) = stated(tutorial, rf"robot stops \({NUMBER} m/s over the last second\)",
                          "docs/tutorials/station-keeping.md")
    assert speed_doc == speed


def test_velocity_tracking_headline_figures():
    """The steady lean at the 1.35 m/s plateau and the RMS tracking errors (README)."""
    text = README.read_text(encoding="utf-8")
    lean, at_speed = stated(text, rf"rolling resistance: {NUMBER} rad \([^)]*\) at {NUMBER} m/s",
                            "README.md")
    rms_v, rms_yaw = stated(text, rf"RMS velocity error outside the transients {NUMBER} m/s, "
                            rf"RMS yaw-rate error {NUMBER} rad/s", "README.md")
    result = run("velocity-tracking")
    log = result.log
    assert not log.fell
    plateau = (log["t"] >= 7.0) & (log["t"] <= 8.0)  # the 1.35 m/s step, settled
    assert as_stated(float(np.mean(log["phi"][plateau])), lean) == lean
    assert as_stated(float(np.mean(log["v"][plateau])), at_speed) == at_speed
    metrics = compute_metrics(log, result.pushes)
    assert as_stated(metrics["rms_velocity_error_steady"], rms_v) == rms_v
    assert as_stated(metrics["rms_yaw_rate_error"], rms_yaw) == rms_yaw


@pytest.mark.parametrize(("name", "pattern"), [
    ("path-following-feedback", rf"pure pursuit on the measured position: path RMS error "
                                rf"{NUMBER} m, largest {NUMBER} m"),
    ("path-following", rf"drifts off the path by up to {NUMBER} m \(RMS {NUMBER} m\)"),
], ids=["feedback", "open-loop"])
def test_path_following_headline_figures(name, pattern):
    """The path errors of path following, with and without position feedback (README)."""
    rms_error, largest = stated(README.read_text(encoding="utf-8"), pattern, "README.md")
    # the README states the largest error first for the open-loop run
    if name == "path-following":
        rms_error, largest = largest, rms_error
    result = run(name)
    metrics = compute_metrics(result.log, result.pushes)
    assert not result.log.fell
    assert as_stated(metrics["rms_path_error"], rms_error) == rms_error
    assert as_stated(metrics["max_path_error"], largest) == largest


#: What in a README command needs which extra of pyproject.toml (beyond the Quick start's
#: `test`): the text must name that extra in the same paragraph, or on the same line of a
#: code block (or the block installs `dev`, which holds every extra).
NEEDS_EXTRA: dict[str, str] = {
    "--plant mujoco": "mujoco",
    "import-robot": "mujoco",
    "compare-plants": "mujoco",
    "compare_plants_openloop": "mujoco",
    "--video": "video",
    "bench robustness": "study",
    "twip tune": "study",
    "--plant pybullet": "pybullet",
    "import twip.envs": "gym",
    "mkdocs serve": "docs",
    "python -m build": "release",
}


def names_extra(text: str, extra: str) -> bool:
    """Return whether ``text`` names ``extra``: ``.[a,extra]`` or "extra `extra`"."""
    return bool(re.search(rf"\[[a-z,-]*\b{extra}\b[a-z,-]*\]|extra `?{extra}\b", text))


def commands_missing_their_extra(text: str) -> list[str]:
    """Return each README passage that shows a command needing an extra it does not name."""
    missing = []
    blocks = re.split(r"^```[a-z]*\n(.*?)^```\n", text, flags=re.S | re.M)
    for i, chunk in enumerate(blocks):
        in_code = i % 2 == 1
        units = chunk.splitlines() if in_code else re.split(r"\n\s*\n", chunk)
        for unit in units:
            for needle, extra in NEEDS_EXTRA.items():
                if needle not in unit or names_extra(unit, extra):
                    continue
                if in_code and names_extra(chunk, "dev"):
                    continue
                missing.append(f"{needle!r} needs the extra {extra!r}: {unit.strip()[:120]}")
    return missing


def test_readme_commands_name_the_extra_they_need():
    """A README command that does not run after the Quick start names the extra it needs."""
    assert commands_missing_their_extra(README.read_text(encoding="utf-8")) == []


def test_the_extras_check_finds_an_unnamed_extra():
    """The check above flags a MuJoCo command whose paragraph names no extra."""
    assert commands_missing_their_extra("Run `twip run x --plant mujoco` now.\n")
    assert not commands_missing_their_extra('Run `twip run x --plant mujoco` (extra `mujoco`).\n')
    assert not commands_missing_their_extra('```bash\ntwip compare-plants x  # .[mujoco]\n```\n')
