"""Compiled arithmetic of the 1 kHz control step (numba, cached on disk).

The equations are documented where they are used (:mod:`~blendctl.control.ufic`,
:mod:`~blendctl.control.pqm`, :mod:`~blendctl.dynamics`); these kernels are their
element-wise arithmetic on 3-, 6- and 7-vectors, fused so that one control step makes a
handful of calls instead of a few hundred tiny numpy operations, each of which costs more
in interpreter overhead than in arithmetic. Inputs are plain float64 arrays; nothing here
allocates more than its outputs and a few 6x7 intermediates, and the loop's UFIC
(:func:`ufic_wrench`) and log row (:func:`step_row`) write into buffers their caller owns
(numba boxes every array it returns into a new numpy object, which cost more than UFIC's
arithmetic). The small matrix products are written out (:func:`mat_mat`, :func:`mat_vec`,
:func:`spd_inverse`) rather than left to BLAS and LAPACK (see the comment above them).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from blendctl.state import F64

# Eager compilation with explicit signatures: every kernel is compiled (or loaded from the
# on-disk cache) when this module is imported, never inside the 1 kHz loop, and an argument
# of the wrong type fails loudly instead of silently compiling a second specialisation.
V = types.float64[::1]  # contiguous float64 vector
M = types.float64[:, ::1]  # C-contiguous float64 matrix (what pinocchio and numpy produce)
A2 = types.float64[:, :]  # any float64 matrix, transposed views included
f8 = types.float64
b1 = types.boolean
Tuple = types.Tuple


# --- small dense products, written out -------------------------------------------------------
# The step's matrices are 3x3 to 7x7. numba's ``@`` and ``np.linalg.inv`` call BLAS and LAPACK
# (OpenBLAS), whose per-call overhead and code footprint cost more than these few hundred
# multiply-adds; and in the loop, between MuJoCo and pinocchio, that code is never in cache.
# Measured 2026-12-17 (usb, oracle, in the loop): the sensing kernel 68-73 -> 35-40 us a step,
# the whole step 584-623 -> 516 us. Written-out loops also sum in one fixed order on every
# CPU, where OpenBLAS picks its kernels per CPU model.


@njit(M(A2, A2), cache=True)
def mat_mat(a: F64, b: F64) -> F64:  # pragma: no cover - compiled
    """a @ b (m, n) of a (m, k) and b (k, n), either of them possibly a transposed view."""
    m, k, n = a.shape[0], a.shape[1], b.shape[1]
    out = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            acc = 0.0
            for r in range(k):
                acc += a[i, r] * b[r, j]
            out[i, j] = acc
    return out


@njit(V(A2, V), cache=True)
def mat_vec(a: F64, x: F64) -> F64:  # pragma: no cover - compiled
    """a @ x (m,) of a (m, k) and x (k,); x @ b is ``mat_vec(b.T, x)``."""
    m, k = a.shape
    out = np.empty(m)
    for i in range(m):
        acc = 0.0
        for r in range(k):
            acc += a[i, r] * x[r]
        out[i] = acc
    return out


@njit(M(M), cache=True)
def spd_inverse(a: F64) -> F64:  # pragma: no cover - compiled
    """Inverse of a symmetric positive-definite matrix (n, n) by its Cholesky factor.

    a = L L^T, so a^-1 = L^-T L^-1: L column by column, then its inverse (lower triangular),
    then the product. A matrix that is not positive definite gives NaN (the square root of a
    negative pivot), which the loop's NaN guards turn into a controller fault.
    """
    n = a.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        acc = a[j, j]
        for r in range(j):
            acc -= low[j, r] * low[j, r]
        low[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = a[i, j]
            for r in range(j):
                acc -= low[i, r] * low[j, r]
            low[i, j] = acc / low[j, j]
    inv_low = np.zeros((n, n))
    for i in range(n):
        inv_low[i, i] = 1.0 / low[i, i]
        for j in range(i):
            acc = 0.0
            for r in range(j, i):
                acc -= low[i, r] * inv_low[r, j]
            inv_low[i, j] = acc / low[i, i]
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for r in range(max(i, j), n):
                acc += inv_low[r, i] * inv_low[r, j]
            out[i, j] = acc
    return out


@njit(V(M), cache=True)
def rotation_vector(rot: F64) -> F64:  # pragma: no cover - compiled
    """Rotation vector (axis * angle) [rad] of a 3x3 rotation matrix, robust near 0 and pi."""
    cos = 0.5 * (rot[0, 0] + rot[1, 1] + rot[2, 2] - 1.0)
    cos = min(1.0, max(-1.0, cos))
    angle = math.acos(cos)
    out = np.empty(3)
    out[0] = 0.5 * (rot[2, 1] - rot[1, 2])
    out[1] = 0.5 * (rot[0, 2] - rot[2, 0])
    out[2] = 0.5 * (rot[1, 0] - rot[0, 1])
    if angle < 1e-6:
        return out
    if angle < math.pi - 1e-4:
        f = angle / math.sin(angle)
        out *= f
        return out
    # Near pi: axis from the diagonal of R = 2 a a^T - I, signs from the off-diagonal terms.
    k = 0
    for i in range(3):
        out[i] = math.sqrt(max(0.0, (rot[i, i] + 1.0) * 0.5))
        if out[i] > out[k]:
            k = i
    for j in range(3):
        if j != k:
            out[j] = math.copysign(out[j], rot[k, j] + rot[j, k])
    n = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    out *= angle / n
    return out


@njit(V(M, M), cache=True)
def relative_rotation_vector(rot_a: F64, rot_b: F64) -> F64:  # pragma: no cover - compiled
    """Rotation vector of R_a R_b^T [rad] (the orientation error x_d - x for R_a = R_d, R_b = R)."""
    rel = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            rel[i, j] = rot_a[i, 0] * rot_b[j, 0] + rot_a[i, 1] * rot_b[j, 1] + rot_a[i, 2] * rot_b[j, 2]
    return rotation_vector(rel)


@njit(V(M, M, M, M, V, V), cache=True)
def feedforward_wrench(
    lambda_c: F64, jbar: F64, coriolis: F64, jdot: F64, velocity: F64, acceleration: F64
) -> F64:  # pragma: no cover - compiled
    """M_C x_ddot_d + C_C x_dot_d with C_C = Jbar^T C Jbar - M_C Jdot Jbar, without forming C_C."""
    qd = mat_vec(jbar, velocity)
    return mat_vec(lambda_c, acceleration - mat_vec(jdot, qd)) + mat_vec(jbar.T, mat_vec(coriolis, qd))


@njit(types.void(M, M, M, M, M, V, M, V, V, M, V, V, V, V, V, f8, f8, V, f8, M), cache=True)
def ufic_wrench(
    gain_table: F64,
    lambda_c: F64,
    jbar: F64,
    coriolis: F64,
    jdot: F64,
    position: F64,
    rotation: F64,
    twist: F64,
    ref_position: F64,
    ref_rotation: F64,
    ref_velocity: F64,
    ref_acceleration: F64,
    wrench_desired: F64,
    wrench_ext: F64,
    integral: F64,
    force_p: float,
    force_i: float,
    integral_bound: F64,
    dt_s: float,
    out: F64,
) -> None:  # pragma: no cover - compiled
    """f_ctrl (3) = f_imp (4) + f_frc (5), per axis, into the rows of ``out`` (3, 6): f_ctrl, f_imp,
    f_frc; ``integral`` (6,) is advanced in place. Nothing is allocated for the caller.

    ``gain_table`` (4, 6) holds K_C, the explicit D_C, 2 zeta sqrt(K_C) and the D_C floor
    (:attr:`~blendctl.control.ufic.UficGains.table`). D_ii is the explicit one where that is
    >= 0, else 2 zeta sqrt(M_C,ii K_ii) (critical), floored. The feed-forward
    M_C x_ddot_d + C_C x_dot_d is added for moving references; the force error is f_d - (-f_ext).
    """
    rot_err = relative_rotation_vector(ref_rotation, rotation)
    moving = False
    for i in range(6):
        moving = moving or ref_velocity[i] != 0.0 or ref_acceleration[i] != 0.0
    feedforward = (
        feedforward_wrench(lambda_c, jbar, coriolis, jdot, ref_velocity, ref_acceleration)
        if moving
        else np.zeros(6)
    )
    for i in range(6):
        x_err = ref_position[i] - position[i] if i < 3 else rot_err[i - 3]
        fixed = gain_table[1, i]
        d = fixed if fixed >= 0.0 else gain_table[2, i] * math.sqrt(lambda_c[i, i])
        d = max(d, gain_table[3, i])
        f_imp = gain_table[0, i] * x_err + d * (ref_velocity[i] - twist[i]) + feedforward[i]
        err = wrench_desired[i] + wrench_ext[i]
        acc = min(integral_bound[i], max(-integral_bound[i], integral[i] + err * dt_s))
        integral[i] = acc
        f_frc = wrench_desired[i] + force_p * err + force_i * acc
        out[0, i] = f_imp + f_frc
        out[1, i] = f_imp
        out[2, i] = f_frc


@njit(V(M, M, V, V, V, V, M, V, f8, V), cache=True)
def joint_torques(
    jacobian: F64,
    jbar: F64,
    gravity_torque: F64,
    wrench: F64,
    q: F64,
    dq: F64,
    mass_matrix: F64,
    posture_q: F64,
    posture_stiffness: float,
    torque_limits: F64,
) -> F64:  # pragma: no cover - compiled
    """tau = J^T w + g + N^T tau_posture, clipped, with N^T t = t - J^T (Jbar^T t) (see ufic)."""
    n = q.shape[0]
    tau_p = np.empty(n)
    for j in range(n):
        d = 2.0 * math.sqrt(posture_stiffness * mass_matrix[j, j])
        tau_p[j] = posture_stiffness * (posture_q[j] - q[j]) - d * dq[j]
    w = np.empty(6)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += jbar[j, i] * tau_p[j]
        w[i] = wrench[i] - acc
    tau = np.empty(n)
    for j in range(n):
        acc = tau_p[j] + gravity_torque[j]
        for i in range(6):
            acc += jacobian[i, j] * w[i]
        if acc > torque_limits[j]:  # comparisons (not min/max) so that a NaN stays NaN for the guard
            acc = torque_limits[j]
        elif acc < -torque_limits[j]:
            acc = -torque_limits[j]
        tau[j] = acc
    return tau


@njit(f8(V, V, V), cache=True)
def controller_power(dq: F64, tau: F64, gravity_torque: F64) -> float:  # pragma: no cover - compiled
    """q_dot^T (tau - g) [W] (:func:`blendctl.control.tank.controller_power` says why)."""
    acc = 0.0
    for j in range(dq.shape[0]):
        acc += dq[j] * (tau[j] - gravity_torque[j])
    return acc


@njit(Tuple((V, V, f8))(V, f8, M, M, V, V, V, M, V, f8, V), cache=True)
def actuation(
    wrench_cmd: F64,
    rho: float,
    jacobian: F64,
    jbar: F64,
    gravity_torque: F64,
    q: F64,
    dq: F64,
    mass_matrix: F64,
    posture_q: F64,
    posture_stiffness: float,
    torque_limits: F64,
) -> tuple[F64, F64, float]:  # pragma: no cover - compiled
    """The step's actuation in one call: rho f'_ctrl of (27), tau of (6) from it
    (:func:`joint_torques`), and the power q_dot^T (tau - g) that charges the tank of (25)
    (:func:`controller_power`; NaN when a torque is NaN).

    Returns:
        (rho f'_ctrl (6,), tau (n,), power [W]).
    """
    wrench = rho * wrench_cmd
    tau = joint_torques(
        jacobian,
        jbar,
        gravity_torque,
        wrench,
        q,
        dq,
        mass_matrix,
        posture_q,
        posture_stiffness,
        torque_limits,
    )
    return wrench, tau, controller_power(dq, tau, gravity_torque)


@njit(Tuple((M, M, V, V))(M, M, V, V, V), cache=True)
def task_space_terms(
    jacobian: F64, minv: F64, dq: F64, tau_ext: F64, wrench_noise: F64
) -> tuple[F64, F64, F64, F64]:  # pragma: no cover - compiled
    """Operational-space terms of (1) at the tool tip.

    Returns:
        (M_C = (J M^-1 J^T)^-1 (6, 6), Jbar = M^-1 J^T M_C (n, 6), twist J q_dot (6,),
        f_ext = Jbar^T tau_ext + noise (6,)).
    """
    jminv = mat_mat(jacobian, minv)
    lambda_c = spd_inverse(mat_mat(jminv, jacobian.T))  # J M^-1 J^T is symmetric positive definite
    jbar = mat_mat(jminv.T, lambda_c)
    twist = mat_vec(jacobian, dq)
    wrench = mat_vec(jbar.T, tau_ext) + wrench_noise
    return lambda_c, jbar, twist, wrench


@njit(V(M, M, V, V, V, V, V, V, f8, f8, b1), cache=True)
def momentum_observer_step(
    mass: F64,
    cor: F64,
    grav: F64,
    dq: F64,
    tau_last_step: F64,
    p0: F64,
    integral: F64,
    previous_terms: F64,
    gain: float,
    dt_s: float,
    first: bool,
) -> F64:  # pragma: no cover - compiled
    """One step of the generalised-momentum observer; updates ``integral``/``previous_terms`` in place."""
    n = dq.shape[0]
    residual = np.empty(n)
    for i in range(n):
        p = 0.0
        for j in range(n):
            p += mass[i, j] * dq[j]
        if first:
            p0[i] = p
            integral[i] = 0.0
        else:
            integral[i] += (tau_last_step[i] + previous_terms[i]) * dt_s
        residual[i] = gain * (p - p0[i] - integral[i])
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += cor[j, i] * dq[j]  # C^T q_dot
        previous_terms[i] = acc - grav[i] + residual[i]
    return residual


@njit(V(V, M, V, V, V, V, f8, f8), cache=True)
def pqm_vector(
    position: F64,
    rotation: F64,
    twist: F64,
    wrench_ext: F64,
    tau: F64,
    goal: F64,
    tool_mass_kg: float,
    g: float,
) -> F64:  # pragma: no cover - compiled
    """s_t of (7) with (8)-(9); orientation relative to the tool-down frame diag(1, -1, -1)."""
    s = np.empty(32)
    rel = rotation.copy()
    for i in range(3):
        rel[i, 1] = -rotation[i, 1]
        rel[i, 2] = -rotation[i, 2]
    rv = rotation_vector(rel)
    for i in range(3):
        s[i] = position[i]
        s[3 + i] = rv[i]
        s[25 + i] = position[i] - goal[i]
    for i in range(6):
        s[6 + i] = twist[i]
        s[12 + i] = wrench_ext[i]
    for i in range(7):
        s[18 + i] = tau[i]
    dx, dy, dz = s[25], s[26], s[27]
    vx, vy, vz = twist[0], twist[1], twist[2]
    s[28] = math.sqrt(dx * dx + dy * dy + dz * dz)
    s[29] = 0.5 * tool_mass_kg * (vx * vx + vy * vy + vz * vz)
    s[30] = tool_mass_kg * g * dz
    s[31] = tool_mass_kg * g * vz
    return s


@njit(
    Tuple((V, M, M, M, V, V, V, b1))(M, M, M, M, V, M, V, V, V, V, V, V, V, f8, f8, b1, V, f8, f8),
    cache=True,
)
def sensed_task_space(
    placement: F64,
    mass: F64,
    minv: F64,
    cor: F64,
    grav: F64,
    jacobian: F64,
    dq: F64,
    tau_measured: F64,
    wrench_noise: F64,
    wrench_bias: F64,
    p0: F64,
    integral: F64,
    previous_terms: F64,
    gain: float,
    dt_s: float,
    first: bool,
    goal: F64,
    tool_mass_kg: float,
    g: float,
) -> tuple[F64, F64, F64, F64, F64, F64, F64, bool]:  # pragma: no cover - compiled
    """One step of the observer, the task-space terms of (1) and the PQMs of (7)-(9) in one call.

    :func:`momentum_observer_step` (its state updated in place) gives tau_ext; then
    :func:`task_space_terms` with the f_ext noise minus the tare bias; then :func:`pqm_vector`
    of the result with ``tau_measured`` as tau_j.

    Returns:
        (tip position (3,), tip orientation (3, 3), M_C (6, 6), Jbar (n, 6), twist (6,), f_ext (6,),
        s_t (32,), whether every element of s_t is finite).
    """
    tau_ext = momentum_observer_step(
        mass, cor, grav, dq, tau_measured, p0, integral, previous_terms, gain, dt_s, first
    )
    lambda_c, jbar, twist, wrench = task_space_terms(jacobian, minv, dq, tau_ext, wrench_noise - wrench_bias)
    position, rotation = placement[:3, 3].copy(), placement[:3, :3].copy()
    pqm = pqm_vector(position, rotation, twist, wrench, tau_measured, goal, tool_mass_kg, g)
    finite = True
    for value in pqm:
        finite = finite and math.isfinite(value)
    return position, rotation, lambda_c, jbar, twist, wrench, pqm, finite


@njit(M(V), cache=True)
def axis_angle_matrix(rotvec: F64) -> F64:  # pragma: no cover - compiled
    """Rotation matrix of a rotation vector [rad] (Rodrigues)."""
    angle = math.sqrt(rotvec[0] ** 2 + rotvec[1] ** 2 + rotvec[2] ** 2)
    out = np.eye(3)
    if angle < 1e-12:
        return out
    x, y, z = rotvec[0] / angle, rotvec[1] / angle, rotvec[2] / angle
    s, c = math.sin(angle), math.cos(angle)
    v = 1.0 - c
    out[0, 0], out[0, 1], out[0, 2] = c + x * x * v, x * y * v - z * s, x * z * v + y * s
    out[1, 0], out[1, 1], out[1, 2] = y * x * v + z * s, c + y * y * v, y * z * v - x * s
    out[2, 0], out[2, 1], out[2, 2] = z * x * v - y * s, z * y * v + x * s, c + z * z * v
    return out


@njit(Tuple((V, M, V, V))(V, M, V, V, f8, f8, f8), cache=True)
def interpolated_pose(
    start_position: F64, start_rotation: F64, delta: F64, rotvec: F64, s: float, ds: float, dds: float
) -> tuple[F64, F64, F64, F64]:  # pragma: no cover - compiled
    """Pose, twist and acceleration along a straight line and a constant-axis rotation at phase s.

    Position p0 + s delta, orientation exp(s phi) R0; velocity ds (delta, phi); acceleration dds (delta, phi).
    """
    position = start_position + s * delta
    rotation = mat_mat(axis_angle_matrix(s * rotvec), start_rotation)
    velocity = np.empty(6)
    acceleration = np.empty(6)
    for i in range(3):
        velocity[i], velocity[3 + i] = ds * delta[i], ds * rotvec[i]
        acceleration[i], acceleration[3 + i] = dds * delta[i], dds * rotvec[i]
    return position, rotation, velocity, acceleration


# --- the BOs' references (blendctl.control.bos), whole ---------------------------------------
# A reference is a few dozen flops, but written as Python floats and small numpy arrays it made a
# dozen calls a step (13-20 us warm, about twice that in the loop; two references a step in a
# blend). The same operations in the same order, compiled: numba's IEEE arithmetic and the libm
# sin, cos and sqrt that CPython calls give the same bits (tests/test_kernels.py).


@njit(f8(f8, f8), cache=True)
def smoothstep(t_s: float, duration_s: float) -> float:  # pragma: no cover - compiled
    """0 -> 1 over ``duration_s`` with zero slope at both ends (3 u^2 - 2 u^3)."""
    u = min(1.0, max(0.0, t_s / duration_s))
    return u * u * (3.0 - 2.0 * u)


@njit(V(f8), cache=True)
def down_force(force_n: float) -> F64:  # pragma: no cover - compiled
    """f_d (6,) [N, Nm] of ``force_n`` pressed straight down (-z; negative pulls up)."""
    wrench = np.zeros(6)
    wrench[2] = -force_n
    return wrench


@njit(Tuple((V, M, V, V))(V, M, V, f8, f8, f8, V, f8, f8, f8), cache=True)
def line_reference(
    start_position: F64,
    start_rotation: F64,
    goal_position: F64,
    offset_x: float,
    offset_y: float,
    offset_z: float,
    rotvec: F64,
    s: float,
    ds: float,
    dds: float,
) -> tuple[F64, F64, F64, F64]:  # pragma: no cover - compiled
    """Pose, twist and acceleration at phase s of the line from the start to goal + offset, and
    of the rotation ``rotvec`` from the start orientation (:func:`interpolated_pose`)."""
    delta = np.empty(3)
    delta[0] = (goal_position[0] + offset_x) - start_position[0]
    delta[1] = (goal_position[1] + offset_y) - start_position[1]
    delta[2] = (goal_position[2] + offset_z) - start_position[2]
    return interpolated_pose(start_position, start_rotation, delta, rotvec, s, ds, dds)


@njit(Tuple((V, V))(V, f8, f8, f8, f8), cache=True)
def descent_reference(
    start_position: F64, speed_m_s: float, ramp_s: float, max_travel_m: float, t_s: float
) -> tuple[F64, F64]:  # pragma: no cover - compiled
    """Position (3,) and velocity (6,) of a reference that goes down at ``speed_m_s`` (reached
    linearly over ``ramp_s``) and stops ``max_travel_m`` below the start."""
    if t_s < ramp_s:
        travel, speed = speed_m_s * t_s * t_s / (2.0 * ramp_s), speed_m_s * t_s / ramp_s
    else:
        travel, speed = speed_m_s * (t_s - 0.5 * ramp_s), speed_m_s
    if travel >= max_travel_m:
        travel, speed = max_travel_m, 0.0
    position = start_position.copy()
    position[2] = start_position[2] - travel
    velocity = np.zeros(6)
    velocity[2] = -speed
    return position, velocity


@njit(Tuple((V, V))(V, f8, f8, f8, f8, f8, f8), cache=True)
def spiral_reference(
    start_position: F64,
    pitch_m: float,
    speed_m_s: float,
    max_radius_m: float,
    force_n: float,
    force_ramp_s: float,
    t_s: float,
) -> tuple[F64, F64]:  # pragma: no cover - compiled
    """Position (3,) on an Archimedean spiral r = b theta (b = pitch / 2 pi) around the start,
    travelled at about ``speed_m_s``, and the downward f_d (6,) ramped in over ``force_ramp_s``.

    Arc length of r = b theta is about b theta^2 / 2, so theta(t) = sqrt(2 v t / b); beyond
    ``max_radius`` the reference keeps circling at that radius.
    """
    b = pitch_m / (2.0 * math.pi)
    theta = math.sqrt(2.0 * speed_m_s * max(t_s, 0.0) / b)
    r = b * theta
    if r > max_radius_m:
        t_edge = math.pow(max_radius_m / b, 2.0) * b / (2.0 * speed_m_s)
        theta = max_radius_m / b + speed_m_s * (t_s - t_edge) / max_radius_m
        r = max_radius_m
    position = np.empty(3)
    position[0] = start_position[0] + r * math.cos(theta)
    position[1] = start_position[1] + r * math.sin(theta)
    position[2] = start_position[2] + 0.0
    return position, down_force(force_n * smoothstep(t_s, force_ramp_s))


@njit(Tuple((V, M, V))(V, V, M, f8, f8, f8, f8, f8, f8), cache=True)
def push_in_reference(
    start_position: F64,
    goal_position: F64,
    goal_rotation: F64,
    depth_m: float,
    force_n: float,
    force_ramp_s: float,
    wiggle_amplitude_rad: float,
    wiggle_frequency_hz: float,
    t_s: float,
) -> tuple[F64, F64, F64]:  # pragma: no cover - compiled
    """Position (3,): the start's xy at ``depth_m`` below the goal; orientation (3, 3): the goal's
    tilted by a circular wiggle about base x and y (amplitude ramped in over 0.5 s); and the
    downward f_d (6,) ramped in over ``force_ramp_s``."""
    position = np.empty(3)
    position[0], position[1] = start_position[0], start_position[1]
    position[2] = goal_position[2] - depth_m
    a = wiggle_amplitude_rad * smoothstep(t_s, 0.5)
    w = 2.0 * math.pi * wiggle_frequency_hz * t_s
    tilt = np.empty(3)
    tilt[0], tilt[1], tilt[2] = a * math.sin(w), a * math.cos(w) - a, 0.0
    rotation = mat_mat(axis_angle_matrix(tilt), goal_rotation)
    return position, rotation, down_force(force_n * smoothstep(t_s, force_ramp_s))


@njit(types.void(V, types.int64, V), cache=True)
def _put(row: F64, start: int, values: F64) -> None:  # pragma: no cover - compiled
    for i in range(values.shape[0]):
        row[start + i] = values[i]


@njit(
    types.void(V, types.int64[::1], V, V, V, V, V, V, f8, f8, f8, f8, f8, V, V, V, V, M, M, V),
    cache=True,
)
def step_row(
    row: F64,
    starts: np.ndarray,
    pqm: F64,
    wrench_cmd: F64,
    wrench_applied: F64,
    wrench_ext_est: F64,
    wrench_true: F64,
    weights: F64,
    active_bo: float,
    detector_raw: float,
    detector_mean: float,
    tank_j: float,
    rho: float,
    q: F64,
    dq: F64,
    tau: F64,
    ref_position: F64,
    ref_rotation: F64,
    rot_tool_down: F64,
    wrench_target: F64,
) -> None:  # pragma: no cover - compiled
    """One ``/step`` row into ``row``: the fields of :class:`~blendctl.step_record.StepRecord`
    in its order, each from ``starts[i]`` (:func:`~blendctl.step_record.step_starts`).

    The reference pose is x_d's position and the rotation vector of R_d R_down^T.
    """
    _put(row, starts[0], pqm)
    _put(row, starts[1], wrench_cmd)
    _put(row, starts[2], wrench_applied)
    _put(row, starts[3], wrench_ext_est)
    _put(row, starts[4], wrench_true)
    _put(row, starts[5], weights)
    row[starts[6]] = active_bo
    row[starts[7]], row[starts[7] + 1] = detector_raw, detector_mean
    row[starts[8]], row[starts[8] + 1] = tank_j, rho
    _put(row, starts[9], q)
    _put(row, starts[10], dq)
    _put(row, starts[11], tau)
    _put(row, starts[12], ref_position)
    _put(row, starts[12] + 3, relative_rotation_vector(ref_rotation, rot_tool_down))
    _put(row, starts[13], wrench_target)
