r"""The search of ``twip tune``: the few free weights of a robot, on its own station keeping.

[`twip.tuning`][twip.tuning] defines the rule that gives every robot its settings; this
module *searches* a few of them around that rule, per robot. The free weights are
dimensionless multipliers on the derived values ([`WEIGHTS`][twip.tune_search.WEIGHTS]):

- ``pitch_weight``: Q_φ, the pitch entry of the state weights of (18) (how much a lean
  costs against a speed error and a torque);
- ``torque_weight``: R of (18) (how much of the motor a plan may spend);
- ``observer_time_constant``: τ_d of the disturbance observer (how fast a push is taken
  for a constant force: the zoo's lever, see docs/robots.md);
- ``pitch_gain_p``, ``pitch_gain_d``: k_p and k_d of (19) (how hard the robot leans back
  towards its station and against its speed).

The rest of the tuning is not free: Δt and N follow the robot's time scale, the
observer's bounds its force and torque scales, and the push and recovery scales define
the task itself. Each multiplier ranges log-uniformly over bounds around 1.

**Objective.** An evaluation ([`evaluate`][twip.tune_search.evaluate]) runs the robot's
station-keeping scenario (its default, scaled pushes, on the chosen plant, one run per
station seed) and judges it as the zoo does ([`twip.zoo_bench`][twip.zoo_bench]: no
fall, each impulsive push recovered within 2 s of its end, |v| < 0.2 m/s over the
constant push's last second); then it finds the push envelope by bisection, forward and
backward: the largest single impulsive push (paper-equivalent newtons, scaled to the robot
like the scenario's pushes) after which the robot neither falls nor fails to recover (the
robot's recovery thresholds) before the run ends. The objective is the smaller of the two
directions, among the evaluations whose station keeping passes; ties go to the one
nearest the derived default (the smallest Σ ln² of the multipliers).

**Search.** Evaluation 0 is the derived default (every multiplier 1), so the choice is
never worse than the default on the objective; evaluations 1, 2, ... are the points of a
scrambled Sobol sequence of the search's seed over the log-box of the bounds (the first
n points are the same for every budget, so a larger budget continues a search). Each
evaluation is independent: one Dask task ([`run_search`][twip.tune_search.run_search]),
its result one line of the journal ([`twip.tune_journal`][twip.tune_journal]).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from twip.exceptions import ConfigError, TwipError
from twip.model import State
from twip.scenarios import PushSpec, Scenario
from twip.tune_journal import Journal, file_digest
from twip.tuning import IMPULSIVE_DURATION, Tuning, default_tuning


@dataclass(frozen=True)
class Weight:
    """A free weight of the search: a multiplier on one derived tuning value.

    Attributes:
        name: Its name on the command line and in the journal.
        field: The [`Tuning`][twip.tuning.Tuning] field it multiplies.
        index: The entry of a tuple field (``state_weights``), or None.
        low: Smallest multiplier (> 0). high: Largest multiplier (> low).
        meaning: What it changes, in one line.
    """

    name: str
    field: str
    index: int | None
    low: float
    high: float
    meaning: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)
                and 0.0 < self.low <= 1.0 <= self.high and self.low < self.high):
            raise ConfigError(f"weight {self.name}: bounds {self.low:g}:{self.high:g}; expected "
                              "0 < LOW <= 1 <= HIGH with LOW < HIGH (multipliers on the "
                              "derived value, which is 1)")

    def value(self, base: Tuning, multiplier: float) -> float:
        """Return the tuning value ``multiplier`` × the derived one (SI, the field's unit)."""
        derived = getattr(base, self.field)
        return float(multiplier * (derived[self.index] if self.index is not None else derived))


#: The free weights and their default bounds (multipliers on the derived values).
WEIGHTS: dict[str, Weight] = {w.name: w for w in (
    Weight("pitch_weight", "state_weights", State.PHI, 0.25, 4.0,
           "Q_phi of (18): the cost of a lean"),
    Weight("torque_weight", "torque_weight", None, 0.25, 4.0,
           "R of (18): the cost of torque"),
    Weight("observer_time_constant", "observer_time_constant", None, 0.5, 4.0,
           "tau_d: how fast the observer takes a push for a constant force"),
    Weight("pitch_gain_p", "pitch_gain_p", None, 0.5, 2.0,
           "k_p of (19): lean per metre off the station"),
    Weight("pitch_gain_d", "pitch_gain_d", None, 0.5, 2.0,
           "k_d of (19): lean per m/s of speed"),
)}
#: The weights searched by default.
DEFAULT_WEIGHTS: tuple[str, ...] = tuple(WEIGHTS)


def parse_weights(text: str | None) -> tuple[Weight, ...]:
    """Return the weights of ``--weights NAME[=LOW:HIGH],...`` (None: the defaults).

    Raises:
        ConfigError: On an unknown name (the message lists the valid ones), a repeated
            one, or bad bounds.
    """
    if text is None:
        return tuple(WEIGHTS[name] for name in DEFAULT_WEIGHTS)
    out: list[Weight] = []
    for item in (part.strip() for part in text.split(",")):
        name, _, bounds = item.partition("=")
        name = name.strip()
        if name not in WEIGHTS:
            raise ConfigError(f"--weights: unknown weight {name!r}; valid weights are: "
                              f"{', '.join(WEIGHTS)}")
        if any(w.name == name for w in out):
            raise ConfigError(f"--weights: {name!r} given twice")
        weight = WEIGHTS[name]
        if bounds:
            low, sep, high = bounds.partition(":")
            numbers: tuple[float, float] | None
            try:
                numbers = (float(low), float(high))
            except ValueError:
                numbers = None
            if not sep or numbers is None:
                raise ConfigError(f"--weights: {item!r}; expected NAME=LOW:HIGH with "
                                  "numbers, e.g. torque_weight=0.5:2")
            weight = Weight(name, weight.field, weight.index, numbers[0], numbers[1],
                            weight.meaning)
        out.append(weight)
    if not out:
        raise ConfigError("--weights: no weight given")
    return tuple(out)


@dataclass(frozen=True)
class SearchSettings:
    """How each evaluation runs (part of the journal's search space).

    Attributes:
        station_seeds: Seeds of the station-keeping runs (their pushes' directions and
            offsets); station keeping passes when every run passes.
        station_duration: Simulated time of each station-keeping run in [s] (None: the
            scenario's 20 s).
        envelope_start: When the envelope's push starts, in [s] (the robot released
            upright at rest).
        envelope_watch: Simulated time after the push's start in [s].
        envelope_high: Upper end of the bisection in paper-equivalent [N] (the push on
            the paper's 20 kg robot; scaled to the robot like the scenario's pushes).
        envelope_steps: Bisection steps per direction (resolution envelope_high / 2^steps).
        push_duration: The envelope push's duration on the paper's robot in [s]
            (scaled to the robot like the scenario's impulsive pushes).
    """

    station_seeds: tuple[int, ...] = (0,)
    station_duration: float | None = None
    envelope_start: float = 1.0
    envelope_watch: float = 4.0
    envelope_high: float = 480.0
    envelope_steps: int = 7
    push_duration: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "station_seeds", tuple(int(s) for s in self.station_seeds))
        if not self.station_seeds or any(s < 0 for s in self.station_seeds):
            raise ConfigError(f"station_seeds {self.station_seeds}: expected seeds >= 0")
        if isinstance(self.envelope_steps, bool) or not isinstance(self.envelope_steps, int) \
                or not 1 <= self.envelope_steps <= 20:
            raise ConfigError(f"envelope_steps {self.envelope_steps!r}: expected an integer "
                              "in 1..20")
        if self.station_duration is not None and not self.station_duration > 0:
            raise ConfigError(f"station_duration {self.station_duration!r}: expected a "
                              "duration > 0 s")
        if not (self.envelope_high > 0 and self.envelope_watch > 0
                and 0 < self.push_duration <= IMPULSIVE_DURATION):
            raise ConfigError("envelope_high and envelope_watch must be > 0 and "
                              f"push_duration within (0, {IMPULSIVE_DURATION}] s")

    @property
    def resolution(self) -> float:
        """The envelope's resolution in paper-equivalent [N]."""
        return self.envelope_high / 2 ** self.envelope_steps


def candidate_multipliers(weights: Sequence[Weight], count: int, seed: int
                          ) -> list[dict[str, float]]:
    """Return the first ``count`` evaluations' multipliers: the default, then Sobol points.

    The points are those of a scrambled Sobol sequence seeded with ``seed`` over the box
    [ln low, ln high] of each weight; the first n are the same for every ``count`` >= n.
    """
    out = [{w.name: 1.0 for w in weights}]
    if count <= 1:
        return out[:max(count, 0)]
    from scipy.stats import qmc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # balance of a non-power-of-2 count
        unit = qmc.Sobol(len(weights), scramble=True, seed=seed).random(count - 1)
    for row in unit:
        out.append({w.name: float(math.exp(math.log(w.low) + u * math.log(w.high / w.low)))
                    for w, u in zip(weights, row, strict=True)})
    return out


def candidate_overrides(base: Tuning, weights: Sequence[Weight],
                        multipliers: Mapping[str, float]) -> dict[str, Any]:
    """Return the ``[tuning]`` values of ``multipliers`` on ``base`` (floats, lists)."""
    out: dict[str, Any] = {}
    for w in weights:
        value = w.value(base, multipliers[w.name])
        if w.index is None:
            out[w.field] = value
        else:
            entries = list(out.get(w.field, getattr(base, w.field)))
            entries[w.index] = value
            out[w.field] = [float(e) for e in entries]
    return out


def searched_fields(weights: Iterable[Weight]) -> set[str]:
    """Return the [`Tuning`][twip.tuning.Tuning] fields the weights write."""
    return {w.field for w in weights}


# --- one evaluation ------------------------------------------------------------------------
def _run(scenario: Scenario) -> Any:
    from twip.scenarios import run_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return run_scenario(scenario)


def station_keeping(scenario: Scenario, settings: SearchSettings) -> dict[str, Any]:
    """Run the station-keeping scenario once per station seed and judge each run.

    Returns:
        ``passes`` (every run stands) and ``runs``: per seed its ``seed``, ``fell``,
        ``worst_recovery`` [s] (None: a push not recovered), ``hold_speed`` [m/s],
        ``stands``.
    """
    from twip.zoo_bench import ZooResult, judge_station_keeping

    runs: list[dict[str, Any]] = []
    for seed in settings.station_seeds:
        run_scenario_ = scenario.replace(seed=seed)
        if settings.station_duration is not None:
            run_scenario_ = run_scenario_.replace(duration=settings.station_duration)
        verdict = ZooResult(scenario.name)
        try:
            run = _run(run_scenario_)
        except TwipError as exc:
            runs.append({"seed": seed, "fell": True, "worst_recovery": None,
                         "hold_speed": None, "stands": False, "error": str(exc)})
            continue
        judge_station_keeping(run, verdict)
        stands = verdict.stands and run.log.error is None
        runs.append({"seed": seed, "fell": verdict.fell, "worst_recovery": verdict.worst_recovery,
                     "hold_speed": verdict.hold_speed, "stands": bool(stands)})
    return {"passes": all(r["stands"] for r in runs), "runs": runs}


def survives_push(scenario: Scenario, force: float, direction: str,
                  settings: SearchSettings) -> bool:
    """Whether the robot survives one impulsive push of ``force`` paper-equivalent [N].

    The push acts at the top of the body for ``settings.push_duration`` (both scaled to
    the robot as the scenario's pushes are); survived: no fall, and recovered (the
    robot's recovery thresholds, [`Tuning.recovery_thresholds`][twip.tuning.Tuning]) before
    the run's end.
    """
    from twip.metrics import recovery_times

    trial = scenario.replace(
        pushes=(PushSpec(times=(settings.envelope_start,), force=force,
                         duration=settings.push_duration, direction=direction),),
        duration=settings.envelope_start + settings.envelope_watch, initial_pitch=0.0)
    try:
        run = _run(trial)
    except TwipError:
        return False
    if run.log.fell or run.log.error is not None:
        return False
    thresholds = trial.build_tuning(getattr(run.plant, "params", run.params)).recovery_thresholds()
    return recovery_times(run.log, run.pushes, **thresholds)[0] is not None


def push_envelope(scenario: Scenario, settings: SearchSettings) -> dict[str, Any]:
    """Return the largest survived push forward and backward, by bisection.

    Returns:
        ``forward`` and ``backward``: the largest survived push in paper-equivalent [N]
        (0.0: not even the smallest probe), ``probes``: (direction, force, survived)
        of every run, ``resolution`` in [N].
    """
    out: dict[str, Any] = {"probes": [], "resolution": settings.resolution}
    for direction in ("forward", "backward"):
        low, high = 0.0, settings.envelope_high
        for _ in range(settings.envelope_steps):
            middle = 0.5 * (low + high)
            survived = survives_push(scenario, middle, direction, settings)
            out["probes"].append([direction, middle, survived])
            low, high = (middle, high) if survived else (low, middle)
        out[direction] = low
    return out


@dataclass(frozen=True)
class Job:
    """One evaluation, as sent to a Dask worker.

    Attributes:
        index: Its number in the search (0: the default).
        multipliers: The weights' multipliers by name.
        overrides: The ``[tuning]`` values they give (with the fixed ones).
        scenario: The station-keeping scenario, the overrides applied.
        settings: How it runs.
    """

    index: int
    multipliers: dict[str, float]
    overrides: dict[str, Any]
    scenario: Scenario
    settings: SearchSettings = field(default_factory=SearchSettings)


def evaluate(job: Job) -> dict[str, Any]:
    """Run one evaluation (the unit of work of the search) and return its journal record.

    The record holds ``index``, ``multipliers``, ``values`` (the searched tuning values),
    ``seeds``, ``station`` ([`station_keeping`][twip.tune_search.station_keeping]),
    ``envelope`` ([`push_envelope`][twip.tune_search.push_envelope]), ``objective`` (the
    smaller direction in paper-equivalent [N]), ``passes`` and ``wall_time`` [s].
    """
    started = time.perf_counter()
    station = station_keeping(job.scenario, job.settings)
    envelope = push_envelope(job.scenario, job.settings)
    return {"index": job.index, "multipliers": dict(job.multipliers),
            "values": dict(job.overrides), "seeds": list(job.settings.station_seeds),
            "station": station, "envelope": envelope,
            "objective": min(envelope["forward"], envelope["backward"]),
            "passes": bool(station["passes"]), "wall_time": time.perf_counter() - started}


def distance(record: Mapping[str, Any]) -> float:
    """Return Σ ln² of a record's multipliers: 0 for the default."""
    return float(sum(math.log(m) ** 2 for m in record["multipliers"].values()))


def choose(records: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """Return the best record: passing station keeping, largest objective, nearest default.

    None if no record passes station keeping.
    """
    passing = [r for r in records if r["passes"]]
    if not passing:
        return None
    return max(passing, key=lambda r: (r["objective"], -distance(r), -r["index"]))


# --- the search --------------------------------------------------------------------------
@dataclass
class SearchResult:
    """What a search found.

    Attributes:
        records: The journal's evaluations of this budget, by index.
        new: How many were run now (the others came from the journal).
        chosen: The best record ([`choose`][twip.tune_search.choose]), or None.
        default: The default's record (index 0).
        values: The tuning values to write (the chosen record's), or empty.
    """

    records: list[dict[str, Any]]
    new: int
    chosen: Mapping[str, Any] | None
    default: Mapping[str, Any] | None
    values: dict[str, Any] = field(default_factory=dict)


def search_space(scenario: Scenario, weights: Sequence[Weight], seed: int,
                 settings: SearchSettings) -> dict[str, Any]:
    """Return what identifies a search (the journal's header): a changed one is refused."""
    plant_settings = {k: dict(v) for k, v in scenario.plant_settings.items()}
    model = plant_settings.get(scenario.plant, {}).get("model")
    return {"scenario": scenario.name, "robot": scenario.build_params().to_dict(),
            "fixed_tuning": dict(scenario.tuning), "plant": scenario.plant,
            # the model file by its content (the same file by another path is the same)
            "plant_settings": {k: v for k, v in plant_settings.get(scenario.plant, {}).items()
                               if k != "model"},
            "model_sha256": file_digest(model) if model else None,
            "weights": [[w.name, w.low, w.high] for w in weights], "seed": int(seed),
            "settings": {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in asdict(settings).items()}}


def build_jobs(scenario: Scenario, weights: Sequence[Weight], budget: int, seed: int,
               settings: SearchSettings) -> list[Job]:
    """Return the ``budget`` evaluations of a search (index 0: the derived default).

    Args:
        scenario: The station-keeping scenario of the robot (its ``tuning`` holds the
            fixed overrides; values of the searched fields are dropped from it).
        weights: The free weights.
        budget: Number of evaluations (>= 1).
        seed: Seed of the Sobol sequence.
        settings: How each evaluation runs.
    """
    fields = searched_fields(weights)
    fixed = {k: v for k, v in scenario.tuning.items() if k not in fields}
    base = default_tuning(scenario.build_params(), fixed)
    jobs = []
    for index, multipliers in enumerate(candidate_multipliers(weights, budget, seed)):
        overrides = candidate_overrides(base, weights, multipliers)
        jobs.append(Job(index, multipliers, overrides,
                        scenario.replace(tuning={**fixed, **overrides}), settings))
    return jobs


def run_search(scenario: Scenario, weights: Sequence[Weight], journal_path: str | Path, *,
               budget: int = 24, seed: int = 0, settings: SearchSettings | None = None,
               client: Any = None, restart: bool = False,
               begin: Callable[[int, int], None] | None = None,
               progress: Callable[[dict[str, Any]], None] | None = None,
               notice: Callable[[str], None] | None = None) -> SearchResult:
    """Run the evaluations the journal does not hold yet, on Dask, and choose.

    Args:
        scenario: The robot's station-keeping scenario (robot, plant and its settings,
            the fixed ``[tuning]`` overrides).
        weights: The free weights ([`parse_weights`][twip.tune_search.parse_weights]).
        journal_path: JSON-lines journal (created if missing; its evaluations are kept).
        budget: Number of evaluations, the default included (>= 1).
        seed: Seed of the Sobol sequence.
        settings: How each evaluation runs.
        client: A ``dask.distributed.Client``; None runs in this process (no Dask).
        restart: Start a new journal if the existing one is of another search (the old
            one is renamed, see [`Journal.open`][twip.tune_journal.Journal.open]);
            without it such a journal is refused.
        begin: Called with (evaluations in the journal, budget) before the first new one.
        progress: Called with each new record.
        notice: Called with a line to show the user (a journal restarted).

    Raises:
        ConfigError: On a budget below 1, or a journal of another search without
            ``restart``.
    """
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ConfigError(f"--budget {budget!r}: expected an integer >= 1 (evaluations, the "
                          "default included)")
    settings = settings or SearchSettings()
    space = search_space(scenario.replace(tuning={
        k: v for k, v in scenario.tuning.items() if k not in searched_fields(weights)}),
        weights, seed, settings)
    journal = Journal.open(journal_path, space, restart=restart, notice=notice)
    jobs = build_jobs(scenario, weights, budget, seed, settings)
    done = journal.records()
    todo = [job for job in jobs if job.index not in done]
    new = 0
    if begin is not None:
        begin(len(jobs) - len(todo), len(jobs))

    def keep(record: dict[str, Any]) -> None:
        nonlocal new
        journal.append(record)
        done[record["index"]] = record
        new += 1
        if progress is not None:
            progress(record)

    if client is None:
        for job in todo:
            keep(evaluate(job))
    elif todo:
        from dask.distributed import as_completed

        for future in as_completed(client.map(evaluate, todo, pure=False)):
            keep(future.result())
    records = [done[job.index] for job in jobs]
    chosen = choose(records)
    return SearchResult(records=records, new=new, chosen=chosen, default=done.get(0),
                        values=dict(chosen["values"]) if chosen is not None else {})


def markdown_summary(result: SearchResult, weights: Sequence[Weight]) -> str:
    """Return the search's evaluations as a markdown table, best first."""
    names = [w.name for w in weights]
    lines = ["| # | " + " | ".join(names) + " | forward [N] | backward [N] | station keeping |",
             "|---:|" + "---:|" * len(names) + "---:|---:|---|"]
    ordered = sorted(result.records, key=lambda r: (not r["passes"], -r["objective"],
                                                    distance(r)))
    for r in ordered:
        mark = " (chosen)" if result.chosen is not None and r["index"] == result.chosen["index"] \
            else (" (default)" if r["index"] == 0 else "")
        cells = " | ".join(f"{r['multipliers'][n]:.3g}" for n in names)
        lines.append(f"| {r['index']}{mark} | {cells} | {r['envelope']['forward']:.1f} | "
                     f"{r['envelope']['backward']:.1f} | "
                     f"{'passes' if r['passes'] else 'fails'} |")
    return "\n".join(lines)


__all__ = [
    "DEFAULT_WEIGHTS",
    "WEIGHTS",
    "Job",
    "SearchResult",
    "SearchSettings",
    "Weight",
    "build_jobs",
    "candidate_multipliers",
    "candidate_overrides",
    "choose",
    "distance",
    "evaluate",
    "markdown_summary",
    "parse_weights",
    "push_envelope",
    "run_search",
    "search_space",
    "searched_fields",
    "station_keeping",
    "survives_push",
]

