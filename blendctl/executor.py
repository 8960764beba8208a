"""The executor: runs a recipe's BO sequence on the simulated Panda at 1 kHz.

The one place that steps the simulator. One control step, top to bottom (SPEC.md):

    sense (q, q_dot, tau_j + noise; f_ext from the momentum observer + noise)
    -> pinocchio: J, M_C, C_C, f_g                                  (1)
    -> PQM vector s_t                                               (7)-(9)
    -> switching policy: is the current BO done?                    (10)-(13) / baseline / oracle
    -> blending weights                                             (14)-(19)
    -> each active BO's UFIC wrench                                 (3)-(5)
    -> f'_ctrl = sum w_BO f_ctrl,BO                                 (20)-(21)
    -> tau = J^T rho f'_ctrl + g + null-space posture, clipped      (6), (27)
    -> energy tank and valve, charged with the applied torques      (25)-(26)
    -> MuJoCo step; MCAP log record

The controller knows the recipe's believed fixture pose and the nominal tool; the simulator
builds the trial's true world (:mod:`blendctl.trial`). Judging the run from the ground truth
is the referee's job (:mod:`blendctl.referee`); only it and the oracle get the truth port.

A run ends on success, on a failure with a distinct reason (premature transition, BO
timeout, controller fault, empty tank, process not complete), or on an exception / Ctrl-C;
in every case the MCAP log is closed with a last event saying how it ended.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from blendctl import code_version
from blendctl import recipe as rc
from blendctl.control.blend import blend_alpha, blend_weights, blended_wrench, normalised_blend_time
from blendctl.control.bos import BOContext, reference
from blendctl.control.poses import orientation_error, quat_to_matrix
from blendctl.control.pqm import N_PQM, ROT_TOOL_DOWN, pqm_vector
from blendctl.control.tank import controller_power, tank_step, valve
from blendctl.control.ufic import Reference, UficGains, joint_torques, ufic
from blendctl.dynamics import MomentumObserver, PandaDynamics
from blendctl.referee import Referee, RunEnded
from blendctl.runlog import RunLogWriter
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.robot import TORQUE_LIMITS_NM, panda_urdf_with_tool
from blendctl.sim.scene import World, build_world
from blendctl.sim.tools import TOOLS
from blendctl.sim.truth import GroundTruth
from blendctl.state import F64, RobotState
from blendctl.switching import SwitchingPolicy, SwitchInput, make_policy
from blendctl.trial import TrialSetup

__all__ = ["TrialResult", "TrialSetup", "build_trial_world", "code_version", "log_fields", "run_trial"]

Progress = Callable[[float, str], None]
PolicyFactory = Callable[[GroundTruth], SwitchingPolicy]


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

    def to_json(self) -> dict[str, object]:
        """JSON-ready dict."""
        return asdict(self)


def _gains(g: rc.Gains) -> UficGains:
    return UficGains(
        stiffness=np.asarray(g.stiffness, dtype=float),
        damping=None if g.damping == "critical" else np.asarray(g.damping, dtype=float),
        damping_ratio=g.damping_ratio,
        min_damping=np.asarray(g.min_damping, dtype=float),
        force_p=g.force_p,
        force_i=g.force_i,
        integral_limit=g.force_integral_limit,
    )


class SensorNoise:
    """Zero-mean Gaussian sensor noise, drawn in blocks (one RNG call per 1000 steps).

    Per step: joint-position (7,) [rad], joint-velocity (7,) [rad/s] and joint-torque noise
    (7,) [Nm], and f_ext noise (6,) [N, Nm], with the recipe's standard deviations.
    """

    BLOCK = 1000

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


def log_fields(n_bos: int) -> dict[str, int]:
    """Per-step record layout of the MCAP log (all float32)."""
    return {
        "pqm": N_PQM,  # s_t of (7)
        "wrench_cmd": 6,  # f'_ctrl of (20)
        "wrench_applied": 6,  # rho f'_ctrl of (27)
        "wrench_ext_est": 6,  # f_ext estimate (on the robot)
        "wrench_true": 6,  # simulator contact wrench on the tool (on the robot)
        "weights": n_bos,  # w_BO of (16)-(19)
        "active_bo": 1,  # index of the current BO; n_bos during the post-roll hold
        "detector": 2,  # detector output y_hat and its moving average (NaN without a detector)
        "tank": 2,  # E_tank [J], valve rho
        "q": 7,  # measured joint positions [rad]
        "dq": 7,  # measured joint velocities [rad/s]
        "tau": 7,  # applied joint torque, after clipping [Nm]
        "ref_pose": 6,  # x_d of the current BO: position [m], rotation vector from tool-down [rad]
        "wrench_target": 6,  # f_d, blended like f'_ctrl (zero in the post-roll hold) [N, Nm]
    }


@dataclass
class _Slot:
    """Run-time state of one BO of the sequence."""

    bo: rc.BO
    gains: UficGains
    start_t: float = -1.0
    ctx: BOContext | None = None
    force_integral: F64 = field(default_factory=lambda: np.zeros(6))

    def start(self, t_s: float, ctx: BOContext) -> None:
        """The BO begins (becomes current, or the target of a blend)."""
        self.start_t, self.ctx = t_s, ctx

    def control(self, t_s: float, state: RobotState, dt_s: float) -> tuple[F64, Reference]:
        """This BO's UFIC wrench f_ctrl,BO of (3) at ``t_s`` and the reference it tracks."""
        assert self.ctx is not None  # invariant: start() ran first
        ref = reference(self.bo, t_s - self.start_t, self.ctx)
        out = ufic(state, ref, self.gains, self.force_integral, dt_s)
        self.force_integral = out.force_integral
        return out.wrench, ref


class _Hold:
    """The post-roll: hold the pose the tool has when the last BO ends; no force target, no motion.

    Pure impedance (K_C from ``simulation.hold_stiffness``, critically damped, K_p = K_i = 0)
    around a fixed x_d, so a finished process stops working: a screw that is short stays short.
    """

    def __init__(self, stiffness: F64, state: RobotState) -> None:
        self.gains = UficGains(
            stiffness=stiffness,
            damping=None,
            damping_ratio=1.0,
            min_damping=np.zeros(6),
            force_p=0.0,
            force_i=0.0,
            integral_limit=1.0,
        )
        zero = np.zeros(6)
        self.ref = Reference(state.position.copy(), state.rotation.copy(), zero, zero, zero)
        self._integral = np.zeros(6)

    def control(self, state: RobotState, dt_s: float) -> F64:
        """f_imp of (4) around the held pose (6,) [N, Nm]."""
        return ufic(state, self.ref, self.gains, self._integral, dt_s).wrench


def _ref_pose(ref: Reference) -> F64:
    """x_d as 6 numbers for the log: position and the rotation vector of R_d R_down^T."""
    return np.concatenate((ref.position, orientation_error(ref.rotation, ROT_TOOL_DOWN)))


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
    )
    return believed, true_pose, world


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
) -> TrialResult:
    """Run one trial of ``recipe`` at ``position`` and log it to ``log_path``.

    Args:
        recipe: Validated recipe.
        recipe_text: Its YAML text (stored in the log's metadata).
        position: A, B or a training position of the recipe.
        method: Switching method name (learned, oracle, baseline, delayed_oracle).
        seed: Seed of all per-trial randomness (non-negative).
        log_path: MCAP file to write.
        progress: Called about every 0.1 simulated seconds with (t_s, current BO label).
        policy_factory: Builds the policy from the truth port (default: ``make_policy(method, .)``).
        models_dir: Learned switching's models (default: the shipped ``models/``).
        extra_metadata: More string entries for the log's metadata (a campaign's id and its
            recipe overrides); they may not replace the trial's own entries.

    Raises:
        ModelError: The trial's world cannot be built (e.g. the fixture would be below the table),
            or a learned model is missing or does not fit.
    """
    sim = recipe.simulation
    dt = sim.dt_s
    pose = recipe.positions.get(position)
    setup = TrialSetup.draw(recipe, seed)
    # --- what the controller believes: the recipe's pose and the nominal tool -----------------
    goal_position = np.asarray(pose.xyz_m, dtype=float)
    goal_rotation = quat_to_matrix(pose.quaternion_wxyz())
    tool_model = TOOLS[recipe.tool]
    dyn = PandaDynamics(panda_urdf_with_tool(tool_model))
    # --- what the simulator builds: the trial's true world --------------------------------------
    believed, true_pose, world = build_trial_world(recipe, position, setup)
    model, data, fixture = world.model, world.data, world.fixture
    truth = GroundTruth(world)
    referee = Referee(truth, list(recipe.bos), sim.max_contact_force_n)
    policy = (policy_factory or (lambda port: make_policy(method, port, seed, recipe, models_dir)))(truth)

    observer = MomentumObserver(sim.observer_gain_1_s, dt)
    tare_from, tare_to = sim.tare_window_s
    tare_sum, tare_n, wrench_bias = np.zeros(6), 0, np.zeros(6)
    noise = SensorNoise(sim.noise, np.random.default_rng([seed, 1]))
    torque_limits = np.asarray(TORQUE_LIMITS_NM)
    hold_stiffness = np.asarray(sim.hold_stiffness, dtype=float)
    q_posture = np.asarray(setup.q_start)
    data.qpos[:7] = q_posture
    mujoco.mj_forward(model, data)

    slots = [_Slot(bo, _gains(bo.gains)) for bo in recipe.bos]
    n_bos = len(slots)
    fields = log_fields(n_bos)
    metadata = _metadata(recipe, recipe_text, position, method, seed, believed, true_pose, setup)
    for key, value in (extra_metadata or {}).items():
        if key in metadata:
            raise ValueError(f"extra_metadata may not replace the trial's own entry {key!r}")
        metadata[key] = value
    blend = recipe.blending
    wrenches = np.zeros((n_bos, 6))
    targets = np.zeros((n_bos, 6))  # f_d of each active BO
    one_hot = np.eye(n_bos)
    no_weights = np.zeros(n_bos)
    energy = tank_min = recipe.tank.initial_j
    rho = valve(energy)  # (26); from here on the valve comes with each tank step
    tau_applied = np.zeros(7)
    current = 0
    blend_start: float | None = None
    hold: _Hold | None = None  # the post-roll hold, from when the last BO ended
    finished_at: float | None = None
    bo_end_times: list[float] = []
    tank_marks = [energy]  # tank level each time a new BO became current
    n_steps = (
        math.ceil((sum(s.bo.timeout_s for s in slots) + blend.duration_s * n_bos + sim.post_roll_s) / dt) + 1
    )
    t = 0.0

    log_path.parent.mkdir(parents=True, exist_ok=True)
    with _InterruptLatch() as interrupt, RunLogWriter(log_path, metadata, fields) as log:
        loop_start = time.perf_counter()
        try:
            for k in range(n_steps):
                if interrupt.requested:
                    raise KeyboardInterrupt
                t = k * dt
                # --- sense: proprioception only, with encoder and torque-sensor noise ------------
                noise_q, noise_dq, noise_tau, wrench_noise = noise.next()
                q = data.qpos[:7] + noise_q
                dq = data.qvel[:7] + noise_dq
                tau_measured = tau_applied + noise_tau
                # --- pinocchio terms of (1) (nominal tool) and the torque-based f_ext estimate ---
                terms = dyn.compute(q, dq)
                tau_ext = observer.update(terms[0], terms[2], terms[3], dq, tau_measured)
                # f_ext = Jbar^T tau_ext + noise - tare bias (the bias is zero until the window ends)
                state = dyn.snapshot(t, q, dq, tau_measured, terms, tau_ext, wrench_noise - wrench_bias)
                if tare_from <= t < tare_to:
                    tare_sum += state.wrench_ext
                    tare_n += 1
                elif t >= tare_to and tare_n:
                    wrench_bias, tare_n = tare_sum / tare_n, 0  # fixed from here on
                # --- ground truth: for the referee and the oracle only ---------------------------
                truth.update()
                active = (current, current + 1) if blend_start is not None else (current,)
                for idx in referee.new_true_ends(active, t):  # the log keeps the truth too
                    log.event(t, "true_end", index=idx, bo=slots[idx].bo.label)
                referee.check(t)
                # --- PQMs (7)-(9) ---------------------------------------------------------------
                pqm = pqm_vector(state, goal_position, tool_model.mass_kg)
                if not math.isfinite(float(pqm.sum())):  # pose, twist, f_ext and tau_j derive from q, q_dot
                    raise RunEnded(False, "controller_fault", "NaN in the robot state")
                policy.observe(pqm)  # the detector's input history
                # --- BO bookkeeping: start, timeout, end of the post-roll ---------------------------
                slot = slots[current]
                if slot.ctx is None:
                    slot.start(t, BOContext(state.position, state.rotation, goal_position, goal_rotation))
                    policy.bo_started(current, slot.bo)
                    log.event(t, "bo_start", index=current, bo=slot.bo.label, tank_j=energy)
                if finished_at is not None:
                    if t - finished_at >= sim.post_roll_s:
                        raise referee.verdict()
                elif t - slot.start_t > slot.bo.timeout_s:
                    raise RunEnded(
                        False,
                        "bo_timeout",
                        f"BO {current} ({slot.bo.label}) did not end within {slot.bo.timeout_s:g} s",
                    )
                if hold is None:
                    # --- current BO: reference and UFIC wrench (3)-(5) -----------------------------
                    wrenches[current], ref = slot.control(t, state, dt)
                    targets[current] = ref.wrench
                    # --- switching: is the current BO done? --------------------------------------
                    if blend_start is None:
                        inp = SwitchInput(slot.bo, t - slot.start_t, state, pqm, goal_position, goal_rotation)
                        if policy.done(inp, slot.ctx.start_position):  # type: ignore[union-attr]
                            bo_end_times.append(t)
                            log.event(t, "bo_end", index=current, bo=slot.bo.label, tank_j=energy)
                            referee.bo_ended(current, t)
                            if current == n_bos - 1:  # the process is finished: hold from this step on
                                finished_at = t
                                hold = _Hold(hold_stiffness, state)
                                tank_marks.append(energy)
                                log.event(t, "process_end", post_roll_s=sim.post_roll_s)
                            else:
                                nxt = slots[current + 1]
                                nxt.start(
                                    t, BOContext(state.position, state.rotation, goal_position, goal_rotation)
                                )
                                if policy.blends:
                                    blend_start = t
                                    log.event(t, "blend_start", src=current, dst=current + 1)
                                else:  # hard switch: the next BO takes over at this very step
                                    wrenches[current] = 0.0
                                    targets[current] = 0.0
                                    current += 1
                                    tank_marks.append(energy)
                                    slot = nxt
                                    policy.bo_started(current, slot.bo)
                                    log.event(t, "bo_start", index=current, bo=slot.bo.label, tank_j=energy)
                                    wrenches[current], ref = slot.control(t, state, dt)
                                    targets[current] = ref.wrench
                # --- blending (14)-(20): the next BO runs alongside the current one ------------------
                if hold is not None:  # post-roll: the hold alone, no BO acts
                    alpha = 0.0
                    weights = no_weights
                    wrench_cmd = hold.control(state, dt)
                    ref, wrench_target = hold.ref, hold.ref.wrench
                elif blend_start is None:  # a single active BO: w = e_current and f' = f_ctrl,current
                    alpha = 0.0
                    weights = one_hot[current]
                    wrench_cmd = wrenches[current].copy()
                    wrench_target = targets[current]
                else:
                    alpha = blend_alpha(
                        normalised_blend_time(t, blend_start, blend.duration_s), blend.sharpness
                    )
                    wrenches[current + 1], ref_next = slots[current + 1].control(t, state, dt)
                    targets[current + 1] = ref_next.wrench
                    weights = blend_weights(n_bos, current, alpha)
                    wrench_cmd = blended_wrench(weights, wrenches)
                    wrench_target = blended_wrench(weights, targets)
                # --- joint torques (6): valve-gated wrench, gravity, null-space posture, clipped -----
                rho_applied = rho  # the valve that gates this step's wrench, (27)
                if rho_applied == 0.0:
                    raise RunEnded(False, "tank_empty", "energy tank empty: valve closed, safety stop")
                wrench_applied = rho_applied * wrench_cmd
                tau = joint_torques(
                    state, wrench_applied, q_posture, sim.nullspace_stiffness_nm_rad, torque_limits
                )
                if not math.isfinite(float(tau.sum())):
                    raise RunEnded(False, "controller_fault", "NaN in the commanded torques")
                # --- energy tank (25)-(26), charged with the power of the torques applied ----------
                tank = tank_step(
                    energy, controller_power(dq, tau, state.gravity_torque), dt, recipe.tank.cap_j
                )
                energy, rho = tank.energy_j, tank.valve
                tank_min = min(tank_min, energy)
                record = (pqm, wrench_cmd, wrench_applied, state.wrench_ext, truth.wrench_true, weights)
                scalars = (
                    n_bos if hold is not None else current,
                    *policy.detector_output(),
                    energy,
                    rho_applied,
                )
                log.step(
                    t, np.concatenate((*record, scalars, q, dq, tau, _ref_pose(ref), wrench_target))
                )  # float32 in the log
                # --- MuJoCo step ---------------------------------------------------------------
                data.ctrl[:7] = tau
                fixture.before_step(model, data)
                mujoco.mj_step(model, data)
                tau_applied = tau
                if blend_start is not None and alpha >= 1.0:
                    wrenches[current] = 0.0
                    targets[current] = 0.0
                    current += 1
                    tank_marks.append(energy)
                    blend_start = None
                    log.event(t, "blend_end", bo=slots[current].bo.label)
                    policy.bo_started(current, slots[current].bo)
                if progress is not None and k % 100 == 0:
                    progress(t, "hold" if hold is not None else slots[current].bo.label)
            raise RunEnded(False, "bo_timeout", "the run exceeded the sum of the BO timeouts")
        except RunEnded as end:
            loop_wall = time.perf_counter() - loop_start
            log.close(
                "success" if end.success else "failure",
                end.reason,
                detail=end.detail,
                duration_s=t,
                tank_min_j=float(tank_min),
                loop_wall_s=loop_wall,
            )
            return TrialResult(
                process=recipe.name,
                position=position,
                method=method,
                seed=seed,
                success=end.success,
                reason=end.reason,
                detail=end.detail,
                duration_s=t,
                completion_time_s=finished_at if end.success else None,
                tank_min_j=float(tank_min),
                log=str(log_path),
                bo_end_times_s=bo_end_times,
                bo_tank_change_j=[
                    float(b - a) for a, b in zip(tank_marks[:n_bos], [*tank_marks[1:], energy], strict=False)
                ],
                loop_wall_s=loop_wall,
            )
        finally:
            policy.close()
