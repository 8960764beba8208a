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

A BO that ends on reaching a pose (move-to-pose) tracks f_d = 0 in free space, where the force
error is zero and the integral no longer changes: whatever it gathered while the tool was still
held (a stalled plug's push, a peg pulled out against friction) stays, and at rest
K_C x~ + K_i integral = 0 holds the tool x~ = -K_i integral / K_C off its target for good. Measured
(peg-lt, oracle, training position T1, seed 1, push during the insert): after the retreat the
integral held 3 N sideways and the tool 4.4 mm beside the approach pose, outside the 2 mm
tolerance, until the BO timed out. :func:`pose_integral_limits` bounds the integral's share so
that its offset stays within half the BO's tolerance. Establish contact's descent winds up the
same way under a push (:func:`descent_integral_limits`).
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
    axis_limits: F64 | None = None
    """Tighter bounds on |K_i * integral| per axis (6,) [N, Nm] (a pose BO's,
    :func:`pose_integral_limits`); None: ``integral_limit`` on every axis."""
    integral_bound: F64 = field(init=False)
    """Bound on |integral| per axis (6,), the smaller limit / K_i [N s] (derived; inf when K_i = 0)."""
    table: F64 = field(init=False)
    """The per-axis constants of the compiled kernel, one (4, 6) argument (derived): K_C; the
    explicit D_C, or -1 per axis for critical damping; 2 zeta sqrt(K_ii), which times
    sqrt(M_C,ii) is the critical D_ii; the floor on D_C."""

    def __post_init__(self) -> None:
        fixed = np.full(6, -1.0) if self.damping is None else np.asarray(self.damping, dtype=float)
        critical_factor = 2.0 * self.damping_ratio * np.sqrt(self.stiffness)
        table = np.array([self.stiffness, fixed, critical_factor, self.min_damping], dtype=float)
        object.__setattr__(self, "table", table)
        limit = np.full(6, self.integral_limit)
        if self.axis_limits is not None:
            limit = np.minimum(limit, np.asarray(self.axis_limits, dtype=float))
        bound = limit / self.force_i if self.force_i > 0 else np.full(6, math.inf)
        object.__setattr__(self, "integral_bound", bound)


def pose_integral_limits(
    stiffness: F64, tolerance_m: float, tolerance_rad: float, tolerance_z_m: float | None = None
) -> F64:
    """Bounds on |K_i * integral| per axis (6,) [N, Nm] for a BO that ends on reaching a pose.

    At rest in free space (f_d = f_ext = 0) (4)-(5) leave K_C x~ + K_i integral = 0, so a bound
    b_i on the integral's share offsets the pose by at most b_i / K_ii. Half the tolerance, split
    over the axes it bounds together, keeps the pose reachable whatever the integral gathered:
    b_i = K_ii tol / (2 sqrt(n)), n = 3 for a 3D distance (or the orientation), 2 for an xy
    distance with its own height bound (then b_z = K_zz tol_z / 2). An axis without stiffness has
    no pose to hold and gets no bound (inf).

    Args:
        stiffness: K_C diagonal (6,) [N/m, Nm/rad].
        tolerance_m, tolerance_rad, tolerance_z_m: The BO's pose tolerances [m, rad, m].
    """
    k = np.asarray(stiffness, dtype=float)
    if tolerance_z_m is None:
        share = np.full(3, tolerance_m / (2.0 * math.sqrt(3.0)))
    else:
        xy = tolerance_m / (2.0 * math.sqrt(2.0))
        share = np.array([xy, xy, 0.5 * tolerance_z_m])
    share = np.concatenate([share, np.full(3, tolerance_rad / (2.0 * math.sqrt(3.0)))])
    return np.where(k > 0.0, k * share, math.inf)


def descent_integral_limits(stiffness: F64, approach_tolerance_m: float) -> F64:
    """Bounds on |K_i * integral| per axis (6,) [N, Nm] for establish contact after a pose move.

    Establish contact descends along the line its approach (the move-to-pose before it) ended
    on, f_d = 0 across it. In free space the sideways force error is zero but for a push (or a
    sensing bias), and whatever the integral gathered then holds the tool x~ = -K_i integral /
    K_C off the line for the rest of the descent. Measured (screw-small, oracle, training
    positions, a 25 N push for 0.14 s during the descent): K_i times its 3.5 N s impulse held
    1.75 N, the bit landed 2.4 mm off the screw axis, outside the 1.7 mm the head's recess
    captures. Bounded by b_x = b_y = K_ii tol / sqrt(2), the integral moves the landing at most
    the approach's own xy tolerance ``tol`` off the line, the accuracy the approach was held to.
    z (the descent, which contact stops) and the orientation keep the recipe's single bound.

    Args:
        stiffness: K_C diagonal (6,) [N/m, Nm/rad].
        approach_tolerance_m: The move-to-pose's ``tolerance_m`` (its xy distance, or the 3D
            distance, which bounds xy too) [m].
    """
    k = np.asarray(stiffness, dtype=float)
    limits = np.full(6, math.inf)
    limits[:2] = np.where(k[:2] > 0.0, k[:2] * approach_tolerance_m / math.sqrt(2.0), math.inf)
    return limits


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
