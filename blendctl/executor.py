"""The executor: runs a recipe's BO sequence on the simulated Panda at 1 kHz.

The one place that steps the simulator. One control step, top to bottom (SPEC.md):

    sense (q, q_dot, tau_j + noise; f_ext from the momentum observer + noise)
    -> pinocchio: J, M_C, C_C, f_g                                  (1)
    -> PQM vector s_t                                               (7)-(9)
    -> switching policy: is the current BO done?                    (10)-(13) / baseline / oracle
    -> blending weights                                             (14)-(19)
    -> each active BO's UFIC wrench                                 (3)-(5)
    -> f'_ctrl = sum w_BO f_ctrl,BO                                 (20)-(21)
    -> energy tank and valve                                        (25)-(26)
    -> tau = J^T rho f'_ctrl + g + null-space posture, clipped      (6), (27)
    -> MuJoCo step; MCAP log record

A run ends on success, on a failure with a distinct reason (premature transition, BO
timeout, controller fault, empty tank, process not complete), or on an exception / Ctrl-C;
in every case the MCAP log is closed with a last event saying how it ended.
"""

from __future__ import annotations

import math
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from blendctl import __version__
from blendctl import recipe as rc
from blendctl.control.blend import blend_alpha, blend_weights, blended_wrench, normalised_blend_time
from blendctl.control.bos import BOContext, reference
from blendctl.control.poses import quat_to_matrix
from blendctl.control.pqm import N_PQM, pqm_vector
from blendctl.control.tank import tank_step, valve
from blendctl.control.ufic import UficGains, joint_torques, ufic
from blendctl.dynamics import MomentumObserver, PandaDynamics
from blendctl.runlog import RunLogWriter
from blendctl.sim.robot import TORQUE_LIMITS_NM
from blendctl.sim.scene import World, build_world
from blendctl.state import F64, RobotState
from blendctl.switching import SwitchingPolicy, SwitchInput, make_policy
from blendctl.switching.oracle import true_end

READY_Q = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
"""Start configuration before the per-trial spread: the Panda's ready pose, tool pointing down."""
PREMATURE_GRACE_S = 0.25
"""A BO's true end event may follow its detected end by at most this much [s]."""

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class TrialSetup:
    """Per-trial uncertainty drawn from the seed (SPEC.md: same seed, identical run)."""

    seed: int
    fixture_offset_m: tuple[float, float, float]
    friction: float
    q_start: tuple[float, ...]

    @classmethod
    def draw(cls, recipe: rc.Recipe, seed: int) -> TrialSetup:
        """Draw the fixture offset (uniform in a disc), friction and start configuration."""
        rnd = recipe.simulation.randomisation
        rng = np.random.default_rng(seed)
        radius = rnd.fixture_offset_m * np.sqrt(rng.uniform())
        angle = rng.uniform(0.0, 2 * np.pi)
        friction = rng.uniform(*rnd.friction)
        spread = rng.uniform(-rnd.start_joint_spread_rad, rnd.start_joint_spread_rad, size=7)
        return cls(
            seed=seed,
            fixture_offset_m=(float(radius * np.cos(angle)), float(radius * np.sin(angle)), 0.0),
            friction=float(friction),
            q_start=tuple(float(v) for v in READY_Q + spread),
        )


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


def code_version() -> str:
    """Package version plus the git commit when run from a checkout."""
    try:
        commit = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=2,
            check=False,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{__version__}+{commit}" if commit else __version__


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

    Per step: joint-torque noise (7,) [Nm] and f_ext noise (6,) [N, Nm] with the recipe's
    standard deviations.
    """

    BLOCK = 1000

    def __init__(self, cfg: rc.Noise, rng: np.random.Generator) -> None:
        self._rng = rng
        self._scale = np.array(
            [cfg.joint_torque_nm] * 7 + [cfg.wrench_force_n] * 3 + [cfg.wrench_torque_nm] * 3
        )
        self._block = np.empty((0, 13))
        self._i = 0

    def next(self) -> tuple[F64, F64]:
        """(joint-torque noise (7,), wrench noise (6,)) for one step."""
        if self._i >= self._block.shape[0]:
            self._block = self._rng.standard_normal((self.BLOCK, 13)) * self._scale
            self._i = 0
        sample = self._block[self._i]
        self._i += 1
        return sample[:7], sample[7:]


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


class _RunEnded(Exception):  # noqa: N818 - control flow, not an error
    """Raised inside the loop to end the run with a reason."""

    def __init__(self, success: bool, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.success, self.reason, self.detail = success, reason, detail


def log_fields(n_bos: int) -> dict[str, int]:
    """Per-step record layout of the MCAP log (all float32)."""
    return {
        "pqm": N_PQM,  # s_t of (7)
        "wrench_cmd": 6,  # f'_ctrl of (20)
        "wrench_applied": 6,  # rho f'_ctrl of (27)
        "wrench_ext_est": 6,  # f_ext estimate (on the robot)
        "wrench_true": 6,  # simulator contact wrench on the tool (on the robot)
        "weights": n_bos,  # w_BO of (16)-(19)
        "active_bo": 1,
        "detector": 1,  # detector output (NaN for oracle / baseline)
        "tank": 2,  # E_tank [J], valve rho
        "q": 7,
        "tau": 7,  # commanded joint torque [Nm]
        "ref_position": 3,  # x_d of the current BO [m]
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

    def control(self, t_s: float, state: RobotState, dt_s: float) -> tuple[F64, F64]:
        """This BO's reference and UFIC wrench f_ctrl,BO of (3) at ``t_s``; returns (f_ctrl, x_d)."""
        assert self.ctx is not None  # invariant: start() ran first
        ref = reference(self.bo, t_s - self.start_t, self.ctx)
        out = ufic(state, ref, self.gains, self.force_integral, dt_s)
        self.force_integral = out.force_integral
        return out.wrench, ref.position


def _metadata(
    recipe: rc.Recipe,
    recipe_text: str,
    position: str,
    method: str,
    seed: int,
    world: World,
    goal: F64,
    feature: F64,
    setup: TrialSetup,
) -> dict[str, str]:
    return {
        "process": recipe.name,
        "position": position,
        "method": method,
        "seed": str(seed),
        "code_version": code_version(),
        "recipe_yaml": recipe_text,
        "bo_labels": ",".join(bo.label for bo in recipe.bos),
        "tool_mass_kg": repr(world.tool.mass_kg),
        "goal_position_m": ",".join(repr(float(v)) for v in goal),
        "true_feature_m": ",".join(repr(float(v)) for v in feature),
        "friction": repr(setup.friction),
        "dt_s": repr(recipe.simulation.dt_s),
    }


def run_trial(
    recipe: rc.Recipe,
    recipe_text: str,
    position: str,
    method: str,
    seed: int,
    log_path: Path,
    progress: Progress | None = None,
    policy: SwitchingPolicy | None = None,
) -> TrialResult:
    """Run one trial of ``recipe`` at ``position`` and log it to ``log_path``.

    Args:
        recipe: Validated recipe.
        recipe_text: Its YAML text (stored in the log's metadata).
        position: A, B or a training position of the recipe.
        method: Switching method name (oracle, baseline).
        seed: Seed of all per-trial randomness.
        log_path: MCAP file to write.
        progress: Called about every 0.1 simulated seconds with (t_s, current BO label).
        policy: A ready policy instance (default: ``make_policy(method)``).
    """
    policy = policy or make_policy(method)
    sim = recipe.simulation
    dt = sim.dt_s
    pose = recipe.positions.get(position)
    setup = TrialSetup.draw(recipe, seed)
    goal_position = np.asarray(pose.xyz_m, dtype=float)
    goal_rotation = quat_to_matrix(pose.quaternion_wxyz())
    true_feature = goal_position + np.asarray(setup.fixture_offset_m)

    tool_yaw = math.atan2(goal_rotation[1, 0], goal_rotation[0, 0])  # tool x axis about base z
    world = build_world(recipe.tool, recipe.fixture, true_feature, setup.friction, dt, tool_yaw)
    model, data, fixture = world.model, world.data, world.fixture
    tool_mass = world.tool.mass_kg
    dyn = PandaDynamics(world.urdf_xml)
    observer = MomentumObserver(sim.observer_gain_1_s, dt)
    noise = SensorNoise(sim.noise, np.random.default_rng([seed, 1]))
    torque_limits = np.asarray(TORQUE_LIMITS_NM)
    q_posture = np.asarray(setup.q_start)
    data.qpos[:7] = q_posture
    mujoco.mj_forward(model, data)

    slots = [_Slot(bo, _gains(bo.gains)) for bo in recipe.bos]
    n_bos = len(slots)
    fields = log_fields(n_bos)
    metadata = _metadata(
        recipe, recipe_text, position, method, seed, world, goal_position, true_feature, setup
    )
    blend = recipe.blending
    wrenches = np.zeros((n_bos, 6))
    one_hot = np.eye(n_bos)
    energy = tank_min = recipe.tank.initial_j
    rho = valve(energy)  # (26); from here on the valve comes with each tank step
    tau_applied = np.zeros(7)
    current = 0
    blend_start: float | None = None
    pending_check: tuple[int, float] | None = None  # (BO index, switch time) awaiting its true event
    finished_at: float | None = None  # when the last BO ended (post-roll from there)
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
                # --- sense: proprioception only ---------------------------------------------
                q = data.qpos[:7].copy()
                dq = data.qvel[:7].copy()
                noise_tau, wrench_noise = noise.next()
                tau_measured = tau_applied + noise_tau
                # --- pinocchio terms of (1) and the torque-based f_ext estimate ------------------
                terms = dyn.compute(q, dq)
                tau_ext = observer.update(terms[0], terms[2], terms[3], dq, tau_measured)
                state = dyn.snapshot(t, q, dq, tau_measured, terms, tau_ext, wrench_noise)
                # --- ground truth: for judging the run, never seen by the controller -------------
                wrench_true, normal_force = world.true_contact_wrench()
                truth = fixture.flags(model, data, normal_force)
                if normal_force > sim.max_contact_force_n:
                    raise _RunEnded(
                        False,
                        "controller_fault",
                        f"contact force {normal_force:.0f} N above the {sim.max_contact_force_n:.0f} N limit",
                    )
                # --- PQMs (7)-(9) ---------------------------------------------------------------
                pqm = pqm_vector(state, goal_position, tool_mass)
                if not math.isfinite(float(pqm.sum())):  # pose, twist, f_ext and tau_j derive from q, q_dot
                    raise _RunEnded(False, "controller_fault", "NaN in the robot state")
                # --- BO bookkeeping: start, timeout, late check of a detected end ------------------
                slot = slots[current]
                if slot.ctx is None:
                    slot.start(t, BOContext(state.position, state.rotation, goal_position, goal_rotation))
                    policy.bo_started(current, slot.bo)
                    log.event(t, "bo_start", index=current, bo=slot.bo.label, tank_j=energy)
                if finished_at is not None:  # post-roll after the last BO: judge the process at its end
                    if t - finished_at >= sim.post_roll_s:
                        if pending_check is not None:
                            idx = pending_check[0]
                            raise _RunEnded(
                                False,
                                "premature_transition",
                                f"BO {idx} ({slots[idx].bo.label}) ended before its true end",
                            )
                        if fixture.process_complete(truth):
                            raise _RunEnded(True, "success", "all BOs ended and the process is complete")
                        raise _RunEnded(
                            False, "process_not_complete", "all BOs ended but the goal is not met"
                        )
                elif t - slot.start_t > slot.bo.timeout_s:
                    raise _RunEnded(
                        False,
                        "bo_timeout",
                        f"BO {current} ({slot.bo.label}) did not end within {slot.bo.timeout_s:g} s",
                    )
                if pending_check is not None:
                    idx, t_switch = pending_check
                    if true_end(slots[idx].bo, truth) is not False:
                        pending_check = None
                    elif t - t_switch > PREMATURE_GRACE_S:
                        raise _RunEnded(
                            False,
                            "premature_transition",
                            f"BO {idx} ({slots[idx].bo.label}) ended at {t_switch:.3f} s, before its true end",  # noqa: E501
                        )
                # --- current BO: reference and UFIC wrench (3)-(5) ---------------------------------
                wrenches[current], ref_position = slot.control(t, state, dt)
                # --- switching: is the current BO done? --------------------------------------------
                if blend_start is None and finished_at is None:
                    inp = SwitchInput(
                        slot.bo,
                        t - slot.start_t,
                        state,
                        pqm,
                        goal_position,
                        goal_rotation,
                        truth,
                    )
                    if policy.done(inp, slot.ctx.start_position):  # type: ignore[union-attr]
                        bo_end_times.append(t)
                        log.event(t, "bo_end", index=current, bo=slot.bo.label, tank_j=energy)
                        if policy.name != "oracle" and true_end(slot.bo, truth) is False:
                            pending_check = (current, t)
                        if current == n_bos - 1:
                            finished_at = t  # the last BO keeps acting during the post-roll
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
                                current += 1
                                tank_marks.append(energy)
                                slot = nxt
                                policy.bo_started(current, slot.bo)
                                log.event(t, "bo_start", index=current, bo=slot.bo.label, tank_j=energy)
                                wrenches[current], ref_position = slot.control(t, state, dt)
                # --- blending (14)-(20): the next BO runs alongside the current one ------------------
                if blend_start is None:  # a single active BO: w = e_current and f' = f_ctrl,current
                    alpha = 0.0
                    weights = one_hot[current]
                    wrench_cmd = wrenches[current].copy()
                else:
                    alpha = blend_alpha(
                        normalised_blend_time(t, blend_start, blend.duration_s), blend.sharpness
                    )
                    wrenches[current + 1], _ = slots[current + 1].control(t, state, dt)
                    weights = blend_weights(n_bos, current, alpha)
                    wrench_cmd = blended_wrench(weights, wrenches)
                # --- energy tank (25)-(27) ------------------------------------------------------------
                rho_applied = rho  # the valve that gates this step's wrench, (27)
                if rho_applied == 0.0:
                    raise _RunEnded(False, "tank_empty", "energy tank empty: valve closed, safety stop")
                wrench_applied = rho_applied * wrench_cmd
                tank = tank_step(energy, state.twist, wrench_applied, dt, recipe.tank.cap_j)
                energy, rho = tank.energy_j, tank.valve
                tank_min = min(tank_min, energy)
                # --- joint torques (6) and the physics step -------------------------------------------
                tau = joint_torques(
                    state, wrench_applied, q_posture, sim.nullspace_stiffness_nm_rad, torque_limits
                )
                if not math.isfinite(float(tau.sum())):
                    raise _RunEnded(False, "controller_fault", "NaN in the commanded torques")
                record = (pqm, wrench_cmd, wrench_applied, state.wrench_ext, wrench_true, weights)
                scalars = (current, policy.detector_output(), energy, rho_applied)
                log.step(t, np.concatenate((*record, scalars, q, tau, ref_position)))  # float32 in the log
                data.ctrl[:7] = tau
                fixture.before_step(model, data)
                mujoco.mj_step(model, data)
                tau_applied = tau
                if blend_start is not None and alpha >= 1.0:
                    wrenches[current] = 0.0
                    current += 1
                    tank_marks.append(energy)
                    blend_start = None
                    log.event(t, "blend_end", bo=slots[current].bo.label)
                    policy.bo_started(current, slots[current].bo)
                if progress is not None and k % 100 == 0:
                    progress(t, slots[current].bo.label)
            raise _RunEnded(False, "bo_timeout", "the run exceeded the sum of the BO timeouts")
        except _RunEnded as end:
            loop_wall = time.perf_counter() - loop_start
            log.close(
                "success" if end.success else "failure",
                end.reason,
                detail=end.detail,
                duration_s=t,
                tank_min_j=float(tank_min),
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
                    float(b - a) for a, b in zip(tank_marks, [*tank_marks[1:], energy], strict=True)
                ],
                loop_wall_s=loop_wall,
            )
