"""The compiled step (blendctl.control.kernels): the written-out dense products against numpy, the
/step row against the StepRecord it packs."""

from __future__ import annotations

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
