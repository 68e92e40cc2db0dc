"""``twip tune``: the search, its journal, the written robot.toml, Dask, bad inputs."""

import json
import math
import re

import pytest

from twip import tune_search
from twip.cli import main
from twip.config_io import read_toml
from twip.exceptions import ConfigError, TwipError
from twip.params import RobotParams
from twip.scenarios import get_scenario
from twip.tune_journal import Journal
from twip.tune_search import (
    WEIGHTS,
    SearchSettings,
    build_jobs,
    candidate_multipliers,
    choose,
    parse_weights,
    run_search,
)
from twip.tuning import default_tuning, read_tuning_overrides
from twip.tuning_toml import updated_text, write_tuning_values

#: Short evaluations: two impulsive pushes of station keeping, a 3-step bisection.
SHORT = SearchSettings(station_duration=3.9, envelope_steps=2, envelope_watch=2.5)
WEIGHTS_2 = parse_weights("torque_weight,observer_time_constant")


def fake_evaluate(calls):
    """A cheap stand-in for `evaluate`: the objective peaks at torque_weight 2, counted."""

    def evaluate(job):
        calls.append(job.index)
        m = job.multipliers
        objective = 200.0 - 40.0 * abs(math.log(m["torque_weight"] / 2.0))
        return {"index": job.index, "multipliers": dict(m), "values": dict(job.overrides),
                "seeds": list(job.settings.station_seeds), "station": {"passes": True},
                "envelope": {"forward": objective, "backward": objective + 1.0,
                             "resolution": 1.0, "probes": []},
                "objective": objective, "passes": m["observer_time_constant"] < 3.0,
                "wall_time": 0.0}

    return evaluate


@pytest.fixture
def robot_file(tmp_path):
    path = tmp_path / "robot.toml"
    RobotParams().to_toml(path)
    return path


def test_the_choice_is_no_worse_than_the_default_on_the_objective(tmp_path):
    """A real short search: the chosen one keeps station, its envelope >= the default's."""
    scenario = get_scenario("station-keeping")
    result = run_search(scenario, WEIGHTS_2, tmp_path / "journal.jsonl", budget=3, seed=1,
                        settings=SHORT)
    assert [r["index"] for r in result.records] == [0, 1, 2]
    default = result.default
    assert default["multipliers"] == {"torque_weight": 1.0, "observer_time_constant": 1.0}
    assert default["passes"]  # the paper's robot keeps station with the derived tuning
    assert result.chosen["passes"]
    assert result.chosen["objective"] >= default["objective"] > 0.0
    env = default["envelope"]
    assert default["objective"] == min(env["forward"], env["backward"])
    assert len(env["probes"]) == 2 * SHORT.envelope_steps
    assert result.values == result.chosen["values"]
    assert result.values["torque_weight"] == pytest.approx(
        0.1 * result.chosen["multipliers"]["torque_weight"])


def test_an_interrupted_search_resumes_without_repeating(tmp_path, monkeypatch):
    """Interrupted after one evaluation, the same search continues with the others only."""
    calls = []
    monkeypatch.setattr(tune_search, "evaluate", fake_evaluate(calls))
    scenario = get_scenario("station-keeping")
    journal = tmp_path / "journal.jsonl"

    def interrupt(record):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_search(scenario, WEIGHTS_2, journal, budget=5, progress=interrupt)
    assert calls == [0]
    with journal.open("a") as handle:  # a record cut off by the interruption
        handle.write('{"index": 1, "multipl')
    result = run_search(scenario, WEIGHTS_2, journal, budget=5)
    assert calls == [0, 1, 2, 3, 4] and result.new == 4
    again = run_search(scenario, WEIGHTS_2, journal, budget=5)
    assert again.new == 0 and calls == [0, 1, 2, 3, 4]
    more = run_search(scenario, WEIGHTS_2, journal, budget=7)  # a larger budget continues
    assert more.new == 2 and calls[-2:] == [5, 6]
    assert [r["multipliers"] for r in more.records[:5]] == [r["multipliers"]
                                                             for r in result.records]


def test_a_changed_search_is_refused_or_restarted_loudly(tmp_path, monkeypatch):
    """A changed search is refused naming what differs; restart keeps the old journal."""
    calls = []
    monkeypatch.setattr(tune_search, "evaluate", fake_evaluate(calls))
    scenario = get_scenario("station-keeping")
    journal = tmp_path / "journal.jsonl"
    run_search(scenario, WEIGHTS_2, journal, budget=2)
    with pytest.raises(ConfigError, match=r"another search \(it differs in: seed\).*--restart"):
        run_search(scenario, WEIGHTS_2, journal, budget=2, seed=5)
    with pytest.raises(ConfigError, match="differs in: weights"):
        run_search(scenario, parse_weights("torque_weight=0.5:2,observer_time_constant"),
                   journal, budget=2)
    heavier = scenario.replace(robot={"body_mass": 16.0})
    with pytest.raises(ConfigError, match="differs in: robot"):
        run_search(heavier, WEIGHTS_2, journal, budget=2)
    notices = []
    result = run_search(scenario, WEIGHTS_2, journal, budget=2, seed=5, restart=True,
                        notice=notices.append)
    assert result.new == 2 and len(calls) == 4
    assert len(notices) == 1 and "new journal" in notices[0]
    kept = [p for p in tmp_path.iterdir() if p.name != "journal.jsonl"]
    assert len(kept) == 1 and len(Journal(kept[0], {}).records()) == 2


def test_values_already_tuned_in_the_file_do_not_change_the_search(tmp_path, monkeypatch):
    """The file's values of the searched fields are not part of the search's identity."""
    monkeypatch.setattr(tune_search, "evaluate", fake_evaluate([]))
    scenario = get_scenario("station-keeping")
    journal = tmp_path / "journal.jsonl"
    first = run_search(scenario, WEIGHTS_2, journal, budget=3)
    tuned = scenario.replace(tuning={**first.values, "recovery_hold": 0.5})
    with pytest.raises(ConfigError, match="fixed_tuning"):  # another fixed value: refused
        run_search(tuned, WEIGHTS_2, journal, budget=3)
    again = run_search(scenario.replace(tuning=first.values), WEIGHTS_2, journal, budget=3)
    assert again.new == 0 and again.values == first.values


def test_ties_go_to_the_default_and_failures_are_never_chosen():
    """Among equal envelopes the one nearest the default wins; failing ones never do."""
    def record(index, multipliers, objective, passes=True):
        return {"index": index, "multipliers": multipliers, "objective": objective,
                "passes": passes}

    default = record(0, {"a": 1.0}, 100.0)
    near, far = record(1, {"a": 1.1}, 120.0), record(2, {"a": 3.0}, 120.0)
    assert choose([default, far, near]) is near
    assert choose([default, record(3, {"a": 2.0}, 100.0)]) is default
    assert choose([default, record(4, {"a": 2.0}, 500.0, passes=False)]) is default
    assert choose([record(5, {"a": 2.0}, 500.0, passes=False)]) is None


def test_the_sobol_points_are_a_prefix_and_stay_in_their_bounds():
    """The first n points are the same for any larger count; each within its bounds."""
    weights = parse_weights(None)
    few, many = candidate_multipliers(weights, 5, 3), candidate_multipliers(weights, 40, 3)
    assert many[:5] == few
    assert few[0] == {w.name: 1.0 for w in weights}
    for point in many:
        for w in weights:
            assert w.low <= point[w.name] <= w.high
    assert candidate_multipliers(weights, 5, 4)[1:] != few[1:]


def test_the_jobs_multiply_the_derived_values():
    """Each job's values are its multipliers times the robot's derived tuning."""
    params = RobotParams(body_mass=5.0, axle_to_com=0.2, wheel_radius=0.05, max_torque=2.0)
    scenario = get_scenario("station-keeping").replace(robot=params.to_dict())
    weights = parse_weights(None)
    job = build_jobs(scenario, weights, 2, 0, SHORT)[1]
    base = default_tuning(params)
    m = job.multipliers
    assert job.overrides["torque_weight"] == pytest.approx(base.torque_weight
                                                           * m["torque_weight"])
    assert job.overrides["state_weights"][3] == pytest.approx(base.state_weights[3]
                                                              * m["pitch_weight"])
    assert job.overrides["state_weights"][:3] == pytest.approx(base.state_weights[:3])
    built = job.scenario.build_tuning()
    assert built.pitch_gain_d == pytest.approx(base.pitch_gain_d * m["pitch_gain_d"])
    assert built.observer_time_constant == pytest.approx(
        base.observer_time_constant * m["observer_time_constant"])


ROBOT_WITH_COMMENTS = """# my robot, measured by hand
[robot]
body_mass = 15.0  # kg, weighed

[tuning]
# hand-made
state_weights = [
    10.0, 0.0, 100.0,
    5000.0, 10.0, 0.0, 10.0, 3.0,
]
recovery_hold = 0.5  # keep

[robot_model]
body = "base"
"""


def test_the_tuning_table_is_updated_in_place_keeping_the_rest(tmp_path):
    """Values replace the table's (arrays over lines too); every other line is kept."""
    path = tmp_path / "robot.toml"
    path.write_text(ROBOT_WITH_COMMENTS)
    weights = [10.0, 0.0, 100.0, 2.0e4, 10.0, 0.0, 10.0, 3.0]
    write_tuning_values(path, {"state_weights": weights, "torque_weight": 0.05},
                        comments={"torque_weight": "twip tune"})
    text = path.read_text()
    assert read_tuning_overrides(path) == {"state_weights": weights, "torque_weight": 0.05,
                                           "recovery_hold": 0.5}
    for line in ("# my robot, measured by hand", "body_mass = 15.0  # kg, weighed", "# hand-made",
                 "recovery_hold = 0.5  # keep", "[robot_model]", 'body = "base"',
                 "torque_weight = 0.05  # twip tune"):
        assert line in text.splitlines()
    assert "5000.0" not in text
    assert read_toml(path)["robot_model"] == {"body": "base"}


def test_a_file_without_the_table_gets_one_and_inline_tables_are_refused(tmp_path):
    """No [tuning]: one is appended; a tuning written another way is not guessed at."""
    assert updated_text("[robot]\nbody_mass = 1.0\n", {"torque_weight": 0.2}) == (
        "[robot]\nbody_mass = 1.0\n\n[tuning]\ntorque_weight = 0.2\n")
    with pytest.raises(ConfigError, match=r"not a \[tuning\] table"):
        updated_text("tuning = {torque_weight = 0.1}\n[robot]\nbody_mass = 1.0\n",
                     {"torque_weight": 0.2})
    path = tmp_path / "robot.toml"
    path.write_text("[robot]\nbody_mass = 1.0\n")
    with pytest.raises(ConfigError, match="unknown key"):
        write_tuning_values(path, {"torque_wieght": 0.2})
    assert path.read_text() == "[robot]\nbody_mass = 1.0\n"


def test_cli_tunes_on_dask_writes_the_file_and_twip_run_uses_it(tmp_path, robot_file, capsys):
    """On a LocalCluster on 127.0.0.1: values written, rerun adds nothing, `twip run` uses them."""
    distributed = pytest.importorskip("dask.distributed")
    argv = ["tune", str(robot_file), "--budget", "2", "--seed", "2", "--duration", "3.9",
            "--envelope-steps", "2", "--weights", "torque_weight,pitch_gain_d", "--quiet"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=False,
                                  protocol="tcp") as cluster:
        code = main([*argv, "--scheduler", cluster.scheduler_address])
        out = capsys.readouterr().out
        assert code == 0, out
        folder = tmp_path / "robot-tune"
        summary = json.loads((folder / "tune.json").read_text())
        assert summary["new_evaluations"] == 2
        assert read_tuning_overrides(robot_file) == summary["values"]
        assert (folder / "before-tune.toml").read_text().count("[tuning]") == 0
        for name in ("envelope_vs_weights.png", "station_map.png"):
            assert (folder / name).read_bytes()[:4] == b"\x89PNG"
        assert main([*argv, "--scheduler", cluster.scheduler_address]) == 0
        assert "(2 already in the journal" in capsys.readouterr().out
        assert json.loads((folder / "tune.json").read_text())["new_evaluations"] == 0
    values = summary["values"]
    run_dir = tmp_path / "run"
    assert main(["run", "station-keeping", "--robot", str(robot_file), "--duration", "0.3",
                 "--no-plots", "--quiet", "--out", str(run_dir)]) == 0
    config = read_toml(run_dir / "config.toml")
    settings = config["scenario"]["controller_settings"]["dmd-mpc"]
    assert settings["torque_weight"] == values["torque_weight"]
    assert settings["pitch_gain_d"] == values["pitch_gain_d"]


def test_cli_out_writes_a_new_file_and_leaves_the_robot_alone(tmp_path, robot_file, capsys,
                                                             monkeypatch):
    """--out NEW.toml: the tuned robot there, the given file byte for byte unchanged."""
    monkeypatch.setattr(tune_search, "evaluate", fake_evaluate([]))
    before = robot_file.read_bytes()
    new = tmp_path / "tuned.toml"
    assert main(["tune", str(robot_file), "--budget", "3", "--workers", "0", "--no-plots",
                 "--weights", "torque_weight,observer_time_constant", "--out", str(new),
                 "--quiet"]) == 0
    assert robot_file.read_bytes() == before
    assert RobotParams.from_toml(new) == RobotParams.from_toml(robot_file)
    summary = json.loads((tmp_path / "tuned-tune" / "tune.json").read_text())
    assert read_tuning_overrides(new) == summary["values"]
    assert (tmp_path / "tuned-tune" / "journal.jsonl").exists()
    assert "wrote [tuning]" in capsys.readouterr().out


def test_cli_writes_nothing_when_no_evaluation_keeps_station(tmp_path, robot_file, capsys,
                                                             monkeypatch):
    """No evaluation passes: exit 1, the robot file untouched, the results still written."""
    def failing(job):
        return {**fake_evaluate([])(job), "passes": False}

    monkeypatch.setattr(tune_search, "evaluate", failing)
    before = robot_file.read_bytes()
    code = main(["tune", str(robot_file), "--budget", "2", "--workers", "0", "--no-plots",
                 "--quiet", "--weights", "torque_weight,observer_time_constant"])
    assert code == 1
    assert robot_file.read_bytes() == before
    assert "no evaluation passed station keeping" in capsys.readouterr().err
    assert (tmp_path / "robot-tune" / "tune.md").exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["missing.toml"], "does not exist"),
    (["{flat}"], r"has no \[robot\] table"),
    (["{robot}", "--weights", "pitch_wieght"], "unknown weight 'pitch_wieght'; valid weights"),
    (["{robot}", "--weights", "torque_weight=2:4"], "expected 0 < LOW <= 1 <= HIGH"),
    (["{robot}", "--weights", "torque_weight=a:b"], "expected NAME=LOW:HIGH"),
    (["{robot}", "--model", "{robot}", "--plant", "builtin"], "simulated by MuJoCo"),
    (["{robot}", "--model", "nope.xml"], "does not exist"),
    (["{robot}", "--plant", "gazebo"], "unknown plant"),
    (["{robot}", "--budget", "0"], "expected an integer >= 1"),
    (["{robot}", "--station-seeds", "x"], "--station-seeds"),
    (["{robot}", "--workers", "-1"], "expected an integer >= 0"),
])
def test_cli_bad_input_is_one_clear_error(tmp_path, robot_file, capsys, argv, message,
                                          monkeypatch):
    """Bad input exits with status 2 and one error line naming what is wrong."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tune_search, "evaluate", fake_evaluate([]))
    flat = tmp_path / "flat.toml"
    flat.write_text("[tuning]\ntorque_weight = 0.1\n")
    argv = [a.format(robot=robot_file, flat=flat) for a in argv]
    assert main(["tune", "--workers", "0", "--no-plots", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert re.search(message, err.strip().splitlines()[-1])


def test_bad_weights_are_twip_errors():
    """The API refuses unknown and repeated weights with a TwipError."""
    with pytest.raises(TwipError, match="valid weights are: " + ", ".join(WEIGHTS)):
        parse_weights("nope")
    with pytest.raises(TwipError, match="given twice"):
        parse_weights("torque_weight,torque_weight")
    with pytest.raises(TwipError, match=r"expected an integer in 1\.\.20"):
        SearchSettings(envelope_steps=0)


def test_the_model_file_counts_by_its_content_not_its_path(tmp_path):
    """The same model file by another path is the same search; another content is not."""
    from twip.tune_search import search_space

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for folder, text in (("a", "<mujoco/>"), ("b", "<mujoco/>")):
        (tmp_path / folder / "m.xml").write_text(text)
    scenario = get_scenario("station-keeping").replace(plant="mujoco")

    def space(path):
        return search_space(scenario.replace(plant_settings={"mujoco": {"model": str(path),
                                                                        "body": "base"}}),
                            WEIGHTS_2, 0, SHORT)

    assert space(tmp_path / "a" / "m.xml") == space(tmp_path / "b" / "m.xml")
    (tmp_path / "b" / "m.xml").write_text("<mujoco model='other'/>")
    assert space(tmp_path / "a" / "m.xml") != space(tmp_path / "b" / "m.xml")
