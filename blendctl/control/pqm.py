"""The 32 process-quality metrics s_t of (7)-(9), in the paper's order.

    s_t = [x (6), x_dot (6), f_ext (6), tau_j (7), x~_dist (3), ||x~_dist||, E_KE, E_PE, E_PE_dot]

* x: tool-tip position [m] and orientation as the rotation vector [rad] of R relative to the
  tool-down frame R_down = diag(1, -1, -1) (continuous around the working orientation, where
  the rotation vector of R itself would flip near pi).
* x_dot: tool-tip twist [m/s, rad/s]; f_ext: estimated external wrench on the robot [N, Nm];
  tau_j: measured joint torques [Nm].
* x~_dist = x - x_goal [m] with x_goal the believed execution position.
* (8) E_KE = 1/2 m_t v^T v with v the translational tool-tip velocity [J].
* (9) E_PE = m_t g^T x~_dist with g = (0, 0, 9.81) m/s^2 (so E_PE grows with height above the
  goal) [J], and its exact time derivative E_PE_dot = m_t g^T v [W].
"""

from __future__ import annotations

import numpy as np

from blendctl.control import kernels
from blendctl.state import F64, RobotState
from blendctl.vocabulary import N_PQM, PQM_NAMES

__all__ = ["GRAVITY_UP_M_S2", "N_PQM", "PQM_NAMES", "ROT_TOOL_DOWN", "pqm_vector"]

GRAVITY_UP_M_S2 = np.array([0.0, 0.0, 9.81])
ROT_TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def pqm_vector(state: RobotState, goal_position: F64, tool_mass_kg: float) -> F64:
    """s_t of (7) (32,)."""
    return kernels.pqm_vector(
        state.position,
        state.rotation,
        state.twist,
        state.wrench_ext,
        state.tau_measured,
        goal_position,
        tool_mass_kg,
        float(GRAVITY_UP_M_S2[2]),
    )
