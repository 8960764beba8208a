"""The compiled step (blendctl.control.kernels): the written-out dense products against numpy, the
/step row against the StepRecord it packs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blendctl.control import kernels
from blendctl.control.poses import orientation_error
from blendctl.control.pqm import ROT_TOOL_DOWN
from blendctl.step_record import StepRecord, step_fields, step_starts


@pytest.mark.parametrize(("m", "k", "n"), [(3, 3, 3), (6, 7, 7), (6, 7, 6), (7, 6, 6)])
def test_products_equal_numpys(m: int, k: int, n: int) -> None:
    rng = np.random.default_rng(m * 100 + k * 10 + n)
    a, b, bt = rng.normal(size=(m, k)), rng.normal(size=(k, n)), rng.normal(size=(n, k))
    at, x, y = rng.normal(size=(k, m)), rng.normal(size=k), rng.normal(size=m)
    np.testing.assert_allclose(kernels.mat_mat(a, b), a @ b, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(kernels.mat_mat(a, bt.T), a @ bt.T, rtol=1e-13, atol=1e-13)  # views
    np.testing.assert_allclose(kernels.mat_mat(at.T, at), at.T @ at, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(kernels.mat_vec(a, x), a @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(kernels.mat_vec(a.T, y), y @ a, rtol=1e-13, atol=1e-13)


def test_spd_inverse_is_the_inverse_and_nan_when_not_positive_definite() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 3, 6):
        a = rng.normal(size=(n, n))
        spd = a @ a.T + 0.1 * np.eye(n)
        inv = kernels.spd_inverse(spd)
        np.testing.assert_allclose(inv @ spd, np.eye(n), atol=1e-10)
        np.testing.assert_allclose(inv, np.linalg.inv(spd), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(inv, inv.T)  # the product L^-T L^-1 is built symmetric
    indefinite = np.diag([1.0, -1.0, 1.0])
    assert np.isnan(kernels.spd_inverse(indefinite)).any()


def test_task_space_terms_are_those_of_1() -> None:
    """M_C = (J M^-1 J^T)^-1, Jbar = M^-1 J^T M_C, twist J q_dot, f_ext Jbar^T tau_ext + noise."""
    rng = np.random.default_rng(5)
    jac = rng.normal(size=(6, 7))
    a = rng.normal(size=(7, 7))
    minv = np.linalg.inv(a @ a.T + 7.0 * np.eye(7))
    dq, tau, noise = rng.normal(size=7), rng.normal(size=7), rng.normal(size=6)
    lam, jbar, twist, wrench = kernels.task_space_terms(jac, minv, dq, tau, noise)
    want = np.linalg.inv(jac @ minv @ jac.T)
    np.testing.assert_allclose(lam, want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(jbar, minv @ jac.T @ want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(twist, jac @ dq, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(wrench, jbar.T @ tau + noise, rtol=1e-12, atol=1e-12)


def test_actuation_is_the_gated_wrench_its_torques_and_their_power() -> None:
    rng = np.random.default_rng(9)
    jac, jbar = rng.normal(size=(6, 7)), rng.normal(size=(7, 6))
    a = rng.normal(size=(7, 7))
    mass = a @ a.T + 7.0 * np.eye(7)
    g, q, dq, q0 = (rng.normal(size=7) for _ in range(4))
    wrench, limits = rng.normal(size=6) * 5.0, np.full(7, 3.0)
    for rho in (1.0, 0.0):
        applied, tau, power = kernels.actuation(wrench, rho, jac, jbar, g, q, dq, mass, q0, 20.0, limits)
        np.testing.assert_array_equal(applied, rho * wrench)
        np.testing.assert_array_equal(
            tau, kernels.joint_torques(jac, jbar, g, applied, q, dq, mass, q0, 20.0, limits)
        )
        assert power == pytest.approx(float(dq @ (tau - g)), rel=1e-12)
        assert power == kernels.controller_power(dq, tau, g)
    nan = kernels.actuation(wrench * np.nan, 1.0, jac, jbar, g, q, dq, mass, q0, 20.0, limits)
    assert np.isnan(nan[1]).all() and np.isnan(nan[2])


@pytest.mark.parametrize("n_bos", [1, 5])
def test_step_row_is_the_step_record_concatenated(n_bos: int) -> None:
    """The loop's one-call /step row holds each field of StepRecord where step_fields says."""
    rng = np.random.default_rng(n_bos)
    fields = step_fields(n_bos)
    values = {name: rng.normal(size=size) for name, size in fields.items()}
    rotation = kernels.axis_angle_matrix(rng.normal(size=3))
    values["ref_pose"] = np.concatenate((values["ref_pose"][:3], orientation_error(rotation, ROT_TOOL_DOWN)))
    values["active_bo"] = np.array([float(n_bos - 1)])
    row = np.full(sum(fields.values()), np.nan)
    v = values
    kernels.step_row(
        row,
        step_starts(n_bos),
        v["pqm"],
        v["wrench_cmd"],
        v["wrench_applied"],
        v["wrench_ext_est"],
        v["wrench_true"],
        v["weights"],
        v["active_bo"][0],
        *v["detector"],
        *v["tank"],
        v["q"],
        v["dq"],
        v["tau"],
        np.ascontiguousarray(v["ref_pose"][:3]),
        rotation,
        ROT_TOOL_DOWN,
        v["wrench_target"],
    )
    np.testing.assert_array_equal(row, np.concatenate(StepRecord(**values)))


# --- the BOs' references, compiled: the same bits as their numpy transcription ----------------


def _smoothstep(t_s: float, duration_s: float) -> float:
    u = min(1.0, max(0.0, t_s / duration_s))
    return u * u * (3.0 - 2.0 * u)


def _down(force_n: float) -> np.ndarray:
    return np.array([0.0, 0.0, -force_n, 0.0, 0.0, 0.0])


def _numpy_reference(bo: Any, t_s: float, ctx: Any) -> tuple[np.ndarray, ...]:
    """x_d, R_d, x_dot_d, x_ddot_d and f_d as Python floats and numpy arrays (the generators
    before 2026-12-17)."""
    import math

    from blendctl.control.bos import min_jerk
    from blendctl.control.poses import axis_angle_matrix

    zero = np.zeros(6)
    if bo.kind == "move_to_pose":
        s, ds, dds = min_jerk(t_s, bo.duration_s)
        delta = ctx.goal_position + np.asarray(bo.offset_m) - ctx.start_position
        pose = kernels.interpolated_pose(
            ctx.start_position, ctx.start_rotation, delta, ctx.start_to_goal_rotvec, s, ds, dds
        )
        return (*pose, zero)
    if bo.kind == "establish_contact":
        v, ramp_s = bo.approach_speed_m_s, 0.2
        if t_s < ramp_s:
            travel, speed = v * t_s * t_s / (2.0 * ramp_s), v * t_s / ramp_s
        else:
            travel, speed = v * (t_s - 0.5 * ramp_s), v
        if travel >= bo.max_travel_m:
            travel, speed = bo.max_travel_m, 0.0
        position = ctx.start_position - np.array([0.0, 0.0, travel])
        return position, ctx.goal_rotation, np.array([0.0, 0.0, -speed, 0.0, 0.0, 0.0]), zero, zero
    if bo.kind in ("find_socket", "find_hole"):
        b = bo.pitch_m / (2.0 * math.pi)
        theta = math.sqrt(2.0 * bo.speed_m_s * max(t_s, 0.0) / b)
        r = b * theta
        if r > bo.max_radius_m:
            t_edge = (bo.max_radius_m / b) ** 2 * b / (2.0 * bo.speed_m_s)
            theta = bo.max_radius_m / b + bo.speed_m_s * (t_s - t_edge) / bo.max_radius_m
            r = bo.max_radius_m
        offset = np.array([r * math.cos(theta), r * math.sin(theta), 0.0])
        wrench = _down(bo.force_n * _smoothstep(t_s, bo.force_ramp_s))
        return ctx.start_position + offset, ctx.goal_rotation, zero, zero, wrench
    assert bo.kind in ("insert", "plug")
    sp = ctx.start_position
    position = np.array([sp[0], sp[1], ctx.goal_position[2] - bo.depth_m])
    a = bo.wiggle.amplitude_rad * _smoothstep(t_s, 0.5)
    w = 2.0 * math.pi * bo.wiggle.frequency_hz * t_s
    tilt = axis_angle_matrix(np.array([a * math.sin(w), a * math.cos(w) - a, 0.0]))
    wrench = _down(bo.force_n * _smoothstep(t_s, bo.force_ramp_s))
    return position, kernels.mat_mat(tilt, ctx.goal_rotation), zero, zero, wrench


@pytest.mark.parametrize("process", ["usb", "peg-lt", "peg-ht"])
def test_compiled_references_are_their_numpy_transcription_bit_for_bit(process: str) -> None:
    """Every BO's reference over its ramps, the spiral beyond its radius included, equals the
    numpy transcription in every bit (the golden runs depend on it)."""
    from blendctl.control.bos import BOContext, reference
    from blendctl.control.poses import axis_angle_matrix
    from blendctl.recipe import load_recipe, resolve_process

    recipe = load_recipe(resolve_process(process))
    rng = np.random.default_rng(7)
    goal_rotation = kernels.mat_mat(axis_angle_matrix(np.array([np.pi, 0.0, 0.0])), np.eye(3))
    start_rotation = kernels.mat_mat(axis_angle_matrix(rng.normal(size=3) * 0.05), goal_rotation)
    ctx = BOContext(
        np.array([0.51, -0.02, 0.31]) + rng.normal(size=3) * 1e-3,
        start_rotation,
        np.array([0.5, 0.01, 0.1]),
        goal_rotation,
    )
    times = np.concatenate([np.linspace(0.0, 1.0, 401), np.linspace(1.0, 40.0, 157), [-0.0, 1e-9]])
    beyond = 0
    for bo in recipe.bos:
        if bo.kind not in ("move_to_pose", "establish_contact", "find_socket", "find_hole", "insert", "plug"):
            continue
        for t in times:
            ref = reference(bo, float(t), ctx)
            for got, want in zip(ref, _numpy_reference(bo, float(t), ctx), strict=True):
                assert got.tobytes() == want.tobytes(), (bo.kind, t)
            if bo.kind.startswith("find_"):
                beyond += bool(np.hypot(*(ref.position - ctx.start_position)[:2]) >= bo.max_radius_m * 0.999)
    if any(bo.kind.startswith("find_") for bo in recipe.bos):
        assert beyond > 0  # the branch beyond the spiral's radius was compared too


def test_a_recovery_move_rises_straight_up_then_runs_the_line() -> None:
    """Entered with ``retreat_m`` (a recovery), move-to-pose first rises straight up by that much
    over RETREAT_S, holding x, y and the orientation, then runs the same line as from the risen
    start; without it the reference is the line from the start (the paper's BO1)."""
    from blendctl.control.bos import RETREAT_S, BOContext, move_to_pose
    from blendctl.recipe import load_recipe, resolve_process

    bo = load_recipe(resolve_process("usb")).bos[0]
    start, goal, rot = np.array([0.43, 0.05, 0.03]), np.array([0.42, 0.08, 0.04]), np.eye(3)
    plain = BOContext(start, rot, goal, rot)
    rising = BOContext(start, rot, goal, rot, retreat_m=0.02)
    risen = BOContext(start + np.array([0.0, 0.0, 0.02]), rot, goal, rot)
    heights = []
    for t in np.linspace(0.0, RETREAT_S, 21):
        ref = move_to_pose(bo, float(t), rising)
        np.testing.assert_array_equal(ref.position[:2], start[:2])
        np.testing.assert_array_equal(ref.rotation, rot)
        assert ref.velocity[0] == ref.velocity[1] == 0.0
        heights.append(ref.position[2])
    assert heights[0] == start[2] and np.all(np.diff(heights) >= 0.0)
    assert heights[-1] == pytest.approx(start[2] + 0.02, abs=1e-12)
    for t in (0.0, 0.7, 1.5, bo.duration_s, bo.duration_s + 1.0):
        after, line = move_to_pose(bo, RETREAT_S + t, rising), move_to_pose(bo, t, risen)
        np.testing.assert_allclose(after.position, line.position, atol=1e-12)
        np.testing.assert_allclose(after.velocity, line.velocity, atol=1e-12)
    np.testing.assert_allclose(move_to_pose(bo, 0.0, plain).position, start, atol=1e-12)
