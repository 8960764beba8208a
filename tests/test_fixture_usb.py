"""Physics of the USB-A socket: the latch needs a push to plug and a pull to unplug; flags; end to end.

The socket is tested with a free plug body (the ``usb_plug`` tool geometry on a slide joint
along the socket axis) in a tiny scene built from the fixture itself, so the forces are the
socket's alone, without the arm's dynamics.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.sim.fixtures.base import FIXTURE_GROUP
from blendctl.sim.fixtures.usb import FULL_DEPTH_M, SOCKET_YAW_RAD, TAB_DEPTH_M, UsbSocket
from blendctl.sim.scene import CONTACT_SOLREF, build_world, configure
from blendctl.sim.tools import TOOLS

FEATURE = np.array([0.40, 0.0, 0.05])
DT_S = 0.001
PLUG_MASS_KG = 0.3


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def plug_scene(
    start_height_m: float = 0.002, lateral_m: tuple[float, float] = (0.0, 0.0), xy_free: bool = False
) -> tuple[mujoco.MjModel, mujoco.MjData, UsbSocket]:
    """The socket plus a plug pointing down, tip ``start_height`` above the mouth.

    Joints are expressed in the socket frame: ``z`` (up) and, with ``xy_free``, ``x`` and
    ``y`` slides. ``lateral`` offsets the plug in the socket frame [m]. No gravity: the
    probes below apply every force themselves.
    """
    spec = mujoco.MjSpec()
    configure(spec, DT_S)
    spec.option.gravity = np.zeros(3)
    socket = UsbSocket()
    socket.add_to(spec, FEATURE, 0.4, CONTACT_SOLREF)
    frame = spec.worldbody.add_body()  # socket-aligned frame that carries the plug's joints
    frame.pos = FEATURE
    frame.quat = np.array([math.cos(0.5 * SOCKET_YAW_RAD), 0.0, 0.0, math.sin(0.5 * SOCKET_YAW_RAD)])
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
    return model, data, socket


def depth_m(socket: UsbSocket, data: mujoco.MjData) -> float:
    """Plug-tip depth below the mouth [m]."""
    return -float(socket.tip_in_socket(data)[2])


def servo_sweep(path_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[dict[str, bool]]]:
    """Drive the plug tip height along ``path`` with a stiff servo; returns (height, force, flags).

    The servo force (positive = up, a pull) is what the plug needs to follow the path
    quasi-statically (5 mm/s).
    """
    model, data, socket = plug_scene(float(path_m[0]))
    dof = model.joint("z").dofadr[0]
    k, d = 2.0e4, 2.0 * math.sqrt(2.0e4 * PLUG_MASS_KG)
    heights, forces, flags = [], [], []
    for target in path_m:
        height = -depth_m(socket, data)
        force = k * (target - height) - d * data.qvel[dof]
        data.qfrc_applied[dof] = force
        mujoco.mj_step(model, data)
        heights.append(height)
        forces.append(force)
        flags.append(socket.flags(model, data, 0.0))
    return np.array(heights), np.array(forces), flags


def push_with(force_n: float, duration_s: float, start_height_m: float) -> float:
    """Push (negative) or pull (positive) the free plug with a constant force; final tip depth [m].

    A 500 Ns/m damper keeps it quasi-static (at most 20 mm/s), as the robot's damped force
    axis does: a light plug thrown at the tabs would punch through on its momentum.
    """
    model, data, socket = plug_scene(start_height_m)
    dof = model.joint("z").dofadr[0]
    for _ in range(int(duration_s / DT_S)):
        data.qfrc_applied[dof] = force_n - 500.0 * data.qvel[dof]
        mujoco.mj_step(model, data)
    return depth_m(socket, data)


def test_plugging_needs_a_push_and_unplugging_a_pull() -> None:
    speed, dt = 0.005, DT_S
    down = np.arange(0.002, -(FULL_DEPTH_M + 0.0005), -speed * dt)
    up = np.arange(-(FULL_DEPTH_M + 0.0005), 0.003, speed * dt)
    heights, forces, flags = servo_sweep(np.concatenate((down, up)))
    n = len(down)
    before_stop = heights[:n] > -(FULL_DEPTH_M - 0.0003)  # the grip rests on the housing at full depth
    push_n = -forces[:n][before_stop].min()
    pull_n = forces[n:].max()
    drag_n = -np.median(forces[:n][(heights[:n] < -0.006) & (heights[:n] > -0.010)])
    print(f"USB latch: insertion peak {push_n:.2f} N, extraction peak {pull_n:.2f} N, drag {drag_n:.2f} N")
    assert 5.0 < push_n < 10.0
    assert 5.0 < pull_n < 10.0
    assert 0.3 < drag_n < 2.0  # the tabs' spring rides on the shell: a little friction in between
    # the peak push sits at the tabs' entry ramp, the peak pull at the latch (recess edge)
    assert abs(-heights[:n][before_stop][forces[:n][before_stop].argmin()] - TAB_DEPTH_M) < 0.001
    assert -heights[n:][forces[n:].argmax()] > FULL_DEPTH_M - 0.0015
    assert flags[n - 1]["plugged"] and not flags[n - 1]["unplugged"]
    assert flags[-1]["plugged"] and flags[-1]["unplugged"]


def test_latch_stops_a_weak_push_and_holds_against_a_weak_pull() -> None:
    # 3 N stalls at the tabs (about 4 mm deep); 10 N goes through to full depth.
    assert push_with(-3.0, 1.0, 0.001) < TAB_DEPTH_M + 0.0005
    assert push_with(-10.0, 1.5, 0.001) > FULL_DEPTH_M - 0.0002
    # From full depth: a 3 N pull stays latched, a 10 N pull comes out.
    assert push_with(3.0, 1.0, -FULL_DEPTH_M) > FULL_DEPTH_M - 0.0015
    assert push_with(10.0, 1.5, -FULL_DEPTH_M) < 0.0


def test_lead_in_centres_an_offset_plug_and_flags_the_socket() -> None:
    # 0.9 mm off in x and 0.8 mm in y: outside the 0.25/0.30 mm clearance, inside the 1 mm lead-in.
    model, data, socket = plug_scene(0.0005, (0.0009, 0.0008), xy_free=True)
    dofs = [model.joint(n).dofadr[0] for n in ("x", "y", "z")]
    found = False
    for _ in range(1500):
        data.qfrc_applied[dofs] = [-30.0 * data.qvel[dofs[0]], -30.0 * data.qvel[dofs[1]], -4.0]
        data.qfrc_applied[dofs[2]] -= 10.0 * data.qvel[dofs[2]]
        mujoco.mj_step(model, data)
        found = found or socket.flags(model, data, 0.0)["socket_found"]
    tip = socket.tip_in_socket(data)
    assert found
    assert abs(tip[0]) < 0.0003 and abs(tip[1]) < 0.00035  # centred within the clearance
    assert -tip[2] > 0.003  # down in the cavity, resting on the tabs


def test_socket_in_the_robot_scene_and_its_flags() -> None:
    world = build_world("usb_plug", "usb_socket", np.array([0.465, -0.156, 0.094]), 0.9, DT_S)
    model, data, socket = world.model, world.data, world.fixture
    assert isinstance(socket, UsbSocket)
    names = {model.geom(i).name for i in world.fixture_geom_ids}
    assert {"usb_tab_p_wedge", "usb_tab_n_wedge", "usb_chamfer_xp", "usb_pedestal"} <= names
    assert all(model.geom_group[i] == FIXTURE_GROUP for i in world.fixture_geom_ids)
    assert model.joint("usb_tab_p_slide").type == mujoco.mjtJoint.mjJNT_SLIDE
    mujoco.mj_forward(model, data)
    flags = socket.flags(model, data, 0.0)  # the arm is far above the socket
    assert flags == {"contact": False, "socket_found": False, "plugged": False, "unplugged": False}
    assert socket.flags(model, data, 2.0)["contact"]
    assert not socket.process_complete(flags)
    assert socket.process_complete({**flags, "plugged": True, "unplugged": True})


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
