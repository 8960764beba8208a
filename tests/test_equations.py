"""Equation-level unit tests against hand-computed values: (4)-(5), (8)-(9), (14)-(17), (20), (25)-(27)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from states import DOWN, make_state

from blendctl import recipe as rc
from blendctl.control.blend import blend_alpha, blend_weights, blended_wrench, normalised_blend_time
from blendctl.control.poses import axis_angle_matrix, orientation_error, rotation_vector
from blendctl.control.pqm import N_PQM, PQM_NAMES, pqm_vector
from blendctl.control.tank import controller_power, tank_power, tank_step, valve
from blendctl.control.ufic import (
    Reference,
    UficGains,
    descent_integral_limits,
    joint_torques,
    pose_integral_limits,
    ufic,
)
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.sequencer import gains_of


def gains(**overrides: object) -> UficGains:
    fields: dict[str, object] = dict(
        stiffness=np.array([700.0, 700.0, 700.0, 50.0, 50.0, 50.0]),
        damping=None,
        damping_ratio=1.0,
        min_damping=np.zeros(6),
        force_p=0.5,
        force_i=0.5,
        integral_limit=20.0,
    )
    fields.update(overrides)
    return UficGains(**fields)  # type: ignore[arg-type]


# --- poses ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 1e-8, 0.3, 2.0, math.pi - 1e-3, math.pi - 1e-6, math.pi])
def test_rotation_vector_matches_scipy(angle: float) -> None:
    axis = np.array([0.962, -0.275, -0.002])
    axis /= np.linalg.norm(axis)
    rot = Rotation.from_rotvec(axis * angle).as_matrix()
    ours = rotation_vector(rot)
    ref = Rotation.from_matrix(rot).as_rotvec()
    if angle > math.pi - 1e-3:  # axis sign is ambiguous at pi: compare the rotations instead
        assert np.allclose(axis_angle_matrix(ours), rot, atol=1e-6)
    else:
        assert np.allclose(ours, ref, atol=1e-9)


def test_orientation_error_is_rotvec_of_rd_rt() -> None:
    rot = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    rot_d = Rotation.from_rotvec([0.05, 0.1, -0.1]).as_matrix()
    expected = Rotation.from_matrix(rot_d @ rot.T).as_rotvec()
    assert np.allclose(orientation_error(rot_d, rot), expected, atol=1e-12)


# --- UFIC (4)-(5) -----------------------------------------------------------------------------------


def test_impedance_term_4_hand_computed() -> None:
    # x~ = (0.01, -0.02, 0.005) m, rotation error 0.1 rad about x; twist (0.1, 0, 0, 0, 0, 0.2).
    state = make_state(twist=np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.2]))
    ref_rot = axis_angle_matrix(np.array([0.1, 0.0, 0.0])) @ DOWN
    ref = Reference(np.array([0.41, -0.02, 0.205]), ref_rot, np.zeros(6), np.zeros(6), np.zeros(6))
    out = ufic(state, ref, gains(force_p=0.0, force_i=0.0), np.zeros(6), 0.001)
    # D = 2 sqrt(Lambda_ii K_ii) with Lambda = 4 I: sqrt(4*700)*2 = 105.83, sqrt(4*50)*2 = 28.28
    d_t, d_r = 2 * math.sqrt(4 * 700), 2 * math.sqrt(4 * 50)
    expected = np.array([700 * 0.01 - d_t * 0.1, 700 * -0.02, 700 * 0.005, 50 * 0.1, 0.0, -d_r * 0.2])
    assert np.allclose(out.wrench_impedance, expected, atol=1e-9)
    assert np.allclose(out.wrench_force, 0.0)
    assert np.allclose(out.wrench, out.wrench_impedance + out.wrench_force)  # (3)


def test_impedance_feedforward_uses_cartesian_inertia() -> None:
    state = make_state()
    acc = np.array([1.0, 0.0, -2.0, 0.0, 0.5, 0.0])
    ref = Reference(state.position.copy(), DOWN.copy(), np.zeros(6), acc, np.zeros(6))
    out = ufic(state, ref, gains(force_p=0.0, force_i=0.0), np.zeros(6), 0.001)
    assert np.allclose(out.wrench_impedance, 4.0 * acc)  # M_C x_ddot_d with M_C = 4 I


def test_force_term_5_hand_computed() -> None:
    # f_d = -10 N z (push down); the robot exerts -f_ext = -6 N z: error -4 N z.
    state = make_state(wrench_ext=np.array([0.0, 0.0, 6.0, 0.0, 0.0, 0.0]))
    f_d = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    ref = Reference(state.position.copy(), DOWN.copy(), np.zeros(6), np.zeros(6), f_d)
    integral0 = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    out = ufic(state, ref, gains(stiffness=np.zeros(6)), integral0, 0.01)
    # integral = -1 + (-4)(0.01) = -1.04; f_frc = -10 + 0.5(-4) + 0.5(-1.04) = -12.52
    assert out.force_integral[2] == pytest.approx(-1.04)
    assert out.wrench_force[2] == pytest.approx(-12.52)
    assert np.allclose(np.delete(out.wrench_force, 2), 0.0)


def test_force_integral_is_clamped() -> None:
    state = make_state()
    f_d = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    ref = Reference(state.position.copy(), DOWN.copy(), np.zeros(6), np.zeros(6), f_d)
    out = ufic(state, ref, gains(integral_limit=2.0), np.array([0, 0, -100.0, 0, 0, 0]), 0.001)
    assert out.force_integral[2] == pytest.approx(-4.0)  # |K_i * integral| <= 2 N


def test_explicit_damping_and_floor() -> None:
    state = make_state(twist=np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    ref = Reference(state.position.copy(), DOWN.copy(), np.zeros(6), np.zeros(6), np.zeros(6))
    g = gains(stiffness=np.zeros(6), min_damping=np.array([0, 0, 30.0, 0, 0, 0]), force_p=0, force_i=0)
    assert ufic(state, ref, g, np.zeros(6), 0.001).wrench[2] == pytest.approx(-30.0)
    g2 = gains(damping=np.full(6, 12.0), force_p=0, force_i=0)
    assert ufic(state, ref, g2, np.zeros(6), 0.001).wrench[2] == pytest.approx(-12.0)


def test_null_space_posture_does_not_act_on_the_tool() -> None:
    state = make_state(q=np.full(7, 0.3), dq=np.full(7, 0.1))
    wrench = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    limits = np.full(7, 1e6)
    tau = joint_torques(state, wrench, np.zeros(7), 10.0, limits)
    # The dynamically consistent projection: Jbar^T tau recovers exactly the task wrench.
    assert np.allclose(state.jbar.T @ tau, wrench, atol=1e-9)
    tau_free = joint_torques(state, wrench, state.q, 0.0, limits)
    assert np.allclose(tau_free, state.jacobian.T @ wrench)  # (6) without posture and gravity


def test_torques_are_clipped_to_limits() -> None:
    state = make_state()
    limits = np.array([87.0] * 4 + [12.0] * 3)
    tau = joint_torques(state, np.full(6, 1e5), state.q, 0.0, limits)
    assert np.all(np.abs(tau) <= limits + 1e-12)


# --- PQMs (7)-(9) -------------------------------------------------------------------------------------


def test_pqm_vector_layout_and_energies() -> None:
    twist = np.array([0.3, -0.4, 0.0, 0.1, 0.2, 0.3])
    state = make_state(twist=twist, wrench_ext=np.arange(6, dtype=float))
    goal = np.array([0.4, 0.1, 0.15])
    s = pqm_vector(state, goal, 0.5)
    assert s.shape == (N_PQM,) and len(PQM_NAMES) == 32
    assert np.allclose(s[0:3], state.position)
    assert np.allclose(s[3:6], 0.0)  # tool exactly down
    assert np.allclose(s[6:12], twist)
    assert np.allclose(s[12:18], np.arange(6))
    assert np.allclose(s[18:25], np.arange(7))
    assert np.allclose(s[25:28], [0.0, -0.1, 0.05])
    assert s[28] == pytest.approx(math.sqrt(0.1**2 + 0.05**2))
    assert s[29] == pytest.approx(0.5 * 0.5 * (0.09 + 0.16))  # (8): 1/2 m v^T v = 0.0625 J
    assert s[30] == pytest.approx(0.5 * 9.81 * 0.05)  # (9): m g dz = 0.24525 J
    assert s[31] == pytest.approx(0.0)  # no vertical speed


# --- blending (14)-(20) ----------------------------------------------------------------------------------


def test_blend_time_and_alpha_hand_computed() -> None:
    assert normalised_blend_time(2.25, 2.0, 0.5) == pytest.approx(0.5)  # (14)
    assert blend_alpha(0.5, 10.0) == pytest.approx(0.5)  # (15) midpoint
    assert blend_alpha(0.25, 10.0) == pytest.approx(1.0 / (1.0 + math.exp(2.5)))  # 0.0758582
    assert blend_alpha(0.75, 10.0) == pytest.approx(1.0 / (1.0 + math.exp(-2.5)))
    assert blend_alpha(-0.1, 10.0) == 0.0 and blend_alpha(1.0, 10.0) == 1.0


def test_weights_complementary_bounded_and_summing_to_one_through_a_blend() -> None:
    previous = 0.0
    for t_norm in np.linspace(-0.2, 1.2, 141):
        alpha = blend_alpha(float(t_norm), 8.0)
        w = blend_weights(5, 1, alpha)
        assert np.all((w >= 0.0) & (w <= 1.0))
        assert w.sum() == pytest.approx(1.0)
        assert w[1] == pytest.approx(1.0 - alpha) and w[2] == pytest.approx(alpha)  # (16)-(17)
        assert w[0] == 0.0 and w[3] == 0.0 and w[4] == 0.0  # all others zero
        assert alpha >= previous  # monotone
        previous = alpha
    assert np.allclose(blend_weights(3, 2, 0.4), [0.0, 0.0, 1.0])  # last BO: nothing to blend into


def test_blended_wrench_20() -> None:
    wrenches = np.array([[1.0, 0, 0, 0, 0, 0], [0, 2.0, 0, 0, 0, 0], [0, 0, 3.0, 0, 0, 0]])
    w = blend_weights(3, 0, 0.25)
    assert np.allclose(blended_wrench(w, wrenches), [0.75, 0.5, 0.0, 0, 0, 0])


@pytest.mark.parametrize("n_bos", [2, 3, 5])
def test_blended_wrench_sums_in_bo_order_bit_for_bit(n_bos: int) -> None:
    # (20) in one fixed order, the same on every CPU: ((w_0 f_0 + w_1 f_1) + w_2 f_2) + ..., each
    # product and sum rounded on its own (no fused multiply-add), as numpy's elementwise ufuncs do
    rng = np.random.default_rng(n_bos)
    for _ in range(200):
        wrenches = rng.normal(0.0, 30.0, (n_bos, 6))
        w = rng.uniform(0.0, 1.0, n_bos)
        expected = np.zeros(6)
        for k in range(n_bos):
            expected = expected + w[k] * wrenches[k]
        assert blended_wrench(w, wrenches).tobytes() == expected.tobytes()


# --- energy tank (25)-(27) ---------------------------------------------------------------------------------


def test_tank_drains_with_injected_power_and_refills_with_braking() -> None:
    twist = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    push = np.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert tank_power(twist, push) == pytest.approx(1.0)  # P = xdot^T f' = 1 W
    s = tank_step(1.0, 1.0, 0.001, None)  # (25): 1 J - 1 W * 1 ms
    assert s.energy_j == pytest.approx(0.999) and s.valve == 1.0
    s = tank_step(1.0, -1.0, 0.001, None)  # braking refills
    assert s.energy_j == pytest.approx(1.001)
    assert tank_step(1.0, -1.0, 0.001, 1.0005).energy_j == pytest.approx(1.0005)  # cap


def test_controller_power_is_25_plus_the_null_space_and_clipping() -> None:
    state = make_state(q=np.full(7, 0.3), dq=np.linspace(-0.2, 0.3, 7))
    twist = state.jacobian @ state.dq  # x_dot = J q_dot
    wrench = np.array([3.0, -2.0, 5.0, 0.1, 0.2, -0.3])
    free = np.full(7, 1e6)
    # Without posture term and clipping, q_dot^T (tau - g) is exactly x_dot^T f' of (25).
    tau = joint_torques(state, wrench, state.q, 0.0, free)
    assert controller_power(state.dq, tau, state.gravity_torque) == pytest.approx(tank_power(twist, wrench))
    # The posture term's power is counted on top: q_dot^T N^T tau_posture.
    tau_p = joint_torques(state, wrench, np.zeros(7), 10.0, free)
    extra = float(state.dq @ (tau_p - tau))
    assert abs(extra) > 1e-6
    assert controller_power(state.dq, tau_p, state.gravity_torque) == pytest.approx(
        tank_power(twist, wrench) + extra
    )
    # Clipped torques: the tank counts what is applied, not the wrench that was asked for.
    limits = np.full(7, 0.5)
    tau_c = joint_torques(state, 100.0 * wrench, state.q, 0.0, limits)
    assert np.all(np.abs(tau_c) <= limits)
    assert not np.isclose(
        controller_power(state.dq, tau_c, state.gravity_torque), tank_power(twist, 100.0 * wrench)
    )


def test_valve_26_closes_at_zero() -> None:
    assert valve(0.5) == 1.0 and valve(0.0) == 0.0 and valve(-1e-9) == 0.0
    s = tank_step(0.0005, 1.0, 0.001, None)
    assert s.energy_j < 0.0 and s.valve == 0.0  # (27): rho = 0 gates f'_ctrl from here on


def test_pose_integral_limits_hand_computed() -> None:
    # move-to-pose: K 700 N/m, 50 Nm/rad; tolerance 2 mm (3D) and 0.05 rad: b = K tol / (2 sqrt 3)
    k = np.array([700.0, 700.0, 700.0, 50.0, 50.0, 50.0])
    limits = pose_integral_limits(k, 0.002, 0.05)
    assert limits[:3] == pytest.approx(np.full(3, 700 * 0.002 / (2 * math.sqrt(3))))  # 0.404 N
    assert limits[3:] == pytest.approx(np.full(3, 50 * 0.05 / (2 * math.sqrt(3))))  # 0.722 Nm
    # an xy tolerance with its own height bound; an axis without stiffness has no pose to hold
    split = pose_integral_limits(np.array([300.0, 300.0, 0.0, 5.0, 5.0, 5.0]), 0.001, 0.05, 0.004)
    assert split[:2] == pytest.approx(np.full(2, 300 * 0.001 / (2 * math.sqrt(2))))
    assert split[2] == math.inf


def test_a_wound_up_pose_integral_keeps_the_pose_within_half_its_tolerance() -> None:
    # The windup: f_ext pushes the robot for 20 s (a stalled plug, a peg pulled out against
    # friction), then the tool is free (f_ext = 0) and at rest. The integral stops changing, and
    # K x~ + K_i integral = 0 sets the offset x~ from the target the BO settles at.
    k = np.array([700.0, 700.0, 700.0, 50.0, 50.0, 50.0])
    tol_m, tol_rad = 0.002, 0.05
    state = make_state(wrench_ext=np.array([6.0, -6.0, 6.0, 1.0, 1.0, -1.0]))
    ref = Reference(state.position.copy(), DOWN.copy(), np.zeros(6), np.zeros(6), np.zeros(6))
    bounded = gains(stiffness=k, axis_limits=pose_integral_limits(k, tol_m, tol_rad))
    integral, unbounded = np.zeros(6), np.zeros(6)
    for _ in range(20000):
        integral = ufic(state, ref, bounded, integral, 0.001).force_integral
    unbounded = ufic(state, ref, gains(stiffness=k), unbounded, 20.0).force_integral
    offset = 0.5 * integral / k  # x~ = K_i integral / K (sign aside), K_i = 0.5
    assert math.hypot(*offset[:3]) == pytest.approx(tol_m / 2)  # saturated on every axis: exactly half
    assert math.hypot(*offset[3:]) == pytest.approx(tol_rad / 2)
    # without the bound, only the 20 N integral_limit: 20 N / 700 N/m = 29 mm per axis
    assert math.hypot(*(0.5 * unbounded[:3] / k[:3])) > 10 * tol_m


def test_descent_integral_limits_bound_only_the_sideways_axes() -> None:
    # establish contact after an approach held to 0.5 mm: b_x = b_y = K tol / sqrt 2; z, rotation: none
    k = np.array([700.0, 700.0, 700.0, 50.0, 50.0, 50.0])
    limits = descent_integral_limits(k, 0.0005)
    assert limits[:2] == pytest.approx(np.full(2, 700 * 0.0005 / math.sqrt(2)))  # 0.247 N
    assert (limits[2:] == math.inf).all()
    # a push of 25 N for 0.14 s gathers 3.5 N s; bounded, the landing's offset stays within tol
    push = make_state(wrench_ext=np.array([25.0, -25.0, 0.0, 0.0, 0.0, 0.0]))
    ref = Reference(push.position.copy(), DOWN.copy(), np.zeros(6), np.zeros(6), np.zeros(6))
    integral = np.zeros(6)
    for _ in range(140):
        integral = ufic(push, ref, gains(stiffness=k, axis_limits=limits), integral, 0.001).force_integral
    assert math.hypot(*(0.5 * integral[:2] / k[:2])) == pytest.approx(0.0005)  # saturated: exactly tol


def test_establish_contact_after_a_pose_move_gets_the_descent_bound() -> None:
    recipe = load_recipe(recipes_dir() / "screw-small.yaml")
    bos = recipe.bos
    approach = bos[0].termination.condition
    assert isinstance(approach, rc.PoseReached)
    ec = gains_of(bos[1].gains, bos[1].termination.condition, approach)
    expected = descent_integral_limits(np.asarray(bos[1].gains.stiffness), approach.tolerance_m)
    assert ec.axis_limits is not None and np.array_equal(ec.axis_limits, expected)
    assert gains_of(bos[1].gains, bos[1].termination.condition).axis_limits is None  # no approach: none
    assert gains_of(bos[2].gains, bos[2].termination.condition).axis_limits is None  # a search: none
