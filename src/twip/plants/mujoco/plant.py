r"""The plant loop of the MuJoCo plant: `MujocoPlant`, its stepping and observation.

[`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant] implements the
[`twip.simulation.Plant`][twip.simulation.Plant] protocol on a MuJoCo
model generated from [`twip.params.RobotParams`][twip.params.RobotParams] by
[`build_mjcf`][twip.plants.mujoco.model.build_mjcf]. Unlike the
built-in [`twip.simulation.TWIPPlant`][twip.simulation.TWIPPlant], nothing here assumes rolling
without
slipping: the wheels touch the ground through frictional contacts, so the plant can
slip, lift a wheel and fall over, and it reports the contact forces and slip speeds
it actually sees.

* **Integration**: RK4 at 0.5 ms by default (MuJoCo's default Euler is first order).
  Torques are held constant over a step (zero-order hold) and every push start and
  end falls on a substep boundary: each interval between two such times is cut into
  equal substeps no longer than ``timestep``.

Observation: pitch φ is the rotation of the body about the axle, yaw ψ the heading of
the axle (the body orientation is $R_z(\psi) R_x(\rho) R_y(\phi)$, with a roll ρ
that the soft contacts keep ~0); θ_j = φ + hinge angle; x, y the axle midpoint. The
ground forces are the wheels' contact forces resolved in the heading frame, and the
slip is the speed of the wheel's material point at the contact.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip._jit import announce_compilation
from twip.disturbances import Push, breakpoints, push_rows
from twip.exceptions import ParameterError
from twip.model import STATE_SIZE, GroundForces, State
from twip.params import RobotParams
from twip.plants.mujoco.forces import (
    build_geometry,
    c_address,
    forward_with_wrenches,
    step_with_wrenches,
    substep_wrenches,
)
from twip.plants.mujoco.ground import (
    RollingResistance,
    check_incline,
    check_slope,
    plane_rotation,
)
from twip.plants.mujoco.model import (
    _UP,
    BODY_NAME,
    CAMERA_NAME,
    CONTACT_GEOM_NAMES,
    DEFAULT_NOSLIP_ITERATIONS,
    DEFAULT_SOLIMP,
    FLOOR_NAME,
    HINGE_NAMES,
    INTEGRATORS,
    build_mjcf,
    default_solref,
)
from twip.plants.mujoco.observation import (
    O_BODY_VELOCITY,
    O_CONTACT,
    O_LATERAL,
    O_NORMAL,
    O_SLIP,
    O_STATE,
    O_TANGENTIAL,
    OBSERVATION_SIZE,
    OBSERVE_ID_SIZE,
    observe_arrays,
)
from twip.plants.mujoco.render import VideoRecorder, _make_renderer
from twip.plants.mujoco.tick import (
    CONTACT_CAPACITY,
    TICK_DIVERGED,
    TICK_FORWARD,
    TICK_OBSERVE,
    TICK_SKIPPED,
    V_PHI,
    V_PSI,
    V_TAU_R,
    V_TIMESTEP,
    VALUES_SIZE,
    data_layout,
    function_addresses,
    layout_settled,
    tick_arrays,
)
from twip.simulation import IntegrationError, Observation, check_state
from twip.validation import plant_step_inputs

FloatArray = NDArray[np.float64]


#: MuJoCo's warnings of a diverged integration: bad positions, velocities, accelerations.
_BADQPOS, _BADQVEL, _BADQACC = (int(mujoco.mjtWarning.mjWARN_BADQPOS),
                                int(mujoco.mjtWarning.mjWARN_BADQVEL),
                                int(mujoco.mjtWarning.mjWARN_BADQACC))


#: The state's pitch and yaw indices as plain ints (faster to index with than the enum).
_PHI, _PSI = int(State.PHI), int(State.PSI)


def _contiguous(view: np.ndarray) -> np.ndarray:
    """Return a C-contiguous copy of a view of MuJoCo's contact array (the view itself if it is).

    The views of ``data.contact`` are strided with two or more contacts and contiguous
    with none or one: passed as they are, each kernel would be compiled twice (once per
    layout), the second time mid-run when the wheels first leave the floor.
    """
    return np.ascontiguousarray(view)


def _diverged(t0: float, t1: float) -> IntegrationError:
    """The error of a step over [t0, t1] in [s] on which MuJoCo's integration diverged."""
    return IntegrationError(
        f"MuJoCo's integration diverged on [{t0}, {t1}] s (bad positions, velocities or "
        "accelerations; MuJoCo reset the data): lower the timestep or soften the "
        "contact (solref)"
    )


def _wrap(angle: float) -> float:
    """Return ``angle`` in [rad] wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi



def check_simulation_settings(
    timestep: float, integrator: str, solref: Sequence[float] | None,
    solimp: Sequence[float], noslip_iterations: int,
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Validate the MuJoCo plants' simulation settings; return (solref, solimp) as floats.

    Shared by [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant] and the plant of a user's model
    file
    ([`ImportedMujocoPlant`][twip.plants.mujoco.imported.ImportedMujocoPlant]). ``solref`` None is
    [`default_solref`][twip.plants.mujoco.model.default_solref] of the timestep.

    Raises:
        ParameterError: Naming the first invalid setting.
    """
    if isinstance(timestep, bool) or not (
        isinstance(timestep, (int, float)) and math.isfinite(timestep) and timestep > 0
    ):
        raise ParameterError("timestep", timestep, "a substep > 0 s (0.0005 s recommended)")
    if integrator not in INTEGRATORS:
        raise ParameterError("integrator", integrator, f"one of {', '.join(INTEGRATORS)}")
    if (
        isinstance(noslip_iterations, bool)
        or not isinstance(noslip_iterations, int)
        or (noslip_iterations < 0)
    ):
        raise ParameterError("noslip_iterations", noslip_iterations, "an integer >= 0")
    solref = tuple(float(v) for v in (default_solref(timestep) if solref is None else solref))
    solimp = tuple(float(v) for v in solimp)
    if len(solref) != 2 or not all(math.isfinite(v) for v in solref):
        raise ParameterError("solref", solref, "2 finite numbers (time constant [s], ratio)")
    if solref[0] > 0 and solref[0] < 2.0 * timestep:
        raise ParameterError(
            "solref",
            solref,
            f"a contact time constant >= 2 × timestep = {2.0 * timestep:g} s "
            "(MuJoCo would silently soften it); lower the timestep or raise solref[0]",
        )
    if len(solimp) not in (3, 5) or not all(math.isfinite(v) for v in solimp):
        raise ParameterError("solimp", solimp, "3 or 5 finite numbers")
    return solref, solimp


class MujocoPlant:
    """The robot simulated by MuJoCo, behind the `twip.simulation.Plant` protocol.

    Args:
        params: Robot parameters (the defaults if None).
        timestep: Largest integration substep in [s]; a step of the plant is cut into
            equal substeps no longer than this, with push edges on substep boundaries.
        integrator: MuJoCo integrator, one of [`INTEGRATORS`][twip.plants.mujoco.model.INTEGRATORS];
            RK4 by default.
        solref: Contact ``solref`` (time constant in [s], damping ratio); None for
            [`default_solref`][twip.plants.mujoco.model.default_solref] (1 ms at the default
            timestep). A time constant
            must be at least ``2 * timestep`` (MuJoCo would soften it silently).
        solimp: Contact ``solimp`` (d_min, d_max, width in [m], midpoint, power).
        noslip_iterations: Iterations of MuJoCo's no-slip solver, which removes the
            creep of the soft friction (the wheels still slide once the friction cone
            is exceeded); 0 disables it.
        saturate: Clip torques to ``±params.max_torque`` as a real motor would.
        incline: Slope of the floor in [rad] (0: flat), rising along +x; the observation
            is then in the floor's frame (see
            [`twip.plants.mujoco.ground`][twip.plants.mujoco.ground]).
        slope: ``"floor"`` (the default: a tilted floor geom under vertical gravity) or
            ``"gravity"`` (a flat floor under tilted gravity; the same physics).

    Attributes:
        params: Robot parameters.
        xml: The MJCF text of the model (see [`build_mjcf`][twip.plants.mujoco.model.build_mjcf]).
        model: The ``mujoco.MjModel``.
        data: The ``mujoco.MjData`` (read it, but change the state through
            [`reset`][twip.plants.mujoco.plant.MujocoPlant.reset]).
        static_sink: Depth in [m] the wheels sink into the floor at rest upright; the
            plant is reset at that depth so that it starts in equilibrium.
        recorder: The attached [`VideoRecorder`][twip.plants.mujoco.render.VideoRecorder], or None.
    """

    #: Whether [`observe`][twip.plants.mujoco.plant.MujocoPlant.observe] may take the compiled
    #: path of `twip.plants.mujoco.observation` (twip's own model; not a user's file).
    _compiled_observation: bool = True

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        timestep: float = 0.0005,
        integrator: str = "RK4",
        solref: Sequence[float] | None = None,
        solimp: Sequence[float] = DEFAULT_SOLIMP,
        noslip_iterations: int = DEFAULT_NOSLIP_ITERATIONS,
        saturate: bool = True,
        incline: float = 0.0,
        slope: str = "floor",
    ) -> None:
        self.params = params if params is not None else RobotParams()
        self.incline = check_incline(incline)
        self.slope = check_slope(slope)
        #: The floor's axes (uphill, left, normal) as world columns; identity when the
        #: floor is MuJoCo's xy plane (flat, or tilted gravity).
        self.plane = plane_rotation(self.incline if self.slope == "floor" else 0.0)
        solref, solimp = check_simulation_settings(timestep, integrator, solref, solimp,
                                                   noslip_iterations)
        self.timestep = float(timestep)
        self.integrator = integrator
        self.saturate = saturate
        self.xml = build_mjcf(
            self.params,
            timestep=self.timestep,
            integrator=integrator,
            solref=solref,
            solimp=solimp,
            noslip_iterations=noslip_iterations,
            saturate=saturate,
            incline=self.incline,
            slope=self.slope,
        )
        self.solref = solref
        self.solimp = solimp
        self._bind(mujoco.MjModel.from_xml_string(self.xml), BODY_NAME, HINGE_NAMES,
                   CONTACT_GEOM_NAMES, FLOOR_NAME)
        self._rolling = RollingResistance(self.params, self.incline, self._body, self._wheels,
                                          self._hinge_dof, self._floor, self._contact_geoms)
        self._bind_forces(np.eye(3), np.zeros(3))
        self.static_sink = self._find_static_sink()
        self.reset(np.zeros(STATE_SIZE))

    def _bind(self, model: mujoco.MjModel, body: str, hinges: Sequence[str],
              contact_geoms: Sequence[str], floor: str) -> None:
        """Take ``model``, find the robot's elements in it by name, and zero the loop state.

        Shared with
        [`ImportedMujocoPlant`][twip.plants.mujoco.imported.ImportedMujocoPlant], whose names
        are the user's. ``hinges`` and ``contact_geoms`` are ordered ``[right, left]``;
        the wheels are the hinges' child bodies.
        """
        self.model = model
        self.data = mujoco.MjData(model)
        m = model
        self._body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in hinges]
        self._wheels = [int(m.jnt_bodyid[j]) for j in joints]
        self._hinge_qpos = [int(m.jnt_qposadr[j]) for j in joints]
        self._hinge_dof = [int(m.jnt_dofadr[j]) for j in joints]
        self._contact_geoms = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in contact_geoms
        ]
        self._floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, floor)
        self._observe_ids = np.array(
            [self._body, *self._wheels, *self._hinge_qpos, *self._hinge_dof, self._floor,
             *self._contact_geoms, int(m.body_rootid[self._body])], dtype=np.int64)[
                 :OBSERVE_ID_SIZE]
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._force6 = np.zeros(6)
        self._time = 0.0
        #: The fused step's values (see twip.plants.mujoco.tick), which hold the last
        #: pitch and yaw read (`_phi`, `_psi`).
        self._values = np.zeros(VALUES_SIZE)
        self._applied = np.zeros(2)
        self.recorder: VideoRecorder | None = None

    def _bind_forces(self, frame: FloatArray, origin: FloatArray) -> None:
        """Prepare the per-substep wrenches of `twip.plants.mujoco.forces`.

        Args:
            frame: The push frame's axes as columns in the body frame (3, 3).
            origin: The push frame's origin in the body frame in [m] (3,).

        Needs [`plane`][twip.plants.mujoco.plant.MujocoPlant.plane] and the rolling resistance set;
        shared with the imported plant.
        """
        self._push_frame, self._push_origin = frame, origin
        rolling = self._rolling
        self._ids = rolling.ids.copy()
        self._geometry = build_geometry(self.plane, frame, origin, rolling.radius,
                                        rolling.viscous, rolling.coulomb, rolling.speed)
        m, d = self.model, self.data  # MuJoCo's arrays keep their memory for the data's life
        self._arrays = (d.xfrc_applied, d.xmat, d.xpos, d.xipos, d.qvel, d.qacc)
        self._warmstart = (d.qacc_warmstart, np.zeros(m.nv))  # MuJoCo's, and a scratch copy
        #: What the compiled observation reads (see twip.plants.mujoco.observation).
        self._observed = (d.qpos, d.qvel, d.xmat, d.xpos, d.cvel, d.subtree_com)
        self._warning_numbers = d.warning.number  # a live view of MuJoCo's warning counts
        self._addresses = (int(m._address), int(d._address))
        #: Whether the substeps loop in compiled code (MuJoCo's C functions found; they are
        #: looked up on each use, as ctypes objects do not copy with the plant).
        self._compiled_loop = all(c_address(name) is not None
                                  for name in ("mj_step", "mj_forward", "mj_contactForce"))
        self._force6_address = int(self._force6.ctypes.data)
        self._ctrl = d.ctrl
        #: The fused step's ``layout`` (see twip.plants.mujoco.tick): found at the first
        #: step that can probe it; raw addresses of this data, never copied with the plant.
        self._layout: NDArray[np.int64] | None = None
        self._fused = self._compiled_loop and self._compiled_observation
        #: The pushes, the window [before, after) in [s] between their edges and their rows
        #: over it, of the last steady step (see `_steady_rows`).
        self._push_window: tuple[Sequence[Push], float, float, FloatArray] | None = None
        self._contact_scratch = (np.zeros((CONTACT_CAPACITY, 2), dtype=np.int32),
                                 np.zeros((CONTACT_CAPACITY, 3)), np.zeros((CONTACT_CAPACITY, 9)))
        if self._compiled_loop:
            announce_compilation(*((tick_arrays,) if self._fused else
                                   (step_with_wrenches, forward_with_wrenches)))

    def __getstate__(self) -> dict[str, object]:
        """The plant's state for a copy or a pickle, without the fused step's raw addresses."""
        state = self.__dict__.copy()
        state["_layout"] = None
        state["_addresses"] = (0, 0)  # a copy rebinds its own data's arrays on first use
        return state

    def _apply_wrenches(self, rows: FloatArray, lead: float = 0.0) -> None:
        """Set ``data.xfrc_applied``: the pushes ``rows`` (k, 6) and the rolling couples.

        ``lead`` in [s]: evaluate the rolling resistance that far ahead (half the coming
        substep; see
        [`RollingResistance`][twip.plants.mujoco.ground.RollingResistance]). Which wheels
        touch the floor is sampled once per interval of
        [`step`][twip.plants.mujoco.plant.MujocoPlant.step].
        """
        substep_wrenches(*self._arrays, self._geometry, self._ids, rows,
                         self._rolling.in_contact, lead)

    @property
    def _phi(self) -> float:
        """The last pitch read in [rad] (the next is unwrapped against it)."""
        return float(self._values[V_PHI])

    @_phi.setter
    def _phi(self, value: float) -> None:
        self._values[V_PHI] = value

    @property
    def _psi(self) -> float:
        """The last yaw read in [rad] (the next is unwrapped against it)."""
        return float(self._values[V_PSI])

    @_psi.setter
    def _psi(self, value: float) -> None:
        self._values[V_PSI] = value

    # --- protocol -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Current plant time in [s]."""
        return self._time

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Put the plant in ``state`` (9,) at ``time`` in [s] and observe it.

        The wheels roll without slipping in the state set (the axle moves at
        v = R(θ̇_r + θ̇_l)/2, turning at ψ̇ = R(θ̇_r − θ̇_l)/W) and sink
        [`static_sink`][twip.plants.mujoco.plant.MujocoPlant] into the floor.

        Raises:
            ShapeError: If ``state`` is not a finite (9,) array.
        """
        state = check_state(state)
        self._time = float(time)
        self._applied = np.zeros(2)
        self._set_state(state, self.static_sink)
        self.data.ctrl[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        if self.recorder is not None:
            self.recorder.restart(self._time)
        return self.observe()

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Simulate ``duration`` in [s] with torques ``tau`` in [N·m] held constant.

        Args:
            tau: Motor torques ``[τ_r, τ_l]`` on the body in [N·m].
            duration: Step length in [s].
            pushes: Pushes on the body; each one acts over exactly its window.

        Raises:
            ShapeError: If ``tau`` is not two finite numbers.
            ParameterError: If ``duration`` is not a finite number > 0.
            IntegrationError: If MuJoCo's integration diverged.
        """
        torque, duration = plant_step_inputs(tau, duration,
                                             self.params.max_torque if self.saturate else None)
        self._check_bound()
        if self._fused and self._compiled_loop and self.recorder is None:
            observation = self._step_fused(torque, duration, pushes)
            if observation is not None:
                return observation
        return self._step_intervals(torque, duration, pushes)

    def _step_fused(self, torque: FloatArray, duration: float, pushes: Sequence[Push]
                    ) -> Observation | None:
        """`step` in one compiled call (`twip.plants.mujoco.tick`), or None to step otherwise.

        Only for a step of one interval (no push edge inside it) on which `_step_intervals`
        would run the compiled substeps: the same kernels in the same order, so the same
        numbers. None (nothing done) on any other step, or until the layout is found.
        """
        t0 = self._time
        t1 = t0 + float(duration)
        rows = end_rows = self._steady_rows(pushes, t0, t1)
        if rows is None:  # a push starts or ends in (t0, t1]
            if len(breakpoints(pushes, t0, t1)) != 2:
                return None
            rows, end_rows = push_rows(pushes, 0.5 * (t0 + t1)), push_rows(pushes, t1)
        if len(rows) == 0 and not self._rolling.active:
            return None
        layout = self._layout
        if layout is None:
            layout = self._layout = data_layout(self.model, self.data, self._force6)
            if layout is None:
                self._fused = not layout_settled()  # retry until the probe has decided
                return None
        self._values[V_TAU_R:V_TIMESTEP + 1] = (torque[0], torque[1], t0, t1, self.timestep)
        out = np.empty(OBSERVATION_SIZE)
        code = tick_arrays(function_addresses(), layout, self._ids, self._observe_ids,
                           self._geometry, self.plane, self._rolling.in_contact, rows,
                           end_rows, self._values, self._force6, self._warmstart[1],
                           *self._contact_scratch, out)
        if code == TICK_SKIPPED:
            return None
        if code == TICK_DIVERGED:
            raise _diverged(t0, t1)
        self._time = t1
        self._applied = torque
        if code == TICK_FORWARD:
            return self._end_step(t1, pushes)
        if code == TICK_OBSERVE:
            return self.observe()
        return self._observation_from(out)

    def _steady_rows(self, pushes: Sequence[Push], t0: float, t1: float) -> FloatArray | None:
        """Return the push rows (k, 6) acting over [t0, t1] in [s], or None if they change.

        None when a push starts or ends in (t0, t1], or when ``pushes`` is not a tuple (a
        list may change between steps). Otherwise the rows are constant over the step
        and equal to ``push_rows`` at any time of it; they are kept with the window
        between the edges around it, so that a run's steps between two edges find them
        with two comparisons.
        """
        window = self._push_window
        if window is not None and window[0] is pushes and window[1] <= t0 and t1 < window[2]:
            return window[3]
        if not isinstance(pushes, tuple):
            return None
        edges = [edge for push in pushes for edge in (push.start, push.end)]
        after = min((edge for edge in edges if edge > t0), default=math.inf)
        if after <= t1:
            return None
        before = max((edge for edge in edges if edge <= t0), default=-math.inf)
        rows = push_rows(pushes, t0)
        self._push_window = (pushes, before, after, rows)
        return rows

    def _step_intervals(self, torque: FloatArray, duration: float, pushes: Sequence[Push]
                        ) -> Observation:
        """`step` interval by interval between the push edges (each a substep loop)."""
        m, d = self.model, self.data
        self._ctrl[:] = torque
        warnings_before = self._instability_warnings()
        t0, t1 = self._time, self._time + float(duration)
        rolling = self._rolling
        total = 0.0
        for a, b in itertools.pairwise(breakpoints(pushes, t0, t1)):
            rows = push_rows(pushes, 0.5 * (a + b))
            count = max(1, math.ceil((b - a) / self.timestep - 1e-9))
            substep = (b - a) / count
            m.opt.timestep = substep
            if len(rows) == 0 and self.recorder is None and not rolling.active:
                d.xfrc_applied[:] = 0.0
                mujoco.mj_step(m, d, nstep=count)
            elif self.recorder is None and self._compiled_loop:  # compiled substeps
                total = step_with_wrenches(c_address("mj_step"), *self._addresses, count,
                                           *self._arrays, self._geometry, self._ids, rows,
                                           rolling.in_contact, _contiguous(d.contact.geom),
                                           0.5 * substep)
                continue
            else:  # the wrenches change with the state: set them before every substep
                if rolling.active:
                    rolling.update_contacts(d)
                self._python_substeps(rows, count, a, b)
            total = float(d.qvel.sum())
        m.opt.timestep = self.timestep
        # on bad accelerations MuJoCo warns and resets the data (which also rewinds d.time)
        warned = self._instability_warnings() > warnings_before
        if warned or abs(d.time - t1) > 1e-6 or not math.isfinite(total):
            raise _diverged(t0, t1)
        self._time = t1
        d.time = t1
        self._applied = torque
        return self._end_step(t1, pushes)

    def _end_step(self, t1: float, pushes: Sequence[Push]) -> Observation:
        """Forward the dynamics at the step's end ``t1`` in [s] and observe (see `step`)."""
        m, d, rolling = self.model, self.data, self._rolling
        # observe under the pushes that act from t1 on, as TWIPPlant does
        rows = push_rows(pushes, t1)
        if self._compiled_loop:
            forward_with_wrenches(c_address("mj_forward"), *self._addresses, *self._arrays,
                                  *self._warmstart, self._geometry, self._ids, rows,
                                  rolling.in_contact, _contiguous(d.contact.geom))
        else:
            if rolling.active:
                rolling.update_contacts(d)
            self._apply_wrenches(rows)
            warmstart = d.qacc_warmstart.copy()
            mujoco.mj_forward(m, d)
            d.qacc_warmstart[:] = warmstart
        return self.observe()

    def _check_bound(self) -> None:
        """Bind the arrays of a copied plant's own data (the kernels hold raw addresses)."""
        if int(self.data._address) != self._addresses[1]:
            self._bind_forces(self._push_frame, self._push_origin)

    def _python_substeps(self, rows: FloatArray, count: int, a: float, b: float) -> None:
        """Run ``count`` substeps over [a, b] in [s] from Python, wrenches set before each."""
        m, d = self.model, self.data
        lead = 0.5 * m.opt.timestep
        arrays, geometry, ids = self._arrays, self._geometry, self._ids
        in_contact = self._rolling.in_contact
        for k in range(count):
            substep_wrenches(*arrays, geometry, ids, rows, in_contact, lead)
            mujoco.mj_step(m, d)
            if self.recorder is not None:
                self.recorder.update(a + (k + 1) * (b - a) / count)

    def observe(self) -> Observation:
        """Return the current observation in the paper's conventions."""
        if self._compiled_loop and self._compiled_observation:
            return self._observe_compiled()
        state, heading = self._read_state()
        contacts = self._wheel_contacts()  # once for the ground forces, the slip, the contact
        return Observation(
            time=self._time,
            state=state,
            ground=self._ground_forces(heading, contacts),
            slip=self._slip_speeds(contacts),
            applied_torque=self._applied.copy(),
            contact=np.array([1.0 if found else 0.0 for found in contacts]),
            body_velocity=self._body_velocity(heading),
        )

    def _observe_compiled(self) -> Observation:
        """`observe` in one compiled call (`twip.plants.mujoco.observation`); the same answer.

        The fields are views of one fresh array (each observation has its own).
        """
        self._check_bound()
        contact = self.data.contact
        out = np.empty(OBSERVATION_SIZE)
        observe_arrays(c_address("mj_contactForce"), *self._addresses, *self._observed,
                       _contiguous(contact.geom), _contiguous(contact.pos),
                       _contiguous(contact.frame), self.plane, self._observe_ids,
                       self._phi, self._psi, self._force6, self._force6_address, out)
        self._phi, self._psi = float(out[_PHI]), float(out[_PSI])
        return self._observation_from(out)

    def _observation_from(self, out: FloatArray) -> Observation:
        """The observation of the compiled kernels' ``out``, its fields views of it."""
        return Observation(
            time=self._time,
            state=out[O_STATE],
            ground=GroundForces(tangential=out[O_TANGENTIAL], normal=out[O_NORMAL],
                                lateral=float(out[O_LATERAL])),
            slip=out[O_SLIP],
            applied_torque=self._applied.copy(),
            contact=out[O_CONTACT],
            body_velocity=out[O_BODY_VELOCITY],
        )

    def _axle_point(self) -> FloatArray:
        """The axle midpoint in world coordinates (the body frame's origin here)."""
        return self.data.xpos[self._body]

    def _body_velocity(self, heading: FloatArray) -> FloatArray:
        """Return ``[v, ψ̇]``: the axle midpoint's speed along the heading, the yaw rate.

        The yaw rate is the body's angular velocity about the floor's normal (exact at
        zero roll; off by φ̇ sin(roll) when the body rolls).
        """
        m, d = self.model, self.data
        mujoco.mj_jac(m, d, self._jacp, self._jacr, self._axle_point(), self._body)
        velocity = self.plane.T @ (self._jacp @ d.qvel)
        omega = self.plane.T @ (self._jacr @ d.qvel)
        return np.array([float(heading[:, 0] @ velocity), float(omega[2])])

    def wheel_contact(self) -> FloatArray:
        """Return ``[right, left]``: 1.0 where the wheel touches the floor, else 0.0."""
        return np.array([1.0 if found else 0.0 for found in self._wheel_contacts()])

    # --- rendering --------------------------------------------------------------------------
    def record(
        self,
        fps: float = 30.0,
        width: int = 640,
        height: int = 480,
        camera: str = CAMERA_NAME,
        shadows: bool = True,
    ) -> VideoRecorder:
        """Attach and return a `VideoRecorder` that renders while the plant steps.

        Args:
            fps: Frames per second of simulated time, in [Hz].
            width: Image width in pixels (16 to 1920).
            height: Image height in pixels (16 to 1088).
            camera: Name of an MJCF camera. Both follow the robot's CoM but keep their
                world direction (they do not turn with ψ): ``"track"`` looks from the
                front right of a robot heading along +x, ``"side"`` from its right (−y).
            shadows: Render shadows (about twice the time with software OpenGL).

        Raises:
            RenderError: If no OpenGL backend is available.
        """
        self.stop_recording()
        self.recorder = VideoRecorder(
            self, fps=fps, width=width, height=height, camera=camera, shadows=shadows
        )
        return self.recorder

    def stop_recording(self) -> VideoRecorder | None:
        """Detach the recorder, free its OpenGL context and return it (with its frames)."""
        recorder, self.recorder = self.recorder, None
        if recorder is not None:
            recorder.close()
        return recorder

    def render(
        self,
        width: int = 640,
        height: int = 480,
        camera: str = CAMERA_NAME,
        shadows: bool = True,
    ) -> NDArray[np.uint8]:
        """Return one image (height, width, 3) of ``uint8`` of the current state.

        Arguments as in [`record`][twip.plants.mujoco.plant.MujocoPlant.record].

        Raises:
            RenderError: If no OpenGL backend is available.
        """
        renderer = _make_renderer(self.model, width, height, camera, shadows)
        try:
            renderer.update_scene(self.data, camera=camera)
            return renderer.render().copy()
        finally:
            renderer.close()

    # --- internals -------------------------------------------------------------------------
    def _instability_warnings(self) -> int:
        """Return how many times MuJoCo found bad positions, velocities or accelerations."""
        numbers = self._warning_numbers
        return int(numbers[_BADQPOS]) + int(numbers[_BADQVEL]) + int(numbers[_BADQACC])

    def _set_state(self, state: FloatArray, sink: float) -> None:
        """Write ``state`` into ``data.qpos``/``qvel`` (without mj_forward)."""
        p, d = self.params, self.data
        R, W = p.wheel_radius, p.wheel_distance
        psi, phi = float(state[State.PSI]), float(state[State.PHI])
        dphi = float(state[State.DPHI])
        dtheta = state[[State.DTHETA_R, State.DTHETA_L]]
        theta = state[[State.THETA_R, State.THETA_L]]
        v = 0.5 * R * float(dtheta[0] + dtheta[1])
        yaw_rate = R / W * float(dtheta[0] - dtheta[1])
        quat = np.array([math.cos(psi / 2.0), 0.0, 0.0, math.sin(psi / 2.0)])
        pitch = np.array([math.cos(phi / 2.0), 0.0, math.sin(phi / 2.0), 0.0])
        orientation = np.zeros(4)
        mujoco.mju_mulQuat(orientation, quat, pitch)
        P = self.plane  # the state is in the floor's frame; MuJoCo's is the world's
        plane_quat = np.zeros(4)
        mujoco.mju_mat2Quat(plane_quat, P.reshape(-1))
        in_world = np.zeros(4)
        mujoco.mju_mulQuat(in_world, plane_quat, orientation)
        d.qpos[:] = self.model.qpos0
        d.qvel[:] = 0.0
        d.qpos[0:3] = P @ np.array([state[State.X], state[State.Y], R - sink])
        d.qpos[3:7] = in_world
        c, s = math.cos(psi), math.sin(psi)
        d.qvel[0:3] = P @ np.array([v * c, v * s, 0.0])
        omega_plane = np.array([-dphi * s, dphi * c, yaw_rate])
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, orientation)  # the body's axes in the floor's frame
        d.qvel[3:6] = rotation.reshape(3, 3).T @ omega_plane  # free joint: local angular rate
        for j in range(2):
            d.qpos[self._hinge_qpos[j]] = theta[j] - phi
            d.qvel[self._hinge_dof[j]] = dtheta[j] - dphi
        d.act[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.time = self._time
        self._phi, self._psi = phi, psi

    def _find_static_sink(self) -> float:
        """Return the wheels' sink in [m] at which the upright robot at rest is in balance."""
        m, d = self.model, self.data
        low, high = 0.0, 0.2 * self.params.wheel_radius
        for _ in range(60):
            mid = 0.5 * (low + high)
            self._set_state(np.zeros(STATE_SIZE), mid)
            mujoco.mj_forward(m, d)
            if self.plane[:, 2] @ d.qacc[0:3] < 0.0:  # still falling: sink deeper
                low = mid
            else:
                high = mid
        return 0.5 * (low + high)

    def _attitude(self, upright: FloatArray, omega: FloatArray
                  ) -> tuple[float, float, float, FloatArray]:
        """Return (ψ, pitch, pitch rate, heading rotation) of an upright body frame.

        Args:
            upright: The body frame that stands upright at zero pitch (columns: forward,
                axle to the left, up), in the floor's frame.
            omega: The body's angular velocity in the floor's frame in [rad/s].

        ψ and the pitch are unwrapped against the last reading; the heading rotation has
        the columns forward, left, up. Shared with the imported plant.
        """
        axle = upright[:, 1]
        psi = self._psi + _wrap(math.atan2(-axle[0], axle[1]) - self._psi)
        c, s = math.cos(psi), math.sin(psi)
        forward = np.array([c, s, 0.0])
        left = np.array([-s, c, 0.0])
        # R = R_z(ψ) R_x(ρ) R_y(φ): the first row of R_z(ψ)ᵀR is (cos φ, 0, sin φ)
        top = forward @ upright
        phi = self._phi + _wrap(math.atan2(top[2], top[0]) - self._phi)
        self._phi, self._psi = phi, psi
        roll_cos = math.sqrt(max(1.0 - axle[2] ** 2, 1e-12))
        return psi, phi, float(omega @ left) / roll_cos, np.column_stack([forward, left, _UP])

    def _read_state(self) -> tuple[FloatArray, FloatArray]:
        """Return the state (9,) and the heading rotation (3, 3) (columns forward, left, up)."""
        d = self.data
        rotation = self.plane.T @ d.xmat[self._body].reshape(3, 3)  # in the floor's frame
        # the body's angular velocity in the floor's frame (the free joint's is local)
        psi, phi, dphi, heading = self._attitude(rotation, rotation @ d.qvel[3:6])
        state = np.zeros(STATE_SIZE)
        position = self.plane.T @ d.qpos[0:3]
        state[State.X], state[State.Y] = position[0], position[1]
        state[State.PSI] = psi
        state[State.PHI] = phi
        state[State.DPHI] = dphi
        for j, (pos, rate) in enumerate(
            ((State.THETA_R, State.DTHETA_R), (State.THETA_L, State.DTHETA_L))
        ):
            state[pos] = phi + d.qpos[self._hinge_qpos[j]]
            state[rate] = dphi + d.qvel[self._hinge_dof[j]]
        return state, heading

    def _wheel_contacts(self) -> list[list[int]]:
        """Return, per wheel, the indices of its active contacts with the floor."""
        found: list[list[int]] = [[], []]
        if self.data.ncon == 0:
            return found
        floor, right, left = self._floor, self._contact_geoms[0], self._contact_geoms[1]
        for i, (a, b) in enumerate(self.data.contact.geom.tolist()):
            if a != floor and b != floor:
                continue
            if right in (a, b):
                found[0].append(i)
            if left in (a, b):
                found[1].append(i)
        return found

    def _ground_forces(self, heading: FloatArray,
                       contacts: list[list[int]] | None = None) -> GroundForces:
        """Return the floor's forces on the wheels in the heading frame.

        ``contacts`` as `_wheel_contacts` returns them (found again if None).
        """
        m, d = self.model, self.data
        tangential, normal, lateral = np.zeros(2), np.zeros(2), 0.0
        contacts = self._wheel_contacts() if contacts is None else contacts
        if not (contacts[0] or contacts[1]):
            return GroundForces(tangential=tangential, normal=normal, lateral=0.0)
        frames, geom1 = d.contact.frame, d.contact.geom[:, 0]
        to_heading = heading.T @ self.plane.T
        for j, indices in enumerate(contacts):
            for i in indices:
                mujoco.mj_contactForce(m, d, i, self._force6)
                frame = frames[i].reshape(3, 3)  # rows: normal, tangent 1, tangent 2
                force = frame.T @ self._force6[:3]  # on geom2, from geom1, in world axes
                if int(geom1[i]) != self._floor:
                    force = -force  # the wheel is geom1: the floor's force is the opposite
                local = to_heading @ force
                tangential[j] += local[0]
                lateral += local[1]
                normal[j] += local[2]
        return GroundForces(tangential=tangential, normal=normal, lateral=float(lateral))

    def _slip_speeds(self, contacts: list[list[int]] | None = None) -> FloatArray:
        """Return the tangential speed in [m/s] of each wheel's material at its contact.

        ``contacts`` as `_wheel_contacts` returns them (found again if None).
        """
        m, d = self.model, self.data
        slip = np.zeros(2)
        contacts = self._wheel_contacts() if contacts is None else contacts
        if not (contacts[0] or contacts[1]):
            return slip
        positions, frames = d.contact.pos, d.contact.frame
        for j, indices in enumerate(contacts):
            for i in indices[:1]:
                mujoco.mj_jac(m, d, self._jacp, None, positions[i], self._wheels[j])
                velocity = self._jacp @ d.qvel
                normal = frames[i, :3]
                tangent = velocity - (velocity @ normal) * normal
                slip[j] = math.sqrt(float(tangent @ tangent))
        return slip
