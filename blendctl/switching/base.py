"""The interface between the executor and a switching policy."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from pathlib import Path
from typing import NamedTuple

import numpy as np

from blendctl import recipe as rc
from blendctl.control.poses import orientation_error
from blendctl.state import F64, RobotState
from blendctl.vocabulary import EndCause, Method


class SwitchInput(NamedTuple):
    """Everything a policy may look at for the current BO at one step: what a real robot has.

    No ground truth here: the oracle receives the world's truth through its own port.
    """

    bo: rc.BO
    """The current BO."""
    t_in_bo_s: float
    """Time since the BO started [s]."""
    state: RobotState
    """Proprioceptive snapshot."""
    pqm: F64
    """s_t of (7) (32,)."""
    goal_position: F64
    """Believed execution position (3,) [m]."""
    goal_rotation: F64
    """Tool orientation at the execution position (3, 3)."""


def condition_met(
    cond: rc.PoseReached | rc.RisenAbove | rc.Settled, inp: SwitchInput, final_target: F64
) -> bool:
    """Evaluate a recipe condition from proprioception (BOs without a Table II model)."""
    state = inp.state
    speed = math.hypot(*state.twist[:3].tolist())
    if isinstance(cond, rc.PoseReached):
        error = (state.position - final_target).tolist()
        if cond.tolerance_z_m is None:
            close = math.hypot(*error) < cond.tolerance_m
        else:
            close = math.hypot(error[0], error[1]) < cond.tolerance_m and abs(error[2]) < cond.tolerance_z_m
        return (
            close
            and math.hypot(*orientation_error(inp.goal_rotation, state.rotation).tolist())
            < cond.tolerance_rad
            and speed < cond.max_speed_m_s
        )
    if isinstance(cond, rc.RisenAbove):
        return float(state.position[2] - inp.goal_position[2]) > cond.height_m
    return inp.t_in_bo_s >= cond.duration_s and speed < cond.max_speed_m_s


def condition_cause(inp: SwitchInput, start_position: F64) -> EndCause | None:
    """The BO's recipe condition as an end: its :class:`EndCause` when declared and met, else None."""
    cond = inp.bo.termination.condition
    if cond is None:
        return None
    target = bo_final_target(inp.bo, inp.goal_position, start_position)
    return EndCause(cond.kind) if condition_met(cond, inp, target) else None


def missing_models(recipe: rc.Recipe, models_dir: Path) -> list[str]:
    """Table II models the recipe needs that ``models_dir`` lacks (no ``NAME.safetensors``)."""
    names = {bo.termination.learned.model for bo in recipe.bos if bo.termination.learned is not None}
    return sorted(n for n in names if not (models_dir / f"{n}.safetensors").is_file())


def bo_final_target(bo: rc.BO, goal_position: F64, start_position: F64) -> F64:
    """Where a BO's reference ends up (used by the pose-reached condition)."""
    if isinstance(bo, rc.MoveToPose):
        return goal_position + np.asarray(bo.offset_m)
    return start_position


class SwitchingPolicy(ABC):
    """Decides, once per control step, whether the current BO is done."""

    name: Method
    blends: bool = True
    """Whether transitions are blended (14)-(19); the baseline switches hard."""

    def bo_started(self, index: int, bo: rc.BO) -> None:  # noqa: B027 - optional hook
        """A new BO became current (reset per-BO state such as moving averages)."""

    def observe(self, pqm: F64) -> None:  # noqa: B027 - optional hook
        """This step's PQM vector s_t (called every control step, blends included)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """The run ended (release threads or other resources)."""

    @abstractmethod
    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        """What ends the current BO at this step (the ``cause`` of its ``bo_end``); None while it goes on."""

    def detector_output(self) -> tuple[float, float]:
        """Latest detector output and its moving average, for the log (NaN when there is none)."""
        return math.nan, math.nan

    def model_files(self) -> tuple[Path, ...]:
        """The model files the policy loaded, for the log's provenance (none: it learned nothing)."""
        return ()
