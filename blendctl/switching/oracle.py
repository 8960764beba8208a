"""Ground-truth switching: a BO ends when the simulator says its true end event happened."""

from __future__ import annotations

import numpy as np

from blendctl import recipe as rc
from blendctl.sim.truth import GroundTruth
from blendctl.state import F64
from blendctl.switching.base import SwitchingPolicy, SwitchInput, condition_cause
from blendctl.vocabulary import TRUE_END_FLAG, EndCause, Method


def true_end(bo: rc.BO, truth: dict[str, bool]) -> bool | None:
    """Whether the BO's true end event holds now (None when the ground truth has no such flag)."""
    flag = TRUE_END_FLAG.get(bo.kind)
    return None if flag is None else truth.get(flag)  # a plain bool (Fixture.flags), else None


class OraclePolicy(SwitchingPolicy):
    """Switch on the true end events of the simulator (recipe condition where there is none).

    Args:
        truth: The world's truth port (the only policy that is handed one).
    """

    name = Method.ORACLE

    def __init__(self, truth: GroundTruth) -> None:
        self._truth = truth

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        """True end event, else the recipe condition."""
        event = true_end(inp.bo, self._truth.flags)
        if event is not None:
            return EndCause.TRUE_END if event else None
        return condition_cause(inp, start_position)


class DelayedOraclePolicy(OraclePolicy):
    """The recorder's switch (Sec. III.A): each BO runs on for a random hold after its true end.

    Windows recorded after a BO's end then show what a deployed detector sees, the same BO
    still running with its goal met, not the next BO's motion. BOs without a true end event
    (move-to-pose) end on their recipe condition at once.

    Args:
        truth: The world's truth port.
        rng: Draws each BO's hold.
        hold_s: Range of the hold after the true end [s].
    """

    name = Method.DELAYED_ORACLE

    def __init__(self, truth: GroundTruth, rng: np.random.Generator, hold_s: tuple[float, float]) -> None:
        super().__init__(truth)
        self._rng, self._hold_range = rng, hold_s
        self._seen_at: float | None = None
        self._hold = 0.0

    def bo_started(self, index: int, bo: rc.BO) -> None:
        """A new BO: draw its hold."""
        self._seen_at = None
        self._hold = float(self._rng.uniform(*self._hold_range))

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        """The true end happened at least the hold ago (recipe condition where there is none)."""
        if TRUE_END_FLAG.get(inp.bo.kind) is None:
            return super().done(inp, start_position)
        if self._seen_at is None and super().done(inp, start_position):
            self._seen_at = inp.t_in_bo_s
        held = self._seen_at is not None and inp.t_in_bo_s - self._seen_at >= self._hold
        return EndCause.TRUE_END if held else None
