"""Physics cross-checks: pinocchio and MuJoCo see the same robot; the f_ext observer is right."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from blendctl.control.bos import smoothstep
from blendctl.control.pqm import pqm_vector
from blendctl.control.ufic import Reference, UficGains, joint_torques, ufic
from blendctl.dynamics import MomentumObserver, PandaDynamics
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.robot import TORQUE_LIMITS_NM
from blendctl.sim.scene import World, build_world
from blendctl.trial import READY_Q as READY

READY_Q = np.array(READY)


@pytest.fixture(scope="module", params=["peg_6mm", "usb_plug"])
def world_and_dyn(request: pytest.FixtureRequest):
    world = build_world(request.param, "plate", FixturePose((0.45, 0.0, 0.05)), 0.9, 0.001)
    return world, PandaDynamics(world.urdf_xml)


def test_pinocchio_and_mujoco_agree_at_random_configurations(world_and_dyn) -> None:
    world, dyn = world_and_dyn
    model, data = world.model, world.data
    rng = np.random.default_rng(7)
    lo, hi = dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit
    for _ in range(20):
        q = rng.uniform(lo, hi)
        data.qpos[:7] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mass_mj = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, mass_mj)
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacBody(model, data, jp, jr, world.tip_body_id)
        mass, _minv, _cor, grav, jac, _jdot, placement = dyn.compute(q, np.zeros(7))
        assert np.abs(mass - mass_mj).max() < 1e-8
        assert np.abs(jac - np.vstack((jp, jr))).max() < 1e-8
        assert np.abs(grav - data.qfrc_bias[:7]).max() < 1e-8
        assert np.abs(placement[:3, 3] - data.xpos[world.tip_body_id]).max() < 1e-8


def test_cartesian_terms_are_consistent(world_and_dyn) -> None:
    _world, dyn = world_and_dyn
    q = READY_Q + 0.1
    dq = np.linspace(-0.3, 0.3, 7)
    terms = dyn.compute(q, dq)
    observer = MomentumObserver(200.0, 0.001)  # its first step: tau_ext = 0
    goal = np.array([0.5, 0.0, 0.1])
    state, pqm, finite = dyn.snapshot(
        0.0, q, dq, np.zeros(7), terms, observer, np.zeros(6), np.zeros(6), goal, 0.2
    )
    # the PQMs of the same call are those of the snapshot, bit for bit
    assert finite and np.array_equal(pqm, pqm_vector(state, goal, 0.2))
    mass, minv, _cor, grav, jac, jdot, _ = terms
    assert np.allclose(minv @ mass, np.eye(7), atol=1e-9)
    assert np.allclose(state.lambda_c, np.linalg.inv(jac @ np.linalg.inv(mass) @ jac.T), atol=1e-9)
    assert np.allclose(jac @ state.jbar, np.eye(6), atol=1e-9)  # Jbar is a right inverse of J
    assert np.allclose(state.twist, jac @ dq)
    assert np.allclose(state.gravity_wrench, state.jbar.T @ grav)
    # C_C v computed without forming C_C equals the matrix form of (1).
    v = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2])
    assert np.allclose(state.coriolis_c_times(v), state.coriolis_c @ v, atol=1e-10)
    # Jdot matches a finite difference of J along q_dot.
    h = 1e-6
    jac_h = dyn.compute(q + h * dq, dq)[4]
    assert np.allclose((jac_h - jac) / h, jdot, atol=1e-5)


def _press(world, dyn, force_n: float, noise_n: float, seconds: float, force_gain: float = 0.5):
    """Press the tool on the plate with f_d = force_n under UFIC; return estimated and true wrenches."""
    model, data = world.model, world.data
    data.qpos[:7] = READY_Q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    observer = MomentumObserver(200.0, model.opt.timestep)
    gains = UficGains(
        stiffness=np.array([700.0, 700.0, 0.0, 50.0, 50.0, 50.0]),
        damping=None,
        damping_ratio=1.0,
        min_damping=np.array([0.0, 0.0, 40.0, 0.0, 0.0, 0.0]),
        force_p=force_gain,
        force_i=force_gain,
        integral_limit=20.0,
    )
    rng = np.random.default_rng(3)
    tau_applied = np.zeros(7)
    integral = np.zeros(6)
    est, true = [], []
    start = None
    dt = model.opt.timestep
    for k in range(int(seconds / dt)):
        t = k * dt
        q, dq = data.qpos[:7].copy(), data.qvel[:7].copy()
        terms = dyn.compute(q, dq)
        noise = np.concatenate((rng.normal(0, noise_n, 3), np.zeros(3)))
        state, _, _ = dyn.snapshot(
            t, q, dq, tau_applied, terms, observer, noise, np.zeros(6), np.zeros(3), 0.2
        )
        if start is None:
            start = (state.position.copy(), state.rotation.copy())
        wrench_d = np.array([0.0, 0.0, -force_n * smoothstep(t, 0.5), 0.0, 0.0, 0.0])
        ref = Reference(start[0], start[1], np.zeros(6), np.zeros(6), wrench_d)
        out = ufic(state, ref, gains, integral, dt)
        integral = out.force_integral
        tau = joint_torques(state, out.wrench, READY_Q, 5.0, np.asarray(TORQUE_LIMITS_NM))
        data.ctrl[:7] = tau
        mujoco.mj_step(model, data)
        tau_applied = tau
        est.append(state.wrench_ext.copy())
        true.append(world.true_contact_wrench()[0])
    return np.array(est), np.array(true)


def _plate_under_tip() -> tuple[World, PandaDynamics]:
    """A plate 3 mm below the ready pose's tool tip, so contact is made within a few mm."""
    probe = build_world("peg_6mm", "plate", FixturePose((0.45, 0.0, 0.05)), 0.9, 0.001)
    probe.data.qpos[:7] = READY_Q
    mujoco.mj_forward(probe.model, probe.data)
    tip = probe.data.xpos[probe.tip_body_id].copy()
    world = build_world("peg_6mm", "plate", FixturePose((tip[0], tip[1], tip[2] - 0.003)), 0.9, 0.001)
    return world, PandaDynamics(world.urdf_xml)


def test_fext_estimate_matches_true_contact_wrench_in_steady_contact() -> None:
    world, dyn = _plate_under_tip()
    est, true = _press(world, dyn, 10.0, 0.0, 3.0)
    steady = slice(-500, None)
    # On the robot the plate pushes up: +10 N along z.
    assert abs(true[steady, 2].mean() - 10.0) < 1.0
    err = np.abs(est[steady, :3] - true[steady, :3])
    assert err.max() < 1.0, f"f_ext estimate off by {err.max():.3f} N"


def test_fext_noise_matches_configured_level() -> None:
    world, dyn = _plate_under_tip()
    sigma = 0.5
    # Force feedback off (K_p = K_i = 0, feed-forward f_d only) so the noise does not shake the
    # robot: what remains between estimate and truth is the configured sensor noise.
    est, true = _press(world, dyn, 10.0, sigma, 3.0, force_gain=0.0)
    residual = est[-1500:, :3] - true[-1500:, :3]
    measured = residual.std(axis=0)
    assert np.all(np.abs(measured - sigma) < 0.2 * sigma), f"noise std {measured} vs configured {sigma}"
