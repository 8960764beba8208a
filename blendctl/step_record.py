"""The per-step record of the run log, defined once: its fields, their order and sizes.

:class:`StepRecord` is one control step as ``/step`` stores it (float32). The log's field
layout (:func:`step_fields`) and the offsets at which the loop writes its row in one compiled
call (:func:`step_starts`, :func:`~blendctl.control.kernels.step_row`) both come from this one
declaration. The kernel takes the fields as arguments in this order; ``tests/test_kernels.py``
holds its row to ``np.concatenate(record)``.
"""

from __future__ import annotations

from typing import Annotated, NamedTuple, get_type_hints

import numpy as np

from blendctl.state import F64
from blendctl.vocabulary import N_PQM

PER_BO = -1
"""Size marker: one value per BO of the recipe."""


class StepRecord(NamedTuple):
    """One control step of the run log; ``Annotated`` sizes give the layout (``PER_BO``: n_bos)."""

    pqm: Annotated[F64, N_PQM]
    """s_t of (7) (32,)."""
    wrench_cmd: Annotated[F64, 6]
    """f'_ctrl of (20) (6,) [N, Nm]."""
    wrench_applied: Annotated[F64, 6]
    """rho f'_ctrl of (27) (6,) [N, Nm]."""
    wrench_ext_est: Annotated[F64, 6]
    """f_ext estimate on the robot (6,) [N, Nm]."""
    wrench_true: Annotated[F64, 6]
    """The simulator's contact wrench on the tool, on the robot (6,) [N, Nm] (truth, logged only)."""
    weights: Annotated[F64, PER_BO]
    """w_BO of (16)-(19) (n_bos,)."""
    active_bo: Annotated[F64, 1]
    """Index of the current BO; n_bos during the post-roll hold."""
    detector: Annotated[F64, 2]
    """Detector output y_hat and its moving average (NaN without a detector)."""
    tank: Annotated[F64, 2]
    """E_tank [J] and the valve rho that gated this step's wrench."""
    q: Annotated[F64, 7]
    """Measured joint positions (7,) [rad]."""
    dq: Annotated[F64, 7]
    """Measured joint velocities (7,) [rad/s]."""
    tau: Annotated[F64, 7]
    """Applied joint torque, after clipping (7,) [Nm]."""
    ref_pose: Annotated[F64, 6]
    """x_d of the current BO: position [m], rotation vector from tool-down [rad] (6,)."""
    wrench_target: Annotated[F64, 6]
    """f_d, blended like f'_ctrl (zero in the post-roll hold) (6,) [N, Nm]."""


_SIZES: dict[str, int] = {
    name: hint.__metadata__[0] for name, hint in get_type_hints(StepRecord, include_extras=True).items()
}


def step_fields(n_bos: int) -> dict[str, int]:
    """Field name -> number of float32 values of the ``/step`` record, in row order."""
    return {name: n_bos if _SIZES[name] == PER_BO else _SIZES[name] for name in StepRecord._fields}


def step_starts(n_bos: int) -> np.ndarray:
    """Index of each field's first value in the ``/step`` row, in row order (int64)."""
    return np.cumsum([0, *step_fields(n_bos).values()])[:-1].astype(np.int64)


def step_schema_name(n_bos: int) -> str:
    """ROS 2 type name of the ``/step`` message of a recipe with ``n_bos`` BOs: one name per layout."""
    return f"blendctl_msgs/msg/Step{n_bos}Bo"
