"""The read-only robot snapshot every controller, detector and PQM is computed from.

Built once per control step by :mod:`blendctl.dynamics` from proprioception only (joint
positions, velocities, measured torques and the torque-based f_ext estimate); nothing in
it comes from the simulator's contact solver.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class RobotState(NamedTuple):
    """Proprioceptive state of the Panda and its tool-tip dynamics at one instant.

    All Cartesian quantities refer to the tool-tip frame, expressed in the base frame
    (pinocchio's LOCAL_WORLD_ALIGNED), translational part first.
    """

    t_s: float
    """Time since the start of the run [s]."""
    q: F64
    """Joint positions (7,) [rad]."""
    dq: F64
    """Joint velocities (7,) [rad/s]."""
    tau_measured: F64
    """Measured joint torques tau_j (7,) [Nm] (sensor noise included)."""
    position: F64
    """Tool-tip position (3,) [m]."""
    rotation: F64
    """Tool-tip orientation (3, 3)."""
    twist: F64
    """Tool-tip twist x_dot = J q_dot (6,) [m/s, rad/s]."""
    jacobian: F64
    """J (6, 7)."""
    mass_matrix: F64
    """Joint-space inertia M (7, 7) [kg m^2]."""
    lambda_c: F64
    """Cartesian mass matrix M_C = (J M^-1 J^T)^-1 (6, 6)."""
    coriolis: F64
    """Joint-space Coriolis matrix C (7, 7)."""
    jdot: F64
    """Time derivative of J (6, 7)."""
    jbar: F64
    """Dynamically consistent inverse Jbar = M^-1 J^T M_C (7, 6)."""
    gravity_torque: F64
    """Gravity torques g(q) (7,) [Nm]."""
    wrench_ext: F64
    """Estimated external wrench acting on the robot, f_ext of (1) (6,) [N, Nm]."""

    @property
    def gravity_wrench(self) -> F64:
        """Gravity wrench f_g = Jbar^T g(q) at the tool tip (6,) [N, Nm] of (1)."""
        return self.gravity_torque @ self.jbar

    @property
    def coriolis_c(self) -> F64:
        """Cartesian Coriolis matrix C_C = Jbar^T C Jbar - M_C Jdot Jbar (6, 6) of (1)."""
        return self.jbar.T @ self.coriolis @ self.jbar - self.lambda_c @ self.jdot @ self.jbar

    def coriolis_c_times(self, velocity: F64) -> F64:
        """C_C v without forming C_C (6,); cheap enough for every control step."""
        if not velocity.any():
            return np.zeros(6)
        qd = self.jbar @ velocity
        return self.jbar.T @ (self.coriolis @ qd) - self.lambda_c @ (self.jdot @ qd)
