"""The executor: runs a recipe's BO sequence on the simulated Panda at 1 kHz.

The one place that steps the simulator. One control step, top to bottom (docs/design.md, "The control loop"):

    sense (q, q_dot, tau_j + noise; f_ext from the momentum observer + noise)
    -> pinocchio: J, M_C, C_C, f_g                                  (1)
    -> PQM vector s_t                                               (7)-(9)
    -> collision reflex (opt-in): filtered f_ext past a threshold: stop, hold, error recovery
    -> switching policy: is the current BO done?                    (10)-(13) / baseline / oracle
    -> blending weights                                             (14)-(19)
    -> each active BO's UFIC wrench                                 (3)-(5)
    -> f'_ctrl = sum w_BO f_ctrl,BO                                 (20)-(21)
    -> tau = J^T rho f'_ctrl + g + null-space posture, clipped      (6), (27)
    -> energy tank and valve, charged with the applied torques      (25)-(26)
       (not in a reflex stop: the robot's own stop, which no tank gates)
    -> MuJoCo step; MCAP log record

The controller knows the recipe's believed fixture pose and the nominal tool; the simulator
builds the trial's true world (:mod:`blendctl.trial`). Judging the run from the ground truth
is the referee's job (:mod:`blendctl.referee`); only it and the oracle get the truth port.

A run ends on success, on a failure with a distinct reason (premature transition, BO
timeout, reflex, damage, controller fault, empty tank, process not complete), or on an
exception / Ctrl-C; in every case the MCAP log is closed with a last event saying how it ended.
"""

from __future__ import annotations

import gc
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from blendctl import code_version, provenance
from blendctl import recipe as rc
from blendctl.control import kernels
from blendctl.control.poses import quat_to_matrix
from blendctl.control.pqm import ROT_TOOL_DOWN
from blendctl.control.tank import tank_step, valve
from blendctl.dynamics import REACH_TOLERANCE_M, ForceTare, MomentumObserver, PandaDynamics, reach_error
from blendctl.errors import ModelError
from blendctl.foxglove import FoxgloveViews
from blendctl.referee import Referee, RunEnded
from blendctl.runlog import Event, RunLogWriter
from blendctl.sequencer import BOSequencer, Command
from blendctl.sim.disturbances import Disturber, draw_disturbances
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.robot import TORQUE_LIMITS_NM, panda_urdf_with_tool
from blendctl.sim.scene import World, build_world
from blendctl.sim.tools import TOOLS
from blendctl.sim.truth import GroundTruth
from blendctl.state import F64, RobotState
from blendctl.step_record import step_fields, step_schema_name, step_starts
from blendctl.switching import SwitchingPolicy, make_policy
from blendctl.trial import TrialSetup
from blendctl.vocabulary import EventKind, Outcome

__all__ = ["Proprioception", "TrialResult", "TrialSetup", "build_trial_world", "code_version", "run_trial"]

Progress = Callable[[float, str], None]
PolicyFactory = Callable[[GroundTruth], SwitchingPolicy]
TORQUE_LIMITS = np.asarray(TORQUE_LIMITS_NM)
"""Joint torque limits of the Panda (7,) [Nm]."""

LOG_ALLOWANCE_BYTES = 64 << 20
"""What a log may hold besides its step rows [bytes]: metadata (recipe, URDF), events and
Foxglove's 50 Hz topics; a usb run's whole log is a few MB."""

LOG_CHECK_EVERY = 1000
"""Steps between two looks at the log's size (1 s at 1 kHz) [-]."""


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one trial, as printed by ``blendctl run --json``."""

    process: str
    position: str
    method: str
    seed: int
    success: bool
    reason: str
    detail: str
    duration_s: float
    completion_time_s: float | None
    tank_min_j: float
    log: str
    bo_end_times_s: list[float] = field(default_factory=list)
    bo_tank_change_j: list[float] = field(default_factory=list)
    """Net tank energy change while each BO was current [J] (negative: the BO drained it)."""
    loop_wall_s: float = 0.0
    """Wall-clock time of the control loop alone (scene building and log closing excluded) [s]."""
    completed: bool = False
    """Whether the process was completed (goal met after the hold), recoveries allowed."""
    recoveries: int = 0
    """Recoveries made (back to an earlier BO after a failure) [-]."""

    def to_json(self) -> dict[str, object]:
        """JSON-ready dict."""
        return asdict(self)


class SensorNoise:
    """Zero-mean Gaussian sensor noise, drawn in blocks (one RNG call per :attr:`BLOCK` steps).

    Per step: joint-position (7,) [rad], joint-velocity (7,) [rad/s] and joint-torque noise
    (7,) [Nm], and f_ext noise (6,) [N, Nm], with the recipe's standard deviations. The
    generator fills a block in stream order, so the values do not depend on the block size.
    """

    BLOCK = 25
    """Steps per draw: one call's overhead spread over 25 steps, while the draw itself stays a
    small part of a step (a block of 1000 took 0.8-1 ms inside the loop, once a simulated
    second: it set the controller's p99.9)."""

    def __init__(self, cfg: rc.Noise, rng: np.random.Generator) -> None:
        self._rng = rng
        self._scale = np.array(
            [cfg.joint_position_rad] * 7
            + [cfg.joint_velocity_rad_s] * 7
            + [cfg.joint_torque_nm] * 7
            + [cfg.wrench_force_n] * 3
            + [cfg.wrench_torque_nm] * 3
        )
        self._block = np.empty((0, self._scale.shape[0]))
        self._i = 0

    def next(self) -> tuple[F64, F64, F64, F64]:
        """(q noise (7,), q_dot noise (7,), joint-torque noise (7,), wrench noise (6,)) for one step."""
        if self._i >= self._block.shape[0]:
            self._block = self._rng.standard_normal((self.BLOCK, self._scale.shape[0])) * self._scale
            self._i = 0
        sample = self._block[self._i]
        self._i += 1
        return sample[:7], sample[7:14], sample[14:21], sample[21:]


class _InterruptLatch:
    """Defers Ctrl-C (SIGINT) to a safe point of the control loop.

    A KeyboardInterrupt raised at an arbitrary bytecode can land inside a compiled kernel's
    call and surface as a SystemError; instead the handler only records the request and the
    loop raises KeyboardInterrupt between two steps. A second Ctrl-C interrupts at once.
    Only installed in the main thread (signal handlers cannot be set elsewhere).
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: object = None

    def __enter__(self) -> _InterruptLatch:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]


@contextmanager
def _no_collections() -> Iterator[None]:
    """No garbage collection inside the loop; what existed before it is frozen out of every later one.

    A collection inside the loop stopped one step for 0.3 ms (generation 0) to 2 ms (generation
    1), about 20 times a usb run; those steps set the controller's p99.9 (usb oracle,
    2026-12-17). The loop makes next to no reference cycles (50 unreachable objects over a
    whole usb oracle run, 231 with the learned detector's thread, 0 for the baseline), so
    reference counting frees what it allocates and memory does not grow with the steps.
    Collections resume after the loop, with the heap that existed before it frozen
    (:func:`gc.freeze`): they then scan what the run allocated, not every object of torch,
    MuJoCo and pinocchio.
    """
    was_enabled = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()


def _pose_dict(pose: FixturePose) -> dict[str, object]:
    return {
        "position_m": [float(v) for v in pose.position_m],
        "yaw_rad": float(pose.yaw_rad),
        "tilt_rad": [float(v) for v in pose.tilt_rad],
        "tilt_angle_rad": pose.tilt_angle_rad,
    }


def _metadata(
    recipe: rc.Recipe,
    recipe_text: str,
    position: str,
    method: str,
    seed: int,
    believed: FixturePose,
    true: FixturePose,
    setup: TrialSetup,
) -> dict[str, str]:
    err = setup.tool_error
    return {
        "process": recipe.name,
        "position": position,
        "method": method,
        "seed": str(seed),
        "code_version": code_version(),
        "recipe_yaml": recipe_text,
        "bo_labels": ",".join(bo.label for bo in recipe.bos),
        "tool_mass_kg": repr(TOOLS[recipe.tool].mass_kg),  # the controller's model (PQMs)
        "goal_position_m": ",".join(repr(float(v)) for v in believed.position_m),
        "true_feature_m": ",".join(repr(float(v)) for v in true.position_m),
        # Both sides of every uncertainty of the trial (JSON): what the controller believes and
        # what the simulator built.
        "fixture_pose_believed": json.dumps(_pose_dict(believed)),
        "fixture_pose_true": json.dumps(_pose_dict(true)),
        "tool_error": json.dumps(
            {"length_m": err.length_m, "mass_kg": err.mass_kg, "com_m": list(err.com_m)}
        ),
        "retention_scale": repr(setup.retention_scale),
        "friction": repr(setup.friction),
        "q_start_rad": ",".join(repr(v) for v in setup.q_start),
        "dt_s": repr(recipe.simulation.dt_s),
    }


def build_trial_world(
    recipe: rc.Recipe, position: str, setup: TrialSetup
) -> tuple[FixturePose, FixturePose, World]:
    """(believed fixture pose, true fixture pose, the compiled true world) of one trial.

    The believed pose is the recipe's position with the yaw of the recipe's tool orientation
    (the tool's x axis about base z): the fixture is meant to line up with the tool.

    Raises:
        ModelError: The fixture cannot stand at its true pose.
    """
    pose = recipe.positions.get(position)
    rot = quat_to_matrix(pose.quaternion_wxyz())
    believed = FixturePose(pose.xyz_m, math.atan2(rot[1, 0], rot[0, 0]))
    true_pose = setup.true_pose(believed)
    world = build_world(
        recipe.tool,
        recipe.fixture,
        true_pose,
        setup.friction,
        recipe.simulation.dt_s,
        setup.tool_error,
        setup.retention_scale,
        # a bumped fixture is clamped on a sprung mount; the others stay welded, as they were
        sprung_mount=any(isinstance(d, rc.FixtureShift) for d in recipe.simulation.disturbances),
    )
    return believed, true_pose, world


class Proprioception:
    """What a real Panda senses each step: noisy encoders and torque sensors, and f_ext from them.

    f_ext is the momentum observer's estimate mapped to the tool tip, plus the wrench sensor
    noise, minus the tare bias (:class:`~blendctl.dynamics.ForceTare`). The PQMs of (7)-(9),
    the detector's input, come from the same compiled call.

    Args:
        goal_position, tool_mass_kg: x_goal (3,) [m] and m_t [kg] of the PQMs (the believed
            execution position and the nominal tool).
    """

    def __init__(
        self, sim: rc.Simulation, dyn: PandaDynamics, seed: int, goal_position: F64, tool_mass_kg: float
    ) -> None:
        self.dyn = dyn
        self.noise = SensorNoise(sim.noise, np.random.default_rng([seed, 1]))
        self.observer = MomentumObserver(sim.observer_gain_1_s, sim.dt_s)
        self.tare = ForceTare(sim.tare_window_s)
        self.goal_position = goal_position
        self.tool_mass_kg = tool_mass_kg

    def sense(self, t_s: float, data: mujoco.MjData, tau_applied: F64) -> tuple[RobotState, F64, bool]:
        """The robot's snapshot at ``t_s``, its PQMs s_t (32,) and whether they are all finite;
        ``tau_applied`` is the torque of the last step (7,) [Nm]."""
        noise_q, noise_dq, noise_tau, wrench_noise = self.noise.next()
        q = data.qpos[:7] + noise_q
        dq = data.qvel[:7] + noise_dq
        tau_measured = tau_applied + noise_tau
        terms = self.dyn.compute(q, dq)  # pinocchio terms of (1), nominal tool
        state, pqm, finite = self.dyn.snapshot(
            t_s,
            q,
            dq,
            tau_measured,
            terms,
            self.observer,
            wrench_noise,
            self.tare.bias,
            self.goal_position,
            self.tool_mass_kg,
        )
        self.tare.update(t_s, state.wrench_ext)
        return state, pqm, finite


class _Tank:
    """The energy tank of the loop (25)-(27): its level, its valve, and the lowest level reached."""

    def __init__(self, cfg: rc.Tank) -> None:
        self.cap_j = cfg.cap_j
        self.energy_j = self.min_j = cfg.initial_j
        self.valve = valve(self.energy_j)  # (26); from here on the valve comes with each tank step

    def open_valve(self) -> float:
        """rho of (26) for this step's wrench (27); an empty tank stops the run (the valve is closed).

        Raises:
            RunEnded: The tank is empty.
        """
        if self.valve == 0.0:
            raise RunEnded(False, "tank_empty", "energy tank empty: valve closed, safety stop")
        return self.valve

    def charge(self, power_w: float, dt_s: float) -> None:
        """One tank step (25)-(26) with the power of the torques applied [W]."""
        tank = tank_step(self.energy_j, power_w, dt_s, self.cap_j)
        self.energy_j, self.valve = tank.energy_j, tank.valve
        self.min_j = min(self.min_j, self.energy_j)


@dataclass
class _Trial:
    """One trial, built: the true world, the judge beside it, and the controller's parts."""

    recipe: rc.Recipe
    position: str
    method: str
    seed: int
    world: World
    believed: FixturePose
    true_pose: FixturePose
    setup: TrialSetup
    truth: GroundTruth
    referee: Referee
    policy: SwitchingPolicy
    sensors: Proprioception
    sequencer: BOSequencer
    disturber: Disturber
    q_posture: F64
    n_steps: int
    """The run's hard wall on simulated time: the longest the recipe allows, plus its post-roll [steps]."""
    max_log_bytes: int
    """The run's hard wall on its log: every step row uncompressed, plus LOG_ALLOWANCE_BYTES [bytes]."""
    _braked: bool = False
    """Whether the arm joints are on their brakes (a reflex stop, :meth:`brake`)."""

    @classmethod
    def build(
        cls,
        recipe: rc.Recipe,
        position: str,
        method: str,
        seed: int,
        policy_factory: PolicyFactory | None,
        models_dir: Path | None,
    ) -> _Trial:
        sim = recipe.simulation
        pose = recipe.positions.get(position)
        setup = TrialSetup.draw(recipe, seed)
        # what the controller believes: the recipe's pose and the nominal tool
        goal_position = np.asarray(pose.xyz_m, dtype=float)
        goal_rotation = quat_to_matrix(pose.quaternion_wxyz())
        tool_model = TOOLS[recipe.tool]
        dyn = PandaDynamics(panda_urdf_with_tool(tool_model))
        _check_reach(recipe, position, dyn, goal_rotation, np.asarray(setup.q_start))
        # what the simulator builds: the trial's true world
        believed, true_pose, world = build_trial_world(recipe, position, setup)
        truth = GroundTruth(world)
        referee = Referee(truth, list(recipe.bos), sim.max_contact_force_n, lenient=sim.recovery)
        factory = policy_factory or (lambda port: make_policy(method, port, seed, recipe, models_dir))
        policy = factory(truth)
        q_posture = np.asarray(setup.q_start)
        world.data.qpos[:7] = q_posture
        mujoco.mj_forward(world.model, world.data)
        sequencer = BOSequencer(
            recipe.bos,
            recipe.blending,
            policy,
            goal_position,
            goal_rotation,
            np.asarray(sim.hold_stiffness, dtype=float),
            sim.post_roll_s,
            sim.dt_s,
            recovery=sim.recovery,
            reflex=sim.reflex,
        )
        disturber = Disturber(draw_disturbances(recipe, seed), world, [bo.label for bo in recipe.bos])
        longest_s = recipe.longest_run_s()
        n_steps = math.ceil((longest_s + sim.post_roll_s) / sim.dt_s) + 1
        row_bytes = 4 * sum(step_fields(len(recipe.bos)).values()) + 8  # float32 row and its stamp
        return cls(
            recipe=recipe,
            position=position,
            method=method,
            seed=seed,
            world=world,
            believed=believed,
            true_pose=true_pose,
            setup=setup,
            truth=truth,
            referee=referee,
            policy=policy,
            sensors=Proprioception(sim, dyn, seed, goal_position, tool_model.mass_kg),
            sequencer=sequencer,
            disturber=disturber,
            q_posture=q_posture,
            n_steps=n_steps,
            max_log_bytes=n_steps * row_bytes + LOG_ALLOWANCE_BYTES,
        )

    def thresholds(self) -> list[float]:
        """delta of each BO's learned detector (Table II), NaN where it has none."""
        return [
            math.nan if bo.termination.learned is None else bo.termination.learned.threshold
            for bo in self.recipe.bos
        ]

    def metadata(self, recipe_text: str, extra: Mapping[str, str] | None) -> dict[str, str]:
        """The log's metadata: the trial's own entries and what produced the run (code, versions,
        command, recipe and model hashes: :mod:`blendctl.provenance`), then ``extra`` (which may
        not replace them)."""
        meta = _metadata(
            self.recipe,
            recipe_text,
            self.position,
            self.method,
            self.seed,
            self.believed,
            self.true_pose,
            self.setup,
        )
        meta |= provenance.run_provenance(recipe_text, self.policy.model_files())
        for key, value in (extra or {}).items():
            if key in meta:
                raise ValueError(f"extra_metadata may not replace the trial's own entry {key!r}")
            meta[key] = value
        return meta

    def actuate(self, state: RobotState, wrench: F64, rho: float) -> tuple[F64, F64, float]:
        """The valve-gated wrench rho f'_ctrl of (27), tau of (6) from it (J^T, gravity, null-space
        posture, clipped) [Nm] and the power q_dot^T (tau - g) it injects [W], in one compiled call
        (:func:`~blendctl.control.kernels.actuation`).

        Raises:
            RunEnded: The torques are not finite (a controller fault): the power is then NaN, as
                q_dot and g are finite (the PQM guard ran) and the clipping leaves no infinity.
        """
        sim = self.recipe.simulation
        wrench_applied, tau, power = kernels.actuation(
            wrench,
            rho,
            state.jacobian,
            state.jbar,
            state.gravity_torque,
            state.q,
            state.dq,
            state.mass_matrix,
            self.q_posture,
            sim.nullspace_stiffness_nm_rad,
            TORQUE_LIMITS,
        )
        if not math.isfinite(power):
            raise RunEnded(False, "controller_fault", "NaN in the commanded torques")
        return wrench_applied, tau, power

    def brake(self, on: bool) -> None:
        """Engage (``on``) or release the arm joints' brakes of a reflex stop: a viscous damping
        of ``reflex.brake_damping_nms_rad`` on each arm joint, which MuJoCo integrates implicitly."""
        if on == self._braked:
            return
        reflex = self.recipe.simulation.reflex
        assert reflex is not None or not on  # invariant: only a reflex stops the robot
        self.world.model.dof_damping[:7] = reflex.brake_damping_nms_rad if on and reflex else 0.0
        self._braked = on

    def gravity_only(self, state: RobotState) -> F64:
        """The torques of a stopped robot: its gravity compensation, clipped [Nm]."""
        return np.clip(state.gravity_torque, -TORQUE_LIMITS, TORQUE_LIMITS)

    def joint_torque(self, tau: F64) -> F64:
        """What the joint torque sensors read of the step just simulated (7,) [Nm]: the motors'
        ``tau``, and the brakes' torque when they hold (they act before the sensors, on the
        motor side, as the link side feels it), so the f_ext estimate sees a push on a stopped arm.
        The brake's torque is the implicit one MuJoCo applied, -D q_dot at the step's end."""
        if not self._braked:
            return tau
        return tau - self.world.model.dof_damping[:7] * self.world.data.qvel[:7]

    def step_physics(self, tau: F64) -> None:
        """Apply ``tau`` (7,) [Nm] and advance MuJoCo one step."""
        model, data = self.world.model, self.world.data
        data.ctrl[:7] = tau
        self.world.fixture.before_step(model, data)
        mujoco.mj_step(model, data)

    def finish(
        self, end: RunEnded, log: RunLogWriter, t_s: float, tank: _Tank, loop_wall_s: float
    ) -> TrialResult:
        """Close the log with the run's outcome and return the trial's result."""
        log.close(
            Outcome.SUCCESS if end.success else Outcome.FAILURE,
            end.reason,
            detail=end.detail,
            duration_s=t_s,
            tank_min_j=float(tank.min_j),
            completed=end.completed,
            recoveries=self.sequencer.recoveries,
            loop_wall_s=loop_wall_s,
        )
        seq = self.sequencer
        marks = seq.tank_marks_j
        return TrialResult(
            process=self.recipe.name,
            position=self.position,
            method=self.method,
            seed=self.seed,
            success=end.success,
            reason=end.reason,
            detail=end.detail,
            duration_s=t_s,
            completion_time_s=seq.finished_at_s if end.success else None,
            tank_min_j=float(tank.min_j),
            log=str(log.path),
            bo_end_times_s=seq.bo_end_times_s,
            bo_tank_change_j=[
                float(b - a) for a, b in zip(marks[: seq.n_bos], [*marks[1:], tank.energy_j], strict=False)
            ],
            loop_wall_s=loop_wall_s,
            completed=end.completed,
            recoveries=seq.recoveries,
        )


def _check_reach(recipe: rc.Recipe, position: str, dyn: PandaDynamics, rotation: F64, q_start: F64) -> None:
    """Refuse a position the Panda cannot work at with this tool, before the first step.

    The recipe schema bounds every position by the arm's reach alone (no kinematics there); here
    the kinematics with the recipe's tool check the feature itself and each move-to-pose target
    above it, at the recipe's orientation.

    Raises:
        ModelError: A pose stays more than REACH_TOLERANCE_M from the tool tip's reach (named).
    """
    xyz = np.asarray(recipe.positions.get(position).xyz_m, dtype=float)
    targets = {"the position": xyz}
    for bo in recipe.bos:
        if isinstance(bo, rc.MoveToPose):
            targets[f"{bo.label}'s target"] = xyz + np.asarray(bo.offset_m)
    field = position if position in ("A", "B") else f"training.{position}"
    for what, target in targets.items():
        miss = reach_error(dyn, target, rotation, q_start)
        if miss > REACH_TOLERANCE_M:
            far = (
                "cannot point the tool as the recipe asks there"
                if math.isinf(miss)
                else (f"stays {miss * 1e3:.1f} mm from it at best")
            )
            raise ModelError(
                f"{recipe.name}: position {position} {[round(float(v), 4) for v in xyz]}: the Panda with "
                f"{recipe.tool} cannot reach {what} {[round(float(v), 4) for v in target]} (the kinematics "
                f"{far}); move it (the recipe's positions.{field})"
            )


def run_trial(
    recipe: rc.Recipe,
    recipe_text: str,
    position: str,
    method: str,
    seed: int,
    log_path: Path,
    progress: Progress | None = None,
    policy_factory: PolicyFactory | None = None,
    models_dir: Path | None = None,
    extra_metadata: Mapping[str, str] | None = None,
    foxglove: bool = True,
) -> TrialResult:
    """Run one trial of ``recipe`` at ``position`` and log it to ``log_path``.

    Args:
        recipe, recipe_text: Validated recipe and its YAML text (stored in the log's metadata).
        position: A, B or a training position of the recipe.
        method, seed: Switching method (:class:`~blendctl.vocabulary.Method`); seed (>= 0) of
            all per-trial randomness.
        log_path: MCAP file to write.
        progress: Called about every 0.1 simulated seconds with (t_s, current BO label).
        policy_factory: Builds the policy from the truth port (default: ``make_policy(method, .)``).
        models_dir: Learned switching's models (default: the shipped ``models/``).
        extra_metadata: More log metadata (a campaign's id, its overrides); never replacing the trial's.
        foxglove: Write Foxglove's topics beside ``/step`` (:mod:`blendctl.foxglove`); off only to
            measure what they cost.

    Raises:
        ModelError: The world cannot be built (a fixture below the table) or a learned model is missing.
    """
    trial = _Trial.build(recipe, position, method, seed, policy_factory, models_dir)
    metadata = trial.metadata(recipe_text, extra_metadata)
    seq, referee, policy, tank = trial.sequencer, trial.referee, trial.policy, _Tank(recipe.tank)
    dt, tau_applied, t = recipe.simulation.dt_s, np.zeros(7), 0.0
    log_path.parent.mkdir(parents=True, exist_ok=True)
    fields, schema = step_fields(seq.n_bos), step_schema_name(seq.n_bos)
    log_row = _LogRow(seq.n_bos)
    with (
        _InterruptLatch() as interrupt,
        # log time: the wall-clock start plus simulated time, so a viewer shows when the run was
        # made; /step's stamps and the events' t_s stay simulated (the reader, the golden runs)
        RunLogWriter(
            log_path, metadata, fields, step_schema_name=schema, log_time_origin_ns=time.time_ns()
        ) as log,
        _no_collections(),
    ):
        views = (
            FoxgloveViews(log, trial.world, trial.sensors.dyn, trial.believed, trial.thresholds())
            if foxglove
            else None
        )
        loop_start = time.perf_counter()
        try:
            for k in range(trial.n_steps):
                if interrupt.requested:
                    raise KeyboardInterrupt
                t = k * dt
                # --- sense: proprioception only (encoders, torque sensors, observer f_ext), and
                #     from it the PQMs (7)-(9), the detector's input history ----------------------
                state, pqm, finite = trial.sensors.sense(t, trial.world.data, tau_applied)
                # --- ground truth: for the referee and the oracle only -----------------------
                trial.truth.update()
                for idx in referee.new_true_ends(seq.active, t):  # the log keeps the truth too
                    log.event(t, EventKind.TRUE_END, index=idx, bo=seq.slots[idx].bo.label)
                referee.check(t)
                # --- the PQMs to the detector; pose, twist, f_ext and tau_j derive from q, q_dot --
                if not finite:
                    raise RunEnded(False, "controller_fault", "NaN in the robot state")
                policy.observe(pqm)
                # --- sequencer: switching (10)-(13), blending (14)-(20), UFIC (3)-(5) --------
                if seq.post_roll_over(t):
                    raise referee.verdict()
                cmd = seq.step(t, state, pqm, tank.energy_j)
                if cmd.events:
                    _log_events(log, referee, t, cmd.events)
                # --- torques (6) of the valve-gated wrench (27); the tank (25)-(26) -----------
                #     A reflex stop is the robot's own, not the task controller's: the joints on
                #     their brakes, gravity compensated; no tank gates it and it draws nothing from
                #     the tank, which the recovery finds as it was.
                stopped = seq.stop is not None
                trial.brake(stopped)
                if stopped:
                    rho, wrench_applied, tau = 1.0, cmd.wrench, trial.gravity_only(state)
                else:
                    rho = tank.open_valve()
                    wrench_applied, tau, power = trial.actuate(state, cmd.wrench, rho)
                    tank.charge(power, dt)
                # --- log (float32) and MuJoCo step --------------------------------------------
                row = log_row.fill(
                    pqm, cmd, state, wrench_applied, tau, trial.truth.wrench_true, policy, tank, rho
                )
                log.step(t, row)
                if views is not None:  # Foxglove's topics, at 50 Hz
                    views.step(t, row)
                if trial.disturber.pending:  # fixture shift, push: before the physics step
                    _log_events(log, referee, t, trial.disturber.step(t, seq.active))
                trial.step_physics(tau)
                tau_applied = trial.joint_torque(tau)
                if ended := seq.end_step(t, tank.energy_j):
                    _log_events(log, referee, t, ended)
                if progress is not None and k % 100 == 0:
                    progress(t, seq.phase)
                if k % LOG_CHECK_EVERY == 0 and log.bytes_written > trial.max_log_bytes:
                    raise RunEnded(
                        False,
                        "log_limit",
                        f"the log reached {log.bytes_written} bytes, more than the {trial.max_log_bytes} "
                        "its recipe allows (every step uncompressed, and LOG_ALLOWANCE_BYTES)",
                    )
            raise RunEnded(
                False,
                "bo_timeout",
                f"the run reached its wall of {trial.n_steps} steps: every BO's timeout, each recovery "
                "and the post-roll used up",
            )
        except RunEnded as end:
            return trial.finish(referee.ended(end), log, t, tank, time.perf_counter() - loop_start)
        finally:
            policy.close()


class _LogRow:
    """The step's ``/step`` row (float64, reused every step; the writer copies it), filled with the
    fields of :class:`~blendctl.step_record.StepRecord` in one compiled call."""

    def __init__(self, n_bos: int) -> None:
        self._starts = step_starts(n_bos)
        self._row = np.empty(sum(step_fields(n_bos).values()))

    def fill(
        self,
        pqm: F64,
        cmd: Command,
        state: RobotState,
        wrench_applied: F64,
        tau: F64,
        wrench_true: F64,
        policy: SwitchingPolicy,
        tank: _Tank,
        rho: float,
    ) -> F64:
        """This step's row; ``rho`` is the valve that gated the step's wrench (27)."""
        raw, mean = policy.detector_output()
        ref = cmd.reference
        kernels.step_row(
            self._row,
            self._starts,
            pqm,
            cmd.wrench,
            wrench_applied,
            state.wrench_ext,
            wrench_true,
            cmd.weights,
            float(cmd.active_bo),
            raw,
            mean,
            tank.energy_j,
            rho,
            state.q,
            state.dq,
            tau,
            ref.position,
            ref.rotation,
            ROT_TOOL_DOWN,
            cmd.wrench_target,
        )
        return self._row


def _log_events(log: RunLogWriter, referee: Referee, t_s: float, events: Sequence[Event]) -> None:
    """Write the sequencer's events; the referee learns of every BO end."""
    for ev in events:
        log.event(t_s, ev.kind, **ev.data)
        if ev.kind is EventKind.BO_END:
            referee.bo_ended(ev.data["index"], t_s)
        elif ev.kind is EventKind.RECOVERY:
            referee.bo_failed(ev.data["reason"], ev.data["detail"])
