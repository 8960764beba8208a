"""The BO sequencer: which BOs act, with what weight, and what they command, step by step.

It owns what the executor's loop used to carry in loose locals: the BO slots (each BO's start,
context and force integral), the current BO, the blend into the next one (14)-(20), the
post-roll hold after the last BO, and the BO-level bookkeeping (end times, tank marks).

Per control step the loop calls :meth:`BOSequencer.step` once, between the PQMs and the
torques. It starts the current BO when it begins, asks the switching policy whether the BO is
done, starts the next BO as a blend or a hard switch (one code path for both), and returns a
:class:`Command`: the weights, the commanded wrench f'_ctrl, the force target, the reference
and the events to log. After the physics step, :meth:`BOSequencer.end_step` completes a
blend whose weight reached 1.

With ``simulation.reflex`` on it also runs the robot's collision reflex on the sensed f_ext
(:mod:`blendctl.control.reflex`): tripped, no BO acts while the robot stands on its joint
brakes for ``hold_s`` (the executor applies them: :attr:`BOSequencer.stop`); then the current
BO fails with reason ``reflex`` and its ``recover`` applies.

Pure: it reads the robot snapshot and never touches MuJoCo, so it is tested on hand-made
states (``tests/test_sequencer.py``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from blendctl import recipe as rc
from blendctl.control.blend import blend_alpha, blend_weights, blended_wrench, normalised_blend_time
from blendctl.control.bos import BOContext, reference
from blendctl.control.reflex import CollisionReflex
from blendctl.control.ufic import (
    Reference,
    UficGains,
    descent_integral_limits,
    pose_integral_limits,
    ufic,
    ufic_into,
)
from blendctl.referee import RunEnded
from blendctl.runlog import Event
from blendctl.state import F64, RobotState
from blendctl.switching.base import SwitchInput
from blendctl.vocabulary import EndCause, EventKind

__all__ = ["BOSequencer", "Command", "Event", "Hold", "Slot", "Switcher", "gains_of"]


class Switcher(Protocol):
    """What the sequencer needs of a switching policy (:class:`~blendctl.switching.SwitchingPolicy`)."""

    @property
    def blends(self) -> bool:
        """Whether a BO end starts a sigmoid blend (True) or a hard switch (False)."""
        ...

    def bo_started(self, index: int, bo: rc.BO) -> None:
        """A new BO became current."""
        ...

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        """What ends the current BO at this step; None while it goes on."""
        ...


class Command(NamedTuple):
    """What the BOs command at one step, before the valve and the torque mapping."""

    weights: F64
    """w_BO of (16)-(19) (n_bos,); all zero in the post-roll hold and in a reflex stop."""
    wrench: F64
    """f'_ctrl of (20) (6,) [N, Nm]."""
    wrench_target: F64
    """f_d blended like f'_ctrl (6,) [N, Nm]; zero in the post-roll hold and in a reflex stop."""
    reference: Reference
    """x_d of the current BO (of the hold in the post-roll and in a reflex stop)."""
    active_bo: int
    """Index of the current BO (the stopped one in a reflex stop); n_bos in the post-roll hold."""
    alpha: float
    """Blend parameter of (15) [-]; 0 outside a blend."""
    events: tuple[Event, ...]
    """Events of this step, in the order they happened."""


def gains_of(
    g: rc.Gains, condition: rc.Condition | None = None, approach: rc.Condition | None = None
) -> UficGains:
    """The UFIC gains of (4)-(5) as arrays, from a recipe's ``gains``; a BO that ends on reaching a
    pose (``condition``) gets its force integral bounded to keep that pose reachable
    (:func:`~blendctl.control.ufic.pose_integral_limits`: the move-to-pose windup), and an
    establish contact after one (``approach``, that move's condition) its sideways integral
    bounded to keep the landing within the approach's tolerance of its line
    (:func:`~blendctl.control.ufic.descent_integral_limits`: the descent's windup under a push)."""
    stiffness = np.asarray(g.stiffness, dtype=float)
    limits = None
    if isinstance(condition, rc.PoseReached):
        limits = pose_integral_limits(
            stiffness, condition.tolerance_m, condition.tolerance_rad, condition.tolerance_z_m
        )
    elif isinstance(approach, rc.PoseReached):
        limits = descent_integral_limits(stiffness, approach.tolerance_m)
    return UficGains(
        stiffness=np.asarray(g.stiffness, dtype=float),
        damping=None if g.damping == "critical" else np.asarray(g.damping, dtype=float),
        damping_ratio=g.damping_ratio,
        min_damping=np.asarray(g.min_damping, dtype=float),
        force_p=g.force_p,
        force_i=g.force_i,
        integral_limit=g.force_integral_limit,
        axis_limits=limits,
    )


def _approach(bos: Sequence[rc.BO], index: int) -> rc.Condition | None:
    """The condition of the move-to-pose that BO ``index`` descends from, when it is an
    establish contact right after one (:func:`gains_of`); else None."""
    if index == 0 or not isinstance(bos[index], rc.EstablishContact):
        return None
    before = bos[index - 1]
    return before.termination.condition if isinstance(before, rc.MoveToPose) else None


@dataclass
class Slot:
    """Run-time state of one BO of the sequence."""

    bo: rc.BO
    gains: UficGains
    start_t: float = -1.0
    """When the BO began (became current, or the target of a blend) [s]; -1 before."""
    ctx: BOContext | None = None
    force_integral: F64 = field(default_factory=lambda: np.zeros(6))
    """Integral of the force error of (5) (6,) [N s, Nm s]; advanced in place every step."""
    parts: F64 = field(default_factory=lambda: np.zeros((3, 6)))
    """f_ctrl, f_imp and f_frc of (3)-(5) at the last step (3, 6); overwritten every step."""

    def start(self, t_s: float, ctx: BOContext) -> None:
        """The BO begins (becomes current, or the target of a blend), afresh after a recovery."""
        self.start_t, self.ctx = t_s, ctx
        self.force_integral = np.zeros(6)

    def control(self, t_s: float, state: RobotState, dt_s: float) -> tuple[F64, Reference]:
        """This BO's UFIC wrench f_ctrl,BO of (3) at ``t_s`` and the reference it tracks.

        The wrench is a row of :attr:`parts`, valid until the next call: copy it to keep it.
        """
        assert self.ctx is not None  # invariant: start() ran first
        ref = reference(self.bo, t_s - self.start_t, self.ctx)
        ufic_into(state, ref, self.gains, self.force_integral, dt_s, self.parts)
        return self.parts[0], ref


def _at_rest(state: RobotState) -> Reference:
    """The reference of a tool held where it is: ``state``'s pose, no twist, no force target."""
    zero = np.zeros(6)
    return Reference(state.position.copy(), state.rotation.copy(), zero, zero, zero)


class Hold:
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
        self.ref = _at_rest(state)
        self._integral = np.zeros(6)

    def control(self, state: RobotState, dt_s: float) -> F64:
        """f_imp of (4) around the held pose (6,) [N, Nm]."""
        return ufic(state, self.ref, self.gains, self._integral, dt_s).wrench


class BOSequencer:
    """Runs a recipe's BOs in order, blending or hard-switching from one to the next.

    A BO fails on its timeout, or when it declares ``no_progress`` and the tool stops going down.
    With recovery on and a ``recover`` declared for that failure, the sequencer goes back to the
    named earlier BO (blended or hard-switched like any transition), which starts again from where
    the tool is; otherwise the failure ends the run.

    Args:
        bos: The recipe's BO sequence (at least one).
        blending: T_blend and l of (14)-(15).
        policy: Decides when the current BO is done; told when a BO becomes current.
        goal_position: Believed execution position x_goal (3,) [m].
        goal_rotation: Tool orientation at the execution position (3, 3).
        hold_stiffness: K_C of the post-roll hold (6,) [N/m, Nm/rad].
        post_roll_s: How long the hold lasts after the last BO ends [s].
        dt_s: Control period [s].
        recovery: Whether the BOs' declared recoveries are used.
        reflex: The robot's collision reflex on the sensed f_ext (``simulation.reflex``); None: off.
            Tripped, no task wrench is commanded and the executor brakes the joints for
            ``hold_s``, then the current BO fails with reason ``reflex``: its ``recover`` applies
            whatever its ``when`` (the cell's automatic error recovery), else the run ends.
    """

    def __init__(
        self,
        bos: Sequence[rc.BO],
        blending: rc.Blending,
        policy: Switcher,
        goal_position: F64,
        goal_rotation: F64,
        hold_stiffness: F64,
        post_roll_s: float,
        dt_s: float,
        recovery: bool = True,
        reflex: rc.Reflex | None = None,
    ) -> None:
        if not bos:
            raise ValueError("a BO sequence needs at least one BO")
        self.slots = [
            Slot(bo, gains_of(bo.gains, bo.termination.condition, _approach(bos, i)))
            for i, bo in enumerate(bos)
        ]
        self.n_bos = len(self.slots)
        self._labels = [bo.label for bo in bos]
        self._blending = blending
        self._policy = policy
        self._goal = (goal_position, goal_rotation)
        self._hold_stiffness = hold_stiffness
        self._post_roll_s = post_roll_s
        self._dt = dt_s
        self._recovery = recovery
        self._reflex = (
            None
            if reflex is None
            else CollisionReflex(reflex.force_n, reflex.torque_nm, reflex.filter_s, dt_s)
        )
        self._reflex_hold_s = 0.0 if reflex is None else reflex.hold_s
        self._stop_detail = ""
        self._wrenches = np.zeros((self.n_bos, 6))  # f_ctrl of each active BO; other rows zero
        self._targets = np.zeros((self.n_bos, 6))  # f_d of each active BO; other rows zero
        self._one_hot = np.eye(self.n_bos)
        self._no_weights = np.zeros(self.n_bos)
        self._ref: Reference | None = None  # x_d of the current BO at this step
        self._heights: deque[float] = deque()  # tool-tip heights of the current BO, for no_progress
        self.current = 0
        """Index of the current BO (the source of a blend)."""
        self.target = 1
        """Index of the BO the next transition goes to (the destination of a blend)."""
        self.blend_start_s: float | None = None
        """When the running blend began [s]; None outside a blend."""
        self.recovering = False
        """Whether the running transition is a recovery (back to an earlier BO)."""
        self.hold: Hold | None = None
        """The post-roll hold, from when the last BO ended."""
        self.stop: Reference | None = None
        """The reflex stop, from when the reflex tripped until the error recovery runs: the pose it
        tripped at; the executor brakes the joints meanwhile, no wrench is commanded."""
        self.stopped_at_s: float | None = None
        """When the reflex tripped [s]; None outside a reflex stop."""
        self.finished_at_s: float | None = None
        """When the last BO ended [s] (the process's completion time)."""
        self.bo_end_times_s: list[float] = []
        """When each BO ended, in order [s]."""
        self.tank_marks_j: list[float] = []
        """Tank level each time a BO became current, and when the last one ended [J]."""
        self.tries = [0] * self.n_bos
        """Recoveries made from each BO so far [-]."""

    @property
    def active(self) -> tuple[int, ...]:
        """Indices of the BOs that act now: the current one, and the target during a blend."""
        return (self.current, self.target) if self.blend_start_s is not None else (self.current,)

    @property
    def phase(self) -> str:
        """The current BO's label, or ``hold`` in the post-roll."""
        return "hold" if self.hold is not None else self._labels[self.current]

    @property
    def recoveries(self) -> int:
        """Recoveries made in this run [-]."""
        return sum(self.tries)

    def post_roll_over(self, t_s: float) -> bool:
        """Whether the post-roll hold after the last BO has lasted ``post_roll_s``."""
        return self.finished_at_s is not None and t_s - self.finished_at_s >= self._post_roll_s

    def step(self, t_s: float, state: RobotState, pqm: F64, tank_j: float) -> Command:
        """Advance one control step: start, failure and recovery, switching, blending, f'_ctrl of (20).

        Args:
            t_s: Time of the step [s].
            state: The robot's snapshot at ``t_s``.
            pqm: s_t of (7) (32,), for the switching policy.
            tank_j: E_tank before this step's update [J] (written into the events).

        Raises:
            RunEnded: The current BO failed (timeout, no progress, reflex) and is not recovered.
        """
        events: list[Event] = []
        slot = self.slots[self.current]
        if slot.ctx is None:  # only the first BO: every later one starts when its predecessor ends
            self._begin_first(t_s, state, tank_j, events)
        if self._reflex is not None and self.hold is None:
            self._watch_reflex(t_s, state, tank_j, events)
            if self.stop is not None:  # stopped on the brakes: no BO acts, nothing is switched
                return Command(
                    self._no_weights,
                    self.stop.wrench,
                    self.stop.wrench,
                    self.stop,
                    self.current,
                    0.0,
                    tuple(events),
                )
        if self.finished_at_s is None and not self.recovering:
            failure = self._failure(t_s, state)
            if failure is not None:
                self._fail(t_s, state, tank_j, events, *failure)
        if self.hold is None:
            self._control_current(t_s, state)
            if self.blend_start_s is None:
                self._switch(t_s, state, pqm, tank_j, events)
        return self._command(t_s, state, events)

    def end_step(self, t_s: float, tank_j: float) -> tuple[Event, ...]:
        """After the physics step: a blend whose weight reached 1 ends; its target is current.

        Args:
            t_s: Time of the step just simulated [s].
            tank_j: E_tank after this step's update [J].
        """
        if self.blend_start_s is None or self._alpha(t_s) < 1.0:
            return ()
        return (self._complete_blend(tank_j),)

    # --- the pieces of a step ----------------------------------------------------------------

    def _complete_blend(self, tank_j: float) -> Event:
        """The running blend is over: its target is current alone."""
        self.blend_start_s = None
        self.recovering = False
        self._retire_current()
        self.tank_marks_j.append(tank_j)
        event = Event(EventKind.BLEND_END, {"bo": self._labels[self.current]})
        self._policy.bo_started(self.current, self.slots[self.current].bo)
        return event

    def _watch_reflex(self, t_s: float, state: RobotState, tank_j: float, events: list[Event]) -> None:
        """The collision reflex on the sensed f_ext: trip into a stop, or end a stop held ``hold_s``
        with the error recovery (the current BO fails with reason ``reflex``).

        Raises:
            RunEnded: The stop is over and no recovery applies (off, none declared, tries used up).
        """
        assert self._reflex is not None
        trip = self._reflex.update(state.wrench_ext)  # filtered every step, stopped or not
        if self.stop is not None:
            if self.stopped_at_s is not None and t_s - self.stopped_at_s >= self._reflex_hold_s - 1e-9:
                self.stop, self.stopped_at_s = None, None
                self._fail(t_s, state, tank_j, events, str(EventKind.REFLEX), self._stop_detail)
            return
        if trip is None:
            return
        if self.blend_start_s is not None:  # a blend is cut short: its target is the BO that stops
            events.append(self._complete_blend(tank_j))
        self.stop, self.stopped_at_s = _at_rest(state), t_s  # on the brakes: no motion, no task wrench
        bo = self._labels[self.current]
        unit = "N" if trip.axis.startswith("f") else "Nm"
        self._stop_detail = (
            f"BO {self.current} ({bo}): collision reflex, filtered f_ext {trip.axis} = "
            f"{trip.value:.1f} {unit} beyond the {trip.threshold:g} {unit} threshold at {t_s:.3f} s"
        )
        data = {
            "axis": trip.axis,
            "value": trip.value,
            "threshold": trip.threshold,
            "index": self.current,
            "bo": bo,
            "hold_s": self._reflex_hold_s,
        }
        events.append(Event(EventKind.REFLEX, data))

    def _context(self, state: RobotState, dst: int | None = None) -> BOContext:
        """Where BO ``dst`` starts from; a recovery into a move-to-pose first rises to its target's
        height (``retreat_m``, :func:`~blendctl.control.bos.move_to_pose`)."""
        bo = None if dst is None else self.slots[dst].bo
        if self.recovering and isinstance(bo, rc.MoveToPose):
            rise = float(self._goal[0][2]) + bo.offset_m[2] - float(state.position[2])
            return BOContext(state.position, state.rotation, *self._goal, retreat_m=max(0.0, rise))
        return BOContext(state.position, state.rotation, *self._goal)

    def _begin_first(self, t_s: float, state: RobotState, tank_j: float, events: list[Event]) -> None:
        """The first BO starts: it is current from this step on."""
        slot = self.slots[self.current]
        slot.start(t_s, self._context(state))
        self.tank_marks_j.append(tank_j)
        self._policy.bo_started(self.current, slot.bo)
        events.append(
            Event(EventKind.BO_START, {"index": self.current, "bo": slot.bo.label, "tank_j": tank_j})
        )

    def _control_current(self, t_s: float, state: RobotState) -> None:
        """The current BO's reference and UFIC wrench (3)-(5)."""
        self._wrenches[self.current], self._ref = self.slots[self.current].control(t_s, state, self._dt)
        self._targets[self.current] = self._ref.wrench

    def _failure(self, t_s: float, state: RobotState) -> tuple[str, str] | None:
        """(reason, detail) when the current BO has failed at this step, from the robot's own state."""
        slot = self.slots[self.current]
        bo = slot.bo
        if t_s - slot.start_t > bo.timeout_s:
            return "bo_timeout", f"BO {self.current} ({bo.label}) did not end within {bo.timeout_s:g} s"
        cfg = bo.no_progress
        # no_progress belongs to recovery: off, a BO fails on its timeout alone, as in the paper
        if cfg is None or not self._recovery or self.blend_start_s is not None:
            return None
        # no_progress: the tip height over the last window_s, counted once the force ramp is over
        heights = self._heights
        heights.append(float(state.position[2]))
        n = round(cfg.window_s / self._dt) + 1
        if len(heights) > n:
            heights.popleft()
        ramp_s = float(getattr(bo, "force_ramp_s", 0.0))
        if len(heights) < n or t_s - slot.start_t < ramp_s + cfg.window_s:
            return None
        if heights[0] - heights[-1] >= cfg.min_depth_m:
            return None
        return "no_progress", (
            f"BO {self.current} ({bo.label}) went less than {cfg.min_depth_m * 1e3:g} mm down in "
            f"{cfg.window_s:g} s at full force"
        )

    def _fail(
        self, t_s: float, state: RobotState, tank_j: float, events: list[Event], reason: str, detail: str
    ) -> None:
        """Recover from the current BO's failure, or end the run.

        Raises:
            RunEnded: No recovery is declared for ``reason``, recovery is off, or its tries are used up.
        """
        cur = self.current
        rec = self.slots[cur].bo.recover
        trigger = "timeout" if reason == "bo_timeout" else reason
        # a reflex is the robot's own error: the cell's error recovery runs whatever ``when`` lists
        applies = rec is not None and (reason == EventKind.REFLEX or trigger in rec.when)
        if not self._recovery or rec is None or not applies:
            raise RunEnded(False, reason, detail)
        if self.tries[cur] >= rec.max_tries:
            raise RunEnded(False, reason, f"{detail}; {rec.max_tries} recoveries to {rec.back_to} used up")
        self.tries[cur] += 1
        dst = self._labels.index(rec.back_to)
        events.append(
            Event(
                EventKind.RECOVERY,
                {
                    "reason": reason,
                    "detail": detail,
                    "src": cur,
                    "from_bo": self._labels[cur],
                    "dst": dst,
                    "to_bo": rec.back_to,
                    "try": self.tries[cur],
                    "max_tries": rec.max_tries,
                },
            )
        )
        self.recovering = True
        self._start_next(t_s, state, tank_j, events, dst)

    def _switch(self, t_s: float, state: RobotState, pqm: F64, tank_j: float, events: list[Event]) -> None:
        """Ask the policy whether the current BO is done; if so, end it and start what follows."""
        slot = self.slots[self.current]
        assert slot.ctx is not None  # invariant: the current BO has started
        inp = SwitchInput(slot.bo, t_s - slot.start_t, state, pqm, *self._goal)
        cause = self._policy.done(inp, slot.ctx.start_position)
        if cause is None:
            return
        self.bo_end_times_s.append(t_s)
        end = {"index": self.current, "bo": slot.bo.label, "tank_j": tank_j, "cause": str(cause)}
        events.append(Event(EventKind.BO_END, end))
        if self.current == self.n_bos - 1:  # the process is finished: hold from this step on
            self.finished_at_s = t_s
            self.hold = Hold(self._hold_stiffness, state)
            self.tank_marks_j.append(tank_j)
            events.append(Event(EventKind.PROCESS_END, {"post_roll_s": self._post_roll_s}))
            return
        self._start_next(t_s, state, tank_j, events, self.current + 1)

    def _start_next(
        self, t_s: float, state: RobotState, tank_j: float, events: list[Event], dst: int
    ) -> None:
        """BO ``dst`` starts from where the tool is: a blend into it, or a hard switch to it now."""
        self.target = dst
        self.slots[dst].start(t_s, self._context(state, dst))
        if self._policy.blends:
            self.blend_start_s = t_s
            events.append(Event(EventKind.BLEND_START, {"src": self.current, "dst": dst}))
            return
        # hard switch: the next BO takes over at this very step
        self.recovering = False
        self._retire_current()
        self.tank_marks_j.append(tank_j)
        nxt = self.slots[self.current]
        self._policy.bo_started(self.current, nxt.bo)
        events.append(
            Event(EventKind.BO_START, {"index": self.current, "bo": nxt.bo.label, "tank_j": tank_j})
        )
        self._control_current(t_s, state)

    def _retire_current(self) -> None:
        """The current BO stops acting; the transition's target becomes current."""
        self._wrenches[self.current] = 0.0
        self._targets[self.current] = 0.0
        self.current = self.target
        self.target = self.current + 1
        self._heights.clear()

    def _alpha(self, t_s: float) -> float:
        assert self.blend_start_s is not None
        return blend_alpha(
            normalised_blend_time(t_s, self.blend_start_s, self._blending.duration_s),
            self._blending.sharpness,
        )

    def _command(self, t_s: float, state: RobotState, events: list[Event]) -> Command:
        """Weights and f'_ctrl of (14)-(20) from the BOs that act now."""
        ref = self._ref
        if self.hold is not None:  # post-roll: the hold alone, no BO acts
            wrench = self.hold.control(state, self._dt)
            return Command(
                self._no_weights, wrench, self.hold.ref.wrench, self.hold.ref, self.n_bos, 0.0, tuple(events)
            )
        assert ref is not None  # invariant: _control_current ran at this step
        if self.blend_start_s is None:  # a single active BO: w = e_current and f' = f_ctrl,current
            cur = self.current
            return Command(
                self._one_hot[cur],
                self._wrenches[cur].copy(),
                self._targets[cur].copy(),
                ref,
                cur,
                0.0,
                tuple(events),
            )
        alpha = self._alpha(t_s)
        nxt = self.target
        self._wrenches[nxt], ref_next = self.slots[nxt].control(t_s, state, self._dt)
        self._targets[nxt] = ref_next.wrench
        weights = blend_weights(self.n_bos, self.current, alpha, nxt)
        return Command(
            weights,
            blended_wrench(weights, self._wrenches),
            blended_wrench(weights, self._targets),
            ref,
            self.current,
            alpha,
            tuple(events),
        )
