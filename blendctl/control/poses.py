"""Small rotation helpers (quaternions are (w, x, y, z), rotations 3x3, vectors in base frame)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from blendctl.control import kernels

F64 = NDArray[np.float64]


def quat_to_matrix(q_wxyz: F64 | tuple[float, float, float, float]) -> F64:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_vector(rot: F64) -> F64:
    """Rotation vector (axis * angle) [rad] of a rotation matrix, robust near 0 and pi."""
    return kernels.rotation_vector(np.ascontiguousarray(rot, dtype=np.float64))


def orientation_error(rot_desired: F64, rot: F64) -> F64:
    """Orientation part of x_d - x: the rotation vector of R_d R^T [rad], base frame (docs/design.md)."""
    return kernels.relative_rotation_vector(rot_desired, rot)


def axis_angle_matrix(rotvec: F64) -> F64:
    """Rotation matrix of a rotation vector [rad] (Rodrigues)."""
    return kernels.axis_angle_matrix(np.asarray(rotvec, dtype=np.float64))
