"""Settings of the Dynamic Model Decomposition MPC, with the paper's defaults."""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from typing import Any

from twip.config_io import ConfigRecord
from twip.exceptions import ConfigError, ParameterError, TwipWarning
from twip.tuning import (
    BODY_LEAN_TIME_CONSTANT,
    FEEDBACK_LEAN_LIMIT,
    FEEDBACK_LEAN_REACH,
    FEEDBACK_LEAN_TIME_CONSTANT,
    LEAN_HANDOFF_TIME_CONSTANT,
)

#: TOML table that holds the controller settings in a configuration file.
CONTROLLER_TABLE: str = "controller"

FORMULATIONS: tuple[str, ...] = ("condensed", "sparse")
LINEARIZATIONS: tuple[str, ...] = ("olqp", "jacobian")
KINEMATICS_FORMS: tuple[str, ...] = ("velocity", "position")
#: Fallback policies (see [`twip.controllers.fallback`][twip.controllers.fallback]).
FALLBACKS: tuple[str, ...] = ("lqr", "shifted-plan")


@dataclass(frozen=True)
class MPCConfig(ConfigRecord):
    r"""Settings of [`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC].

    Attributes:
        horizon: Number of horizon states N = 1 + T/Δt (k = 1..N; k = 1 is the
            measurement). Inputs and ground forces exist for k = 1..N−1. Paper: 6.
        sampling_period: Δt of the prediction model in [s]. Paper: 0.1.
        control_period: Period of the control loop in [s]. Paper: 0.01 (100 Hz).
        state_weights: Diagonal of Q in (18) for ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]``
            in SI units (1/m², 1/rad², ...). The frozen pitch makes the gravity torque
            constant over the horizon, so the pitch weight must dominate.
        torque_weight: Diagonal of R in (18) in [1/(N·m)²].
        load_split_weight: Weight on $(v_r - v_l)^2$ in [1/N²]. The model has no
            roll, so the split of the vertical load between the wheels is not
            determined; this tiny weight makes the problem strictly convex.
        pitch_gain_p: k_p of the pitch reference (19) in [rad/m].
        pitch_gain_d: k_d of (19) in [rad·s/m].
        pitch_reference: Replace the reference's pitch column by (19). Without it the
            robot neither brakes after a push nor holds a constant push.
        pitch_reference_limit: Clip the pitch reference (19) to ±this lean in [rad];
            ``"friction"`` for atan(μ_s), the steepest lean whose braking the friction
            can hold; ``None`` for no clipping. After pushes above about 150 N, (19)
            asks for a braking lean beyond what the friction allows.
        position_error_limit: Clip the position error of (19),
            s_ref[k] − s_b − ṡ_b (k − 1)Δt, to ±this distance in [m]; ``None`` (the
            paper) for no clipping. With an absolute position reference it bounds the
            lean that a far station asks for after a push (k_p × limit), and with it the
            speed of the way back (about k_p/k_d × limit); not in the paper.
        feedback_lean_limit: Bound B in [rad] on the feedback part of the pitch reference
            (19), f = k_p e + k_d (ṡ_ref − ṡ_b), once a wrench is assumed
            (`set_disturbance`, which gives the lean offset φ_d, see
            ``disturbance_lean``). Without ``feedback_lean_time_constant`` (the
            default) the bound is one-sided: φ_ref = φ_d + clip(f, ±B) where f leans
            φ_d's way (f φ_d ≥ 0), φ_d + f where it leans against it; with it, only the
            feedback's fast part is bounded, φ_ref = φ̄_d + s + clip(f − s, ±B) (below).
            ``None`` (or inf) for no bound, (19) as printed. Not in the paper
            ([`twip.tuning`][twip.tuning] derives it, the same angle on every robot).
        feedback_lean_reach: How far C in [rad] the one-sided bound follows the
            body (without ``feedback_lean_time_constant``): where f leans φ_d's way it
            is bounded by min(max(B, B + d), C), d the body's own lean past φ_d in
            f's direction, (φ̄ − φ_d) sign f, φ̄ the measured pitch low-passed with
            ``body_lean_time_constant``; so a target far ahead of the body is bounded
            at B, and one the body already leans into may go B further, up to C
            ([`fill_body_reference`][twip.mpc.horizon.fill_body_reference]). ``None``,
            0 or any C ≤ B: the bound does not follow (the former rule, bit for bit);
            inf: no cap. Not in the paper (the default is the paper robot's 0.446 rad;
            [`twip.tuning.feedback_lean_reach`][twip.tuning.feedback_lean_reach]
            derives it from the motors).
        body_lean_time_constant: Time constant τ_φ in [s] of the low-pass of the
            measured pitch whose lean past φ_d the reach follows (stepped once a control
            tick, γ = 1 − e^(−h/τ_φ)): the swing of a catch through the bound, shorter
            than τ_φ, does not take the bound with it, a lean the body holds does.
            ``None``: the measured pitch itself. Not in the paper (the default is
            half the paper robot's T = √(L/g), 0.113 s; [`twip.tuning`][twip.tuning]
            gives T/2 on every robot).
        feedback_lean_time_constant: Time constant τ_f in [s] that tells a push from a
            steady force by its duration: the feedback's slow part s, f at k = 1
            low-passed with τ_f once a control tick (s += α (f − s), α = 1 − e^(−h/τ_f),
            h the control period; no rate limit), passes unbounded, and only the
            fast rest f − s is bounded by ±B, whatever φ_d's sign (continuous in every
            input; [`fill_body_reference`][twip.mpc.horizon.fill_body_reference]).
            ``None`` or 0 (the default): no split, the one-sided rule. Not in the paper
            ([`twip.tuning`][twip.tuning] derives it, a time in units of √(L/g)).
        lean_handoff_time_constant: Time constant τ_h in [s] with which the lean offset
            φ_d is handed to (19) once it has persisted (with the split only): φ̄_d is
            φ_d low-passed, with τ_h where it leans further from upright and ten times
            faster where it comes back, so it builds up while a force lasts and is
            given back soon after the estimate shrinks or turns; a push's estimate,
            gone before τ_h, barely leans the robot. The QP still
            takes the whole wrench at once. ``None`` or 0: φ_d taken as it is. Not in
            the paper ([`twip.tuning`][twip.tuning] derives it, a time in units of
            √(L/g)).
        disturbance_lean: With an assumed disturbance
            ([`DMDMPC.set_disturbance`][twip.mpc.controller.DMDMPC.set_disturbance]),
            add to (19) the lean that balances it at rest, so that the robot holds a
            constant push where it is rather than where k_p × error gives that lean (the
            target of offset-free MPC); not in the paper.
        linearization: ``"olqp"`` (the paper, ref. [16]) or ``"jacobian"`` for the
            kinematics (22g–j).
        linearization_radius: Half-width of the OLQP region of interest in [rad].
        linearization_samples: Number of samples of the OLQP region.
        couple_body_wheels: Impose (22i–j), which ties s_b to the wheels.
        kinematics_form: Impose the kinematics (22) in their ``"velocity"`` form
            (22b, d, f, h, j) or ``"position"`` form (22a, c, e, g, i), for k = 2..N.
            Both forms at once, or the velocity form at k = 1, make the QP infeasible
            whenever φ̇ ≠ 0 with OLQP gains: the measurement does not satisfy the
            linearized rate relation.
        friction_cone: Impose (23b).
        motor_speed_limit: Impose (23d) for k = 2..N (at k = 1 it would constrain only
            the measurement and can make the QP infeasible at once).
        solver: Name of the QP solver (see [`twip.solvers.SOLVERS`][twip.solvers.SOLVERS]). Dense
            solvers
            (``daqp``, ``quadprog``) take the condensed form, sparse ones (``osqp``,
            ``piqp``, ``clarabel``) the sparse form.
        formulation: ``"condensed"`` (states and equalities eliminated, 3(N−1)
            variables) or ``"sparse"`` (every variable of (17), the paper's form);
            ``None`` (the default) takes the one the solver solves.
        strict: Raise [`SolverError`][twip.exceptions.SolverError] when a QP fails instead of
            falling back.
        friction_feedforward: Add to the planned torques the feedforward that cancels
            the motors' viscous friction and the rolling resistance on the wheels, from
            the robot's parameters (not in the paper; see
            [`twip.friction_compensation`][twip.friction_compensation]).
        load_split: ``"free"`` (the paper: v_r − v_l is a QP variable, and the two
            friction cones reduce to one on their sum) or ``"centripetal"``: fixed each
            tick from the roll-moment balance at the measured speed and yaw rate, so
            that each wheel's cone is imposed on its own normal force (not in the
            paper; see [`twip.mpc.load_split`][twip.mpc.load_split]).
        friction_load: The normal force each wheel's cone (23b) bounds its tangential
            force by: ``"plan"`` (the paper: the plan's own n_j) or ``"measured"``: a
            load set each tick from outside
            ([`CondensedQP.set_cone_load`][twip.mpc.condensed.CondensedQP.set_cone_load];
            the condensed form only; not in the paper).
        fallback: What a failed tick applies
            ([`twip.controllers.fallback`][twip.controllers.fallback]):
            ``"lqr"`` (the default: the LQR on the same robot parameters, feedback on
            the measured state) or ``"shifted-plan"`` (the last plan, open loop).
    """

    horizon: int = 6
    sampling_period: float = 0.1
    control_period: float = 0.01
    state_weights: tuple[float, ...] = (10.0, 0.0, 100.0, 1.0e4, 10.0, 0.0, 10.0, 3.0)
    torque_weight: float = 0.1
    load_split_weight: float = 1.0e-4
    pitch_gain_p: float = 0.3
    pitch_gain_d: float = 0.3
    pitch_reference: bool = True
    pitch_reference_limit: float | str | None = None
    position_error_limit: float | None = None
    feedback_lean_limit: float | None = FEEDBACK_LEAN_LIMIT
    feedback_lean_reach: float | None = FEEDBACK_LEAN_REACH
    body_lean_time_constant: float | None = BODY_LEAN_TIME_CONSTANT
    feedback_lean_time_constant: float | None = FEEDBACK_LEAN_TIME_CONSTANT or None
    lean_handoff_time_constant: float | None = LEAN_HANDOFF_TIME_CONSTANT
    disturbance_lean: bool = True
    linearization: str = "olqp"
    linearization_radius: float = 0.2
    linearization_samples: int = 41
    couple_body_wheels: bool = True
    kinematics_form: str = "velocity"
    friction_cone: bool = True
    motor_speed_limit: bool = True
    solver: str = "daqp"
    formulation: str | None = None
    strict: bool = False
    friction_feedforward: bool = False
    load_split: str = "free"
    friction_load: str = "plan"
    fallback: str = "lqr"

    TABLE = CONTROLLER_TABLE

    @classmethod
    def from_dict(cls, mapping: Any) -> Any:
        """Build the settings from a dict; missing keys take the defaults.

        Raises:
            ConfigError: On an unknown key, and on ``position_reference``, which moved to
                ``[scenario.reference]``.
        """
        check_moved_keys(mapping, f"[{cls.TABLE}]")
        return super().from_dict(mapping)

    def __post_init__(self) -> None:
        check_horizon_settings(self)
        if (isinstance(self.linearization_samples, bool)
                or not isinstance(self.linearization_samples, int)
                or self.linearization_samples < 2):
            raise ParameterError("linearization_samples", self.linearization_samples,
                                 "an integer >= 2")
        for name in ("linearization_radius", "load_split_weight"):
            _number(self, name)
        if self.formulation is not None and self.formulation not in FORMULATIONS:
            raise ParameterError("formulation", self.formulation,
                                 f"one of {', '.join(FORMULATIONS)}, or unset")
        for name, choices in (
            ("linearization", LINEARIZATIONS),
            ("kinematics_form", KINEMATICS_FORMS),
        ):
            if getattr(self, name) not in choices:
                raise ParameterError(name, getattr(self, name), f"one of {', '.join(choices)}")
        for name in ("couple_body_wheels", "friction_cone"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(name, getattr(self, name), "true or false")
        if not isinstance(self.solver, str):
            raise ParameterError("solver", self.solver, "a solver name")
        check_solver_name(self.solver)
        check_added_settings(self)


class UncoupledKinematicsWarning(UserWarning):
    """A config drops (22i–j): the robot falls on the paper's own scenarios."""


#: The warning's text (docs/fidelity.md gives the measurement).
UNCOUPLED_WARNING: str = (
    "couple_body_wheels=False drops the kinematics (22i-j) that tie the body's horizontal "
    "position to the wheels. The paper says they may be dropped; they may not: the body's "
    "horizontal force becomes free, the plan stops predicting the wheels' motion, and the "
    "robot falls (station-keeping on the built-in plant: at 4.4-4.6 s). Keep "
    "couple_body_wheels=True."
)


def check_added_settings(config: MPCConfig) -> None:
    """Validate the settings beyond the paper (friction feedforward); warn on risky ones.

    Warns:
        UncoupledKinematicsWarning: When ``couple_body_wheels`` is False.
    """
    if config.couple_body_wheels is False:
        warnings.warn(UNCOUPLED_WARNING, UncoupledKinematicsWarning, stacklevel=4)
    if not isinstance(config.friction_feedforward, bool):
        raise ParameterError("friction_feedforward", config.friction_feedforward, "true or false")
    if config.load_split not in ("free", "centripetal"):
        raise ParameterError("load_split", config.load_split, "one of free, centripetal")
    if config.friction_load not in ("plan", "measured"):
        raise ParameterError("friction_load", config.friction_load, "one of plan, measured")



def check_solver_name(name: str) -> None:
    """Refuse a QP solver name that is neither registered nor ``"qpsolvers:NAME"``.

    A name is checked, not its package: a registered solver that is not installed is
    refused when the controller builds it (a SolverError naming the extra).

    Raises:
        ConfigError: Naming the field, the value and the valid names (those of
            [`twip.solvers.SOLVERS`][twip.solvers.SOLVERS], or ``qpsolvers:NAME`` with a
            solver qpsolvers has here).
    """
    from twip.exceptions import SolverError
    from twip.solvers import solver_formulation

    try:
        solver_formulation(name)
    except ConfigError as exc:
        raise ConfigError(f"solver = {name!r} is invalid: {exc}") from None
    except SolverError:  # qpsolvers:NAME without qpsolvers: building it says what to install
        pass


def check_moved_keys(mapping: Any, where: str) -> None:
    """Raise `ConfigError` for controller settings that moved elsewhere."""
    if isinstance(mapping, dict) and "position_reference" in mapping:
        raise ConfigError(
            f"{where}: position_reference = {mapping['position_reference']!r} is no longer a "
            "controller setting; it moved to [scenario.reference] position_reference "
            "(\"relative\" or \"absolute\"): whether positions are relative is the reference "
            "generator's business. Move the key there."
        )


def _number(record: Any, name: str, positive: bool = True) -> None:
    """Check that field ``name`` is a finite real (> 0, or >= 0) and store it as a float."""
    value = getattr(record, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "a real number")
    if not math.isfinite(value) or (value <= 0 if positive else value < 0):
        bound = "> 0" if positive else ">= 0"
        raise ParameterError(name, value, f"a finite number {bound}")
    object.__setattr__(record, name, float(value))


def check_horizon_settings(record: Any) -> None:
    """Validate the settings every MPC here shares (horizon, periods, cost, (19), flags).

    Used by [`MPCConfig`][twip.mpc.config.MPCConfig] and the whole-body MPC's settings, so that both
    accept
    and reject the same values with the same messages.

    Raises:
        ParameterError: Naming the first invalid field.
    """
    if isinstance(record.horizon, bool) or not isinstance(record.horizon, numbers.Integral) or (
            record.horizon < 2):
        raise ParameterError("horizon", record.horizon, "an integer N >= 2 (states k = 1..N)")
    object.__setattr__(record, "horizon", int(record.horizon))  # e.g. numpy.int64(6) -> 6
    horizon = int(record.horizon)
    if horizon > MAX_HORIZON:
        raise ParameterError(
            "horizon", horizon,
            f"an integer N in [2, {MAX_HORIZON}] (N = {horizon} makes a QP of "
            f"{3 * (horizon - 1)} condensed variables a tick; N = 300 already takes "
            "about 2 s a tick, N = 1000 minutes)",
        )
    warn_long_horizon(int(record.horizon))
    for name in ("sampling_period", "control_period", "torque_weight"):
        _number(record, name)
    for name in ("pitch_gain_p", "pitch_gain_d"):
        _number(record, name, positive=False)
    limit = record.pitch_reference_limit
    if limit is not None and limit != "friction":
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not (
                math.isfinite(limit) and limit > 0):
            raise ParameterError("pitch_reference_limit", limit,
                                 "a lean > 0 in rad, \"friction\" for atan(mu_s), or unset")
        object.__setattr__(record, "pitch_reference_limit", float(limit))
    position_limit = record.position_error_limit
    if position_limit is not None:
        if isinstance(position_limit, bool) or not isinstance(position_limit, (int, float)) or (
                not (math.isfinite(position_limit) and position_limit > 0)):
            raise ParameterError("position_error_limit", position_limit,
                                 "a distance > 0 in m, or unset")
        object.__setattr__(record, "position_error_limit", float(position_limit))
    feedback_limit = getattr(record, "feedback_lean_limit", None)
    if feedback_limit is not None:
        if isinstance(feedback_limit, bool) or not isinstance(feedback_limit, (int, float)) or (
                math.isnan(feedback_limit) or feedback_limit <= 0):
            raise ParameterError("feedback_lean_limit", feedback_limit,
                                 "a lean > 0 in rad (inf for no bound), or unset")
        object.__setattr__(record, "feedback_lean_limit", float(feedback_limit))
    reach = getattr(record, "feedback_lean_reach", None)
    if reach is not None:
        if isinstance(reach, bool) or not isinstance(reach, (int, float)) or (
                math.isnan(reach) or reach < 0):
            raise ParameterError("feedback_lean_reach", reach,
                                 "a lean >= 0 in rad (0 or unset: the bound does not follow "
                                 "the body; inf: no cap)")
        object.__setattr__(record, "feedback_lean_reach", float(reach) if reach > 0 else None)
    body_time = getattr(record, "body_lean_time_constant", None)
    if body_time is not None:
        if isinstance(body_time, bool) or not isinstance(body_time, (int, float)) or not (
                math.isfinite(body_time) and body_time >= 0):
            raise ParameterError("body_lean_time_constant", body_time,
                                 "a time >= 0 in s (0 or unset: the measured pitch itself)")
        object.__setattr__(record, "body_lean_time_constant",
                           float(body_time) if body_time > 0 else None)
    for name in ("feedback_lean_time_constant", "lean_handoff_time_constant"):
        value = getattr(record, name, None)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                not (math.isfinite(value) and value >= 0)):
            raise ParameterError(name, value, "a time > 0 in s, or 0 or unset for none")
        object.__setattr__(record, name, float(value) if value > 0 else None)
    try:
        weights = tuple(float(w) for w in record.state_weights)
    except (TypeError, ValueError):
        raise ParameterError("state_weights", record.state_weights, "8 numbers >= 0") from None
    if len(weights) != 8 or not all(math.isfinite(w) and w >= 0 for w in weights):
        raise ParameterError(
            "state_weights", record.state_weights,
            "8 finite numbers >= 0 for [s_b, z_b, psi, phi, ds_b, dz_b, dpsi, dphi]",
        )
    object.__setattr__(record, "state_weights", weights)
    for name in ("pitch_reference", "motor_speed_limit", "strict", "disturbance_lean"):
        if not isinstance(getattr(record, name, False), bool):
            raise ParameterError(name, getattr(record, name), "true or false")
    fallback = getattr(record, "fallback", "lqr")
    if fallback not in FALLBACKS:
        raise ParameterError("fallback", fallback, f"one of {', '.join(FALLBACKS)}")
    if record.sampling_period < record.control_period:
        raise ParameterError(
            "sampling_period", record.sampling_period,
            f"at least the control period ({record.control_period} s)",
        )


#: Horizons N above this draw a [`TwipWarning`][twip.exceptions.TwipWarning]: the QP's size grows
#: with N (the dense solvers' time about as N³), so N = 1000 takes about a minute a tick.
HORIZON_WARNING: int = 100


#: Horizons N above this are refused (measured, Xeon 2.00 GHz, one BLAS thread: a tick of
#: the DMD-MPC with DAQP takes 0.09 ms at N = 6, 11 ms at N = 100, 0.25 s at N = 200 and
#: 2.2 s at N = 300; the whole-body MPC 0.48 s at N = 200).
MAX_HORIZON: int = 200


def warn_long_horizon(horizon: int) -> None:
    """Warn (`TwipWarning`) when ``horizon`` exceeds HORIZON_WARNING."""
    if horizon > HORIZON_WARNING:
        warnings.warn(
            f"horizon = {horizon}: a QP of {3 * (horizon - 1)} condensed variables a tick "
            f"(the default N = 6 has 15); above N = {HORIZON_WARNING} a tick takes seconds to "
            f"minutes instead of microseconds. Keep N = 1 + T/dt for a look-ahead T.",
            TwipWarning, stacklevel=4,
        )
