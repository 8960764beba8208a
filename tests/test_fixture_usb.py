"""Physics of the USB-A socket: mating forces within USB 2.0's limits, the latch, the flags; end to end.

The socket is tested with a free plug body (the ``usb_plug`` tool geometry on a slide joint
along the socket axis) in a tiny scene built from the fixture itself, so the forces are the
socket's alone, without the arm's dynamics. The retention scales are the recipe's range.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest

from blendctl.errors import ModelError
from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.sim.contacts import contact_wrench
from blendctl.sim.fixtures.base import FIXTURE_GROUP, FixturePose
from blendctl.sim.fixtures.usb import (
    CAVITY_HALF_Y_M,
    FULL_DEPTH_M,
    PLUGGED_DEPTH_M,
    SOCKET_YAW_RAD,
    TAB_DEPTH_M,
    TAB_FRICTION,
    TAB_PRELOAD_M,
    TAB_PROTRUSION_M,
    TAB_STIFFNESS_N_M,
    UsbSocket,
)
from blendctl.sim.scene import CONTACT_SOLREF, build_world, configure
from blendctl.sim.tools import TOOLS

DT_S = 0.001
PLUG_MASS_KG = 0.3
POSE = FixturePose((0.40, 0.0, 0.05), SOCKET_YAW_RAD)
INSERTION_MAX_N = 35.0
"""USB 2.0 sec. 6.7, Table 6-7: insertion force of a Series A/B connector at most [N]."""
EXTRACTION_MIN_N = 10.0
"""USB 2.0 sec. 6.7, Table 6-7: extraction force at least [N]."""
USB_TEST_RATE_M_S = 0.0002
"""Table 6-7 measures both at no more than 12.5 mm/min; 0.2 mm/s is 12 mm/min [m/s]."""
RETENTION_LO, RETENTION_HI = load_recipe(recipes_dir() / "usb.yaml").simulation.randomisation.retention_scale
SCALES = (RETENTION_LO, 1.0, RETENTION_HI)


@dataclass
class PlugScene:
    """The socket and a free plug whose tip slides along the socket's z (joint ``z``)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    socket: UsbSocket
    tool_mask: np.ndarray
    fixture_mask: np.ndarray

    def depth_m(self) -> float:
        """Plug-tip depth below the mouth, in the socket frame [m]."""
        return -float(self.socket.tip_in_socket(self.data)[2])

    def flags(self) -> dict[str, bool]:
        """The socket's flags, with the true normal force of the plug on the socket."""
        _, normal_n, _ = contact_wrench(
            self.data, self.tool_mask, ~self.tool_mask, self.fixture_mask, np.zeros(3)
        )
        flags = self.socket.flags(self.model, self.data, normal_n)
        assert {type(v) for v in flags.values()} == {bool}, flags  # the truth passes them on as is
        return flags


def plug_scene(
    start_height_m: float = 0.002,
    lateral_m: tuple[float, float] = (0.0, 0.0),
    xy_free: bool = False,
    retention_scale: float = 1.0,
    pose: FixturePose = POSE,
) -> PlugScene:
    """The socket at ``pose`` plus a plug pointing down its axis, tip ``start_height`` above the mouth.

    The plug's joints are expressed in the socket frame: ``z`` (up) and, with ``xy_free``,
    ``x`` and ``y`` slides. ``lateral`` offsets the plug in the socket frame [m]. No gravity:
    the probes below apply every force themselves.
    """
    spec = mujoco.MjSpec()
    configure(spec, DT_S)
    spec.option.gravity = np.zeros(3)
    socket = UsbSocket()
    socket.retention_scale = retention_scale
    socket.add_to(spec, pose, 0.4, CONTACT_SOLREF)
    frame = spec.worldbody.add_body()  # socket-aligned frame that carries the plug's joints
    frame.pos = np.array(pose.position_m)
    frame.quat = pose.quaternion_wxyz()
    parent = frame
    axes = [("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0))] if xy_free else []
    # the plug body is turned upside down (below), so its z slide axis (0, 0, -1) is the socket's +z
    for name, axis in [*axes, ("z", (0.0, 0.0, -1.0))]:
        body = parent.add_body()
        body.name = "tool_tip" if name == "z" else f"carriage_{name}"
        body.mass, body.inertia, body.explicitinertial = PLUG_MASS_KG, np.full(3, 1e-4), True
        joint = body.add_joint()
        joint.name, joint.type, joint.axis = name, mujoco.mjtJoint.mjJNT_SLIDE, np.array(axis)
        parent = body
    parent.pos = np.array([lateral_m[0], lateral_m[1], start_height_m])
    parent.quat = np.array([0.0, 1.0, 0.0, 0.0])  # half-turn about x: tool z points down
    for i, g in enumerate(TOOLS["usb_plug"].geoms):
        geom = parent.add_geom()
        geom.name = f"tool_{i}"
        geom.type = mujoco.mjtGeom.mjGEOM_BOX if g.shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
        geom.size, geom.pos = np.array(g.size_m), np.array(g.center_in_tip_m)
        geom.friction = np.array([0.4, 0.005, 0.0001])
        geom.solref = np.array(CONTACT_SOLREF)
        geom.group = 1
    model = spec.compile()
    data = mujoco.MjData(model)
    socket.bind(model)
    mujoco.mj_forward(model, data)
    return PlugScene(model, data, socket, model.geom_group == 1, model.geom_group == FIXTURE_GROUP)


@dataclass
class Sweep:
    """A servo stroke of the plug: per step tip height [m], servo force [N] (+ = up) and flags."""

    heights_m: np.ndarray
    forces_n: np.ndarray
    flags: list[dict[str, bool]]


def servo_sweep(scene: PlugScene, path_m: np.ndarray, with_flags: bool = True) -> Sweep:
    """Drive the plug tip height (socket frame) along ``path`` with a stiff servo.

    The servo force is what the plug needs to follow the path quasi-statically. The socket's
    flags are read every step (they latch), unless ``with_flags`` is False.
    """
    data, dof = scene.data, scene.model.joint("z").dofadr[0]
    k, d = 2.0e4, 2.0 * math.sqrt(2.0e4 * PLUG_MASS_KG)
    heights, forces, flags = [], [], []
    for target in path_m:
        height = -scene.depth_m()
        force = k * (target - height) - d * data.qvel[dof]
        data.qfrc_applied[dof] = force
        mujoco.mj_step(scene.model, data)
        heights.append(height)
        forces.append(force)
        if with_flags:
            flags.append(scene.flags())
    return Sweep(np.array(heights), np.array(forces), flags)


def stroke(from_m: float, to_m: float, speed_m_s: float = 0.005) -> np.ndarray:
    """Servo targets from height ``from`` to ``to`` at ``speed`` [m]."""
    step = math.copysign(speed_m_s * DT_S, to_m - from_m)
    return np.arange(from_m, to_m + 0.5 * step, step)


@dataclass(frozen=True)
class MatingForces:
    """Peaks of one plug-in / pull-out stroke at a retention scale [N] and where they occur [m]."""

    insertion_n: float
    extraction_n: float
    drag_n: float
    insertion_depth_m: float
    extraction_depth_m: float


def in_and_out() -> tuple[np.ndarray, int]:
    """Servo path in to 0.5 mm past full depth (the grip stops it) and out again.

    At the spec's rate from 3 mm deep (before the tabs' ramps, at 3.6 mm) in and back out to
    9.5 mm (past the latch's crest, at 11 mm); at 5 mm/s before and after, to keep it short.

    Returns:
        (heights [m], number of steps going in).
    """
    bottom = -(FULL_DEPTH_M + 0.0005)
    down = np.concatenate((stroke(0.0003, -0.003), stroke(-0.003, bottom, USB_TEST_RATE_M_S)))
    up = np.concatenate((stroke(bottom, -0.0095, USB_TEST_RATE_M_S), stroke(-0.0095, 0.0015)))
    return np.concatenate((down, up)), len(down)


def peaks_of(sweep: Sweep, n: int) -> MatingForces:
    """Insertion and extraction peaks of a sweep whose first ``n`` steps go in."""
    h_in, f_in, h_out, f_out = (
        sweep.heights_m[:n],
        sweep.forces_n[:n],
        sweep.heights_m[n:],
        sweep.forces_n[n:],
    )
    before_stop = h_in > -(FULL_DEPTH_M - 0.0003)  # the grip rests on the housing at full depth
    riding = (h_in < -0.006) & (h_in > -0.010)  # tabs on the shell between their ramp and the recess
    return MatingForces(
        insertion_n=float(-f_in[before_stop].min()),
        extraction_n=float(f_out.max()),
        drag_n=float(-np.median(f_in[riding])),
        insertion_depth_m=float(-h_in[before_stop][f_in[before_stop].argmin()]),
        extraction_depth_m=float(-h_out[f_out.argmax()]),
    )


@functools.cache
def mating_forces(retention_scale: float) -> MatingForces:
    """Peaks of the upright socket at ``retention_scale``, measured at the spec's rate."""
    path, n = in_and_out()
    scene = plug_scene(float(path[0]), retention_scale=retention_scale)
    return peaks_of(servo_sweep(scene, path, with_flags=False), n)


def test_mating_forces_are_within_the_usb2_limits_over_the_retention_range() -> None:
    peaks = [mating_forces(s) for s in SCALES]
    for s, p in zip(SCALES, peaks, strict=True):
        print(
            f"USB latch at retention {s:.2f}: insertion {p.insertion_n:.2f} N at"
            f" {p.insertion_depth_m * 1e3:.2f} mm, extraction {p.extraction_n:.2f} N at"
            f" {p.extraction_depth_m * 1e3:.2f} mm, drag {p.drag_n:.2f} N"
        )
        assert p.insertion_n <= 0.8 * INSERTION_MAX_N  # the spec's limits with margin, every draw
        assert p.extraction_n >= 1.1 * EXTRACTION_MIN_N
        # the peak push sits at the tabs' ridge, the peak pull at the latch (the recess edge)
        assert abs(p.insertion_depth_m - TAB_DEPTH_M) < 0.0005
        assert p.extraction_depth_m > FULL_DEPTH_M - 0.0015
        # By hand: each tab pressed back onto the shell face pushes with its spring force F; on
        # a 45 degree ramp with the tabs' own friction mu that takes 2 F (1 + mu) / (1 - mu)
        # axially, riding on the shell 2 mu F (the plug's 0.4 would give 1.3 x the drag).
        shell_half_m = TOOLS["usb_plug"].geoms[0].size_m[1]
        spring_n = (
            s * TAB_STIFFNESS_N_M * (TAB_PRELOAD_M + TAB_PROTRUSION_M - (CAVITY_HALF_Y_M - shell_half_m))
        )
        mu = TAB_FRICTION
        assert p.insertion_n == pytest.approx(2.0 * spring_n * (1.0 + mu) / (1.0 - mu), rel=0.08)
        assert p.drag_n == pytest.approx(2.0 * mu * spring_n, rel=0.1)
    for key in ("insertion_n", "extraction_n", "drag_n"):
        values = [getattr(p, key) for p in peaks]
        assert values[0] < values[1] < values[2], key
        # the scale multiplies the spring force, so the forces follow it (within the contact's compliance)
        ratios = np.array(values) / values[1] / np.array(SCALES)
        assert np.all(np.abs(ratios - 1.0) < 0.06), (key, ratios)


@pytest.mark.parametrize("retention_scale", [RETENTION_LO, RETENTION_HI])
def test_the_latch_stops_a_push_below_its_insertion_force_and_holds_a_pull_below_extraction(
    retention_scale: float,
) -> None:
    peaks = mating_forces(retention_scale)

    def push_with(force_n: float, start_height_m: float) -> tuple[float, float]:
        """Constant force along the socket axis (negative: a push) for 1.5 s.

        A 500 Ns/m damper keeps it quasi-static, as the robot's damped force axis does: a
        light plug thrown at the tabs would punch through on its momentum.

        Returns:
            (final tip depth [m], its mean speed over the last 0.5 s [m/s], + = deeper).
        """
        scene = plug_scene(start_height_m, retention_scale=retention_scale)
        dof = scene.model.joint("z").dofadr[0]
        depth_1s = 0.0
        for i in range(1500):
            scene.data.qfrc_applied[dof] = force_n - 500.0 * scene.data.qvel[dof]
            mujoco.mj_step(scene.model, scene.data)
            if i == 999:
                depth_1s = scene.depth_m()
        return scene.depth_m(), (scene.depth_m() - depth_1s) / 0.5

    # 80 % of the measured insertion peak stalls on the tabs' entry ramp, short of their crest
    # (what is left of MuJoCo's soft friction creeps at under 20 um/s); 120 % goes in to the stop.
    depth, speed = push_with(-0.8 * peaks.insertion_n, 0.001)
    assert TAB_DEPTH_M - 0.0005 < depth < peaks.insertion_depth_m and abs(speed) < 2e-5
    assert push_with(-1.2 * peaks.insertion_n, 0.001)[0] > FULL_DEPTH_M - 0.0002
    # From full depth: 80 % of the extraction peak leaves it latched, the tabs part way up their
    # exit ramps; 120 % pulls it out.
    depth, speed = push_with(0.8 * peaks.extraction_n, -FULL_DEPTH_M)
    assert peaks.extraction_depth_m < depth < FULL_DEPTH_M and abs(speed) < 2e-5
    assert push_with(1.2 * peaks.extraction_n, -FULL_DEPTH_M)[0] < 0.0


def test_the_socket_flags_a_full_plug_and_unplug_and_not_a_half_one() -> None:
    # In to the stop and out again: ``plugged`` only from 11.5 mm deep, latched; ``unplugged``
    # only once the tip is back out; the process is complete only then.
    scene = plug_scene(0.002)
    full = servo_sweep(
        scene, np.concatenate((stroke(0.002, -(FULL_DEPTH_M + 0.0005)), stroke(-FULL_DEPTH_M, 0.003)))
    )
    depth = -full.heights_m
    plugged = np.array([f["plugged"] for f in full.flags])
    unplugged = np.array([f["unplugged"] for f in full.flags])
    complete = np.array([scene.socket.process_complete(f) for f in full.flags])
    first_plugged, first_out = int(plugged.argmax()), int(unplugged.argmax())
    assert plugged.any() and unplugged.any()
    assert depth[first_plugged] >= PLUGGED_DEPTH_M - 2e-5  # within one step of the threshold
    assert np.all(depth[:first_plugged] < PLUGGED_DEPTH_M)
    assert np.all(plugged[first_plugged:])  # latched while coming out
    assert first_out > first_plugged and np.all(depth[first_out - 1 :] < 0.0)
    assert np.array_equal(complete, plugged & unplugged) and complete[-1] and not complete[:first_out].any()
    # the tool's true normal force on the socket: above the 1 N contact threshold at the tabs
    at_tabs = int(np.argmin(np.abs(depth[:first_plugged] - TAB_DEPTH_M)))
    assert full.flags[at_tabs]["contact"] and full.flags[at_tabs]["socket_found"]
    assert not full.flags[0]["contact"] and not full.flags[0]["socket_found"]
    # Half-way (6 mm: past the tabs, short of the latch) and back out: nothing is complete.
    scene = plug_scene(0.002)
    half = servo_sweep(scene, np.concatenate((stroke(0.002, -0.006), stroke(-0.006, 0.003))))
    assert half.heights_m.min() < -0.0055  # the servo lags its target by the tabs' drag
    assert not any(f["plugged"] or f["unplugged"] for f in half.flags)
    assert not scene.socket.process_complete(half.flags[-1])


def test_the_fixture_frame_is_numpys_product() -> None:
    # The compiled transform replaced ``rot.T @ (p - origin)``. It agrees with numpy's product to the
    # round-off of a 3-term dot product (a few ulps of |p - origin|): bit for bit on a machine whose
    # BLAS adds as it does, an ulp apart where the BLAS fuses multiply-adds (an AMD EPYC's OpenBLAS).
    pose = FixturePose((0.40, 0.0, 0.05), SOCKET_YAW_RAD + math.radians(1.0), (0.0012, -0.0016))
    socket = plug_scene(0.002, pose=pose).socket
    rot, origin = pose.rotation(), socket.true_position_m()
    rng = np.random.default_rng(0)
    eps = np.finfo(np.float64).eps
    for scale_m in (1e-5, 1e-3, 1e-1):
        for point in origin + rng.normal(0.0, scale_m, (2000, 3)):
            frame = socket.to_fixture_frame(point)
            assert all(isinstance(v, float) for v in frame)
            offset = point - origin
            atol = 4.0 * eps * float(np.linalg.norm(offset))
            np.testing.assert_allclose(frame, rot.T @ offset, rtol=0.0, atol=atol)


def test_a_turned_and_tilted_socket_reports_the_tip_in_its_own_frame() -> None:
    # The believed yaw +1 deg and a 2 mrad tilt (the recipe's yaw and tilt tolerances).
    pose = FixturePose((0.40, 0.0, 0.05), SOCKET_YAW_RAD + math.radians(1.0), (0.0012, -0.0016))
    scene = plug_scene(0.002, (0.0002, -0.0001), retention_scale=1.0, pose=pose)
    model, data, socket = scene.model, scene.data, scene.socket
    # the truth's frame is the frame MuJoCo built the socket in: points along its axes map back
    body = model.body("usb_socket").id
    for v in np.eye(3) * 0.1:
        world = data.xpos[body] + data.xmat[body].reshape(3, 3) @ v
        np.testing.assert_allclose(socket.to_fixture_frame(world), v, atol=1e-12)
    assert abs(math.acos(data.xmat[body][8]) - 0.002) < 1e-9  # tilted by 2 mrad
    np.testing.assert_allclose(socket.tip_in_socket(data), [0.0002, -0.0001, 0.002], atol=1e-9)
    # a plug aligned with that frame goes in and out along it, the flags follow, and the
    # latch takes the same forces as upright
    path, n = in_and_out()
    scene = plug_scene(float(path[0]), (0.0002, -0.0001), pose=pose)
    sweep = servo_sweep(scene, path)
    assert sweep.flags[-1]["plugged"] and sweep.flags[-1]["unplugged"]
    assert scene.socket.process_complete(sweep.flags[-1])
    assert -sweep.heights_m.min() > FULL_DEPTH_M - 0.0002
    turned, upright = peaks_of(sweep, n), mating_forces(1.0)
    assert abs(turned.insertion_n - upright.insertion_n) < 0.05 * upright.insertion_n
    assert abs(turned.extraction_n - upright.extraction_n) < 0.05 * upright.extraction_n
    assert abs(turned.insertion_depth_m - TAB_DEPTH_M) < 0.0005


def test_lead_in_centres_an_offset_plug_and_flags_the_socket() -> None:
    # 0.9 mm off in x and 0.8 mm in y: outside the 0.25/0.30 mm clearance, inside the 1 mm lead-in.
    scene = plug_scene(0.0005, (0.0009, 0.0008), xy_free=True)
    model, data = scene.model, scene.data
    dofs = [model.joint(n).dofadr[0] for n in ("x", "y", "z")]
    found = False
    for _ in range(1500):
        data.qfrc_applied[dofs] = [-30.0 * data.qvel[dofs[0]], -30.0 * data.qvel[dofs[1]], -4.0]
        data.qfrc_applied[dofs[2]] -= 10.0 * data.qvel[dofs[2]]
        mujoco.mj_step(model, data)
        found = found or scene.flags()["socket_found"]
    tip = scene.socket.tip_in_socket(data)
    assert found
    assert abs(tip[0]) < 0.0003 and abs(tip[1]) < 0.00035  # centred within the clearance
    assert -tip[2] > 0.003  # down in the cavity, resting on the tabs


def test_the_robot_scene_builds_the_socket_at_its_pose_with_the_trials_retention() -> None:
    pose = FixturePose((0.465, -0.156, 0.094), SOCKET_YAW_RAD + 0.01, (0.001, 0.0))
    world = build_world("usb_plug", "usb_socket", pose, 0.4, DT_S, retention_scale=RETENTION_HI)
    model, data = world.model, world.data
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xquat[model.body("usb_socket").id], pose.quaternion_wxyz(), atol=1e-12)
    for tag in ("p", "n"):
        stiffness = model.jnt_stiffness[model.joint(f"usb_tab_{tag}_slide").id]
        assert stiffness == pytest.approx(RETENTION_HI * TAB_STIFFNESS_N_M)
    assert world.fixture.flags(model, data, 0.0) == {  # the arm starts far above the socket
        "contact": False,
        "socket_found": False,
        "plugged": False,
        "unplugged": False,
    }
    socket = UsbSocket()
    socket.retention_scale = 0.0
    with pytest.raises(ModelError, match="retention_scale"):
        socket.add_to(mujoco.MjSpec(), pose, 0.4, CONTACT_SOLREF)


@pytest.mark.parametrize("position", ["A"])
def test_usb_process_succeeds_with_the_oracle(position: str, tmp_path: Path) -> None:
    path = recipes_dir() / "usb.yaml"
    recipe = load_recipe(path)
    result = run_trial(recipe, path.read_text(encoding="utf-8"), position, "oracle", 2, tmp_path / "usb.mcap")
    print(
        f"usb {position} oracle: {result.reason}, {result.duration_s:.2f} s, tank {result.tank_min_j:.3f} J"
    )
    assert result.success, result.detail
    assert result.tank_min_j >= 0.0
    assert len(result.bo_end_times_s) == len(recipe.bos)
