"""Unified force-impedance control of one BO, equations (3)-(6).

The impedance term (4) is implemented with the desired inertia equal to the robot's own
Cartesian inertia M_C, so the terms in the (unmeasured) acceleration cancel and only the
feed-forward of the reference remains:

    f_imp = K_C x~ + D_C x~_dot + M_C x_ddot_d + C_C x_dot_d,

with x~ = x_d - x (position difference; orientation as the rotation vector of R_d R^T).
The force term (5) regulates the wrench the robot exerts on the environment, -f_ext of (1):

    f_frc = f_d + K_p (f_d - f_exerted) + K_i * integral(f_d - f_exerted) dt,

with the integral clamped per axis (anti-windup). Critical damping is per axis,
D_ii = 2 zeta sqrt(M_C,ii K_ii), floored by ``min_damping``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from blendctl.control import kernels
from blendctl.state import F64, RobotState


class Reference(NamedTuple):
    """Desired motion and force of one BO at one instant (base frame, tool tip)."""

    position: F64
    """x_d translational part (3,) [m]."""
    rotation: F64
    """x_d orientation (3, 3)."""
    velocity: F64
    """x_dot_d (6,) [m/s, rad/s]."""
    acceleration: F64
    """x_ddot_d (6,) [m/s^2, rad/s^2]."""
    wrench: F64
    """f_d (6,): wrench to exert on the environment [N, Nm]."""


@dataclass(frozen=True, slots=True)
class UficGains:
    """Gains of (4)-(5) as arrays, with the constants the 1 kHz loop needs precomputed."""

    stiffness: F64
    """K_C diagonal (6,) [N/m, Nm/rad]."""
    damping: F64 | None
    """Explicit D_C diagonal (6,), or None for critical damping."""
    damping_ratio: float
    """zeta of critical damping [-]."""
    min_damping: F64
    """Floor on D_C diagonal (6,)."""
    force_p: float
    """K_p [-]."""
    force_i: float
    """K_i [1/s]."""
    integral_limit: float
    """Bound on |K_i * integral| per axis [N, Nm]."""
    integral_bound: float = field(init=False)
    """Bound on |integral| per axis, integral_limit / K_i [N s] (derived; inf when K_i = 0)."""
    table: F64 = field(init=False)
    """The per-axis constants of the compiled kernel, one (4, 6) argument (derived): K_C; the
    explicit D_C, or -1 per axis for critical damping; 2 zeta sqrt(K_ii), which times
    sqrt(M_C,ii) is the critical D_ii; the floor on D_C."""

    def __post_init__(self) -> None:
        fixed = np.full(6, -1.0) if self.damping is None else np.asarray(self.damping, dtype=float)
        critical_factor = 2.0 * self.damping_ratio * np.sqrt(self.stiffness)
        table = np.array([self.stiffness, fixed, critical_factor, self.min_damping], dtype=float)
        object.__setattr__(self, "table", table)
        bound = self.integral_limit / self.force_i if self.force_i > 0 else math.inf
        object.__setattr__(self, "integral_bound", bound)


class UficOutput(NamedTuple):
    """f_ctrl of (3) and its parts, plus the updated force-error integral."""

    wrench: F64
    """f_ctrl = f_imp + f_frc (6,) [N, Nm]."""
    wrench_impedance: F64
    """f_imp of (4) (6,)."""
    wrench_force: F64
    """f_frc of (5) (6,)."""
    force_integral: F64
    """integral of (f_d - f_exerted) dt after this step (6,) [N s]."""


def ufic(state: RobotState, ref: Reference, gains: UficGains, integral: F64, dt_s: float) -> UficOutput:
    """f_ctrl = f_imp + f_frc of (3)-(5) for one BO, as new arrays (see :func:`ufic_into`).

    Args:
        state: Robot snapshot (f_ext is the estimate acting on the robot).
        ref: The BO's reference at this instant.
        gains: K_C, D_C, K_p, K_i.
        integral: Integral of the force error f~ = f_d - (-f_ext) up to the previous step [N s]
            (left as it is; the output carries the advanced one).
        dt_s: Control period [s].
    """
    out, advanced = np.empty((3, 6)), integral.copy()
    ufic_into(state, ref, gains, advanced, dt_s, out)
    return UficOutput(out[0], out[1], out[2], advanced)


def ufic_into(
    state: RobotState, ref: Reference, gains: UficGains, integral: F64, dt_s: float, out: F64
) -> None:
    """:func:`ufic` without allocating, for the 1 kHz loop: f_ctrl, f_imp and f_frc of (3)-(5)
    into the rows of ``out`` (3, 6); ``integral`` (6,) [N s] is advanced in place."""
    kernels.ufic_wrench(
        gains.table,
        state.lambda_c,
        state.jbar,
        state.coriolis,
        state.jdot,
        state.position,
        state.rotation,
        state.twist,
        ref.position,
        ref.rotation,
        ref.velocity,
        ref.acceleration,
        ref.wrench,
        state.wrench_ext,
        integral,
        gains.force_p,
        gains.force_i,
        gains.integral_bound,
        dt_s,
        out,
    )


def joint_torques(
    state: RobotState,
    wrench: F64,
    posture_q: F64,
    posture_stiffness: float,
    torque_limits: F64,
) -> F64:
    """tau of (6)/(27): J^T (rho f'_ctrl) + g(q) + null-space posture term, clipped (7,) [Nm].

    ``wrench`` is the already valve-gated rho f'_ctrl. Gravity is compensated with the full
    g(q) rather than J^T f_g: on a redundant arm J^T Jbar^T g differs from g by its
    null-space part, which would otherwise be left uncompensated. The posture term
    N^T (K_n (q_0 - q) - D_n q_dot) with N^T = I - J^T Jbar^T cannot disturb the tool-tip
    dynamics.
    """
    return kernels.joint_torques(
        state.jacobian,
        state.jbar,
        state.gravity_torque,
        wrench,
        state.q,
        state.dq,
        state.mass_matrix,
        posture_q,
        posture_stiffness,
        torque_limits,
    )
