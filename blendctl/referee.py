"""The referee: judges a run from the ground truth, beside the control loop, never inside it.

It ends a run when the part is damaged: the true net force the tool exerts on the fixture stays
above the recipe's limit for :data:`DAMAGE_HOLD_S` (``damage``, strict, which no recovery undoes;
NaN states and torques are the executor's ``controller_fault``), when
a BO ended by a non-oracle switch is not followed by its true end event within
:data:`PREMATURE_GRACE_S` (a premature transition), and after the post-roll it gives the
verdict: success when the fixture's goal is met, ``process_not_complete`` otherwise. A last BO
ended too early is not a premature transition: the process simply stops short (a screw that is
short when the threshold fires stays short), which the final verdict reports.
"""

from __future__ import annotations

import math

from blendctl import recipe as rc
from blendctl.sim.truth import GroundTruth
from blendctl.switching.oracle import true_end

PREMATURE_GRACE_S = 0.25
"""A BO's true end event may follow its detected end by at most this much [s]."""
DAMAGE_HOLD_S = 0.02
"""The net force on the part must stay above its limit this long to damage it [s].

A load breaks a part when the part carries it, not when the contact solver meets a one-step
overlap: with the contacts' solref time constant of 4 ms (:data:`~blendctl.sim.scene.CONTACT_SOLREF`)
a penetration transient decays within five time constants, 20 ms, so a force still above the
limit after 20 ms (21 control steps at 1 kHz) is a load the part bears. It is short beside the
0.1-0.3 s of the pushes and the 50 ms of a bump, so a sustained overload is not missed.
"""


class RunEnded(Exception):  # noqa: N818 - control flow, not an error
    """Raised to end the run with a verdict.

    Args:
        success: The paper's strict verdict: no premature transition, no failed BO, goal met.
        reason: ``success`` or the (first) failure's reason.
        detail: What happened, in words.
        completed: Whether the process was completed (goal met after the hold), recoveries
            allowed; defaults to ``success``.
    """

    def __init__(self, success: bool, reason: str, detail: str, completed: bool | None = None) -> None:
        super().__init__(detail)
        self.success, self.reason, self.detail = success, reason, detail
        self.completed = success if completed is None else completed


class Referee:
    """Watches the truth of one trial and decides how it ends.

    Args:
        truth: The world's truth port.
        bos: The recipe's BO sequence.
        max_contact_force_n: The part's limit on the true net force the tool exerts on it; held
            above it for :data:`DAMAGE_HOLD_S` the part is damaged [N].
    """

    def __init__(
        self, truth: GroundTruth, bos: list[rc.BO], max_contact_force_n: float, lenient: bool = False
    ) -> None:
        self._truth = truth
        self._bos = bos
        self._max_force = max_contact_force_n
        self._lenient = lenient
        self._above_since: float | None = None  # when the net force on the part went above the limit
        self._above_peak_n = 0.0
        self._pending: list[tuple[int, float]] = []  # (BO index, switch time) awaiting its true end
        self.strict_failures: list[tuple[str, str]] = []
        """(reason, detail) of each failure the run went on after (lenient: recovery on)."""
        self.true_end_s: dict[int, float] = {}
        """When each BO's true end event first happened while it was active [s]."""

    def check(self, t_s: float) -> None:
        """Per step, after :meth:`GroundTruth.update`; raises :class:`RunEnded` on a fault."""
        f = self._truth.fixture_force_n
        force = math.hypot(f[0], f[1], f[2])
        if force <= self._max_force:
            self._above_since = None
        elif self._above_since is None:
            self._above_since, self._above_peak_n = t_s, force
        else:
            self._above_peak_n = max(self._above_peak_n, force)
            held = t_s - self._above_since
            if held >= DAMAGE_HOLD_S - 1e-9:
                raise RunEnded(
                    False,
                    "damage",
                    f"net force on the part above the {self._max_force:.0f} N limit for "
                    f"{held * 1000:.0f} ms from {self._above_since:.3f} s (peak {self._above_peak_n:.0f} N)",
                )
        if not self._pending:
            return
        for idx, t_switch in list(self._pending):
            if true_end(self._bos[idx], self._truth.flags) is not False:
                self._pending.remove((idx, t_switch))
            elif t_s - t_switch > PREMATURE_GRACE_S:
                detail = f"BO {idx} ({self._bos[idx].label}) ended at {t_switch:.3f} s, before its true end"
                if not self._lenient:
                    raise RunEnded(False, "premature_transition", detail)
                self._pending.remove((idx, t_switch))  # noted; the run goes on (recovery is on)
                self.strict_failures.append(("premature_transition", detail))

    def new_true_ends(self, active: tuple[int, ...], t_s: float) -> list[int]:
        """BOs whose true end event happens for the first time at ``t_s`` (for the log).

        Watched: the ``active`` BOs and those ended by the switch before their true end (still
        pending), so the log holds every true end a detector's fire time can be measured against.
        """
        watched = (*active, *(p[0] for p in self._pending)) if self._pending else active
        flags, seen = self._truth.flags, []
        for index in watched:
            if index not in self.true_end_s and true_end(self._bos[index], flags):
                self.true_end_s[index] = t_s
                seen.append(index)
        return seen

    def bo_ended(self, index: int, t_s: float) -> None:
        """BO ``index`` was just ended by the switching policy."""
        if index < len(self._bos) - 1 and true_end(self._bos[index], self._truth.flags) is False:
            self._pending.append((index, t_s))

    def bo_failed(self, reason: str, detail: str) -> None:
        """A BO failed (timeout, no progress) and the run goes on with a recovery."""
        self.strict_failures.append((reason, detail))

    def ended(self, end: RunEnded) -> RunEnded:
        """How the run ends when ``end`` stops it: an earlier noted failure stays the strict reason,
        except damage, which is always the reason (a broken part, whatever went before)."""
        if end.success or not self.strict_failures or end.reason in (self.strict_failures[0][0], "damage"):
            return end
        reason, detail = self.strict_failures[0]
        return RunEnded(False, reason, f"{detail}; then {end.detail}", completed=False)

    def verdict(self) -> RunEnded:
        """How the run ends after the post-roll: the strict verdict, and whether it was completed."""
        complete = self._truth.process_complete()
        if self._pending:
            idx = self._pending[0][0]
            detail = f"BO {idx} ({self._bos[idx].label}) ended before its true end"
            return RunEnded(False, "premature_transition", detail, completed=self._lenient and complete)
        if self.strict_failures:
            reason, detail = self.strict_failures[0]
            done = "completed after recovery" if complete else "not completed"
            return RunEnded(False, reason, f"{detail}; {done}", completed=complete)
        if complete:
            return RunEnded(True, "success", "all BOs ended and the process is complete")
        return RunEnded(False, "process_not_complete", "all BOs ended but the goal is not met")
