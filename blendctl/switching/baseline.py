"""The paper's baseline (Sec. III.B.4): position thresholds, hard switch, no blending."""

from __future__ import annotations

import numpy as np

from blendctl import recipe as rc
from blendctl.state import F64
from blendctl.switching.base import SwitchingPolicy, SwitchInput, bo_final_target, condition_cause
from blendctl.vocabulary import EndCause, Method

AXES: dict[str, list[int]] = {"x": [0], "y": [1], "z": [2], "xy": [0, 1], "xyz": [0, 1, 2]}


def threshold_crossed(th: rc.PositionThreshold, position: F64, origin: F64) -> bool:
    """Whether the tool tip has crossed the position threshold ``th``."""
    rel = (position - origin)[AXES[th.axis]]
    value = float(rel[0]) if len(rel) == 1 else float(np.linalg.norm(rel))
    return value < th.value_m if th.op == "below" else value > th.value_m


class BaselinePolicy(SwitchingPolicy):
    """Switch when the BO's position threshold is crossed; recipe condition for BOs without one."""

    name = Method.BASELINE
    blends = False

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        """Position threshold of the recipe, else the recipe condition."""
        th = inp.bo.termination.baseline
        if th is None:
            return condition_cause(inp, start_position)
        target = bo_final_target(inp.bo, inp.goal_position, start_position)
        origin = inp.goal_position if th.relative_to == "position" else target
        return EndCause.THRESHOLD if threshold_crossed(th, inp.state.position, origin) else None
