"""Peg-hole fixtures: physics on small scenes, ground truth in the hole's frame, one end-to-end process.

The small scenes hold the fixture and a free peg body (a cylinder whose tip is the body origin)
on x/y/z slides, optionally with hinges about x and y; there is no gravity, so every force is the
one a test applies. The bounds come from the hole's geometry (clearance, radii, chamfer) plus
:data:`SOFTNESS_M`, and each test that relies on that bound also checks it on its own contacts.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.fixtures.peg import INSERTED_TOLERANCE_M, PegHole, PegHole3mm, PegHole6mm
from blendctl.sim.robot import TIP_FRAME
from blendctl.sim.scene import CONTACT_SOLREF, configure

FEATURE = (0.4, 0.0, 0.03)  # hole mouth [m]
UPRIGHT = FixturePose(FEATURE, 0.0)
PEG_MASS_KG = 2.0  # about the Panda's translational Cartesian inertia at the tool tip [kg]
PEG_HALF_LENGTH_M = 0.015
FRICTION = 0.4
SLIDE_DAMPING_NS_PER_M = 20.0
INSERT_FORCE_N = 8.0  # the recipes' insertion force
SOFTNESS_M = 10e-6
"""Bound on any contact's penetration in these scenes (forces <= 8 N on a 2 kg peg) [m].

``CONTACT_SOLREF`` gives about 0.2-7 um here (7 um: the 8 N push on the floor carried by one
contact point per geom pair, the scene's multi-point collision being off; peg.py quotes ~10 um
at the process's larger forces); the tests that use this bound also assert it on the contacts
they measure.
"""
WRIST_STIFFNESS_NM_PER_RAD = 10.0  # rotational compliance of a hand holding the peg
WRIST_DAMPING_NMS_PER_RAD = 0.2  # about critical for the peg's 1e-3 kg m^2: 2 sqrt(k I)


def _peg_scene(
    hole: PegHole,
    peg_diameter_m: float,
    pose: FixturePose = UPRIGHT,
    start_xy_m: tuple[float, float] = (0.0, 0.0),
    wrist: bool = False,
    peg_tilt_rad: tuple[float, float] = (0.0, 0.0),
) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The fixture at ``pose`` and a peg whose tip starts 0.5 mm above the mouth point.

    ``start_xy_m`` offsets the start in base x/y [m]. The peg is on x/y/z slides and keeps its
    orientation (upright, or rigidly tilted by the rotation vector ``peg_tilt_rad`` about base
    x, y), unless ``wrist`` adds hinges about x and y at the tip with a damped spring to upright.
    """
    spec = mujoco.MjSpec()
    configure(spec, 0.001)
    spec.option.gravity = np.zeros(3)
    hole.add_to(spec, pose, FRICTION, CONTACT_SOLREF)
    body = spec.worldbody.add_body()
    body.name = TIP_FRAME
    body.pos = np.array(pose.position_m) + np.array([*start_xy_m, 0.0005])
    if any(peg_tilt_rad):
        axis = np.array([*peg_tilt_rad, 0.0])
        quat = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quat, axis / np.linalg.norm(axis), float(np.linalg.norm(axis)))
        body.quat = quat
    body.mass = PEG_MASS_KG
    # Centre of mass mid-peg. Left unset (NaN), MuJoCo 4.0 compiles body_ipos = body.pos: the
    # CoM would sit 0.4 m away, harmless on slides only but a lever arm once the peg can turn.
    body.ipos = np.array([0.0, 0.0, PEG_HALF_LENGTH_M])
    body.inertia = np.array([1e-3, 1e-3, 1e-4])
    body.explicitinertial = True
    for axis in np.eye(3):
        joint = body.add_joint()
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = axis
        joint.damping = np.array([SLIDE_DAMPING_NS_PER_M, 0.0, 0.0])
    if wrist:
        for axis in np.eye(3)[:2]:
            joint = body.add_joint()
            joint.type = mujoco.mjtJoint.mjJNT_HINGE
            joint.axis = axis
            joint.stiffness = np.array([WRIST_STIFFNESS_NM_PER_RAD, 0.0, 0.0])
            joint.damping = np.array([WRIST_DAMPING_NMS_PER_RAD, 0.0, 0.0])
    geom = body.add_geom()  # tip at the body origin, peg body above it
    geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    geom.size = np.array([0.5 * peg_diameter_m, PEG_HALF_LENGTH_M, 0.0])
    geom.pos = np.array([0.0, 0.0, PEG_HALF_LENGTH_M])
    geom.friction = np.array([FRICTION, 0.005, 0.0001])
    geom.solref = np.array(CONTACT_SOLREF)
    geom.group = 1
    model = spec.compile()
    hole.bind(model)
    return model, mujoco.MjData(model)


def _apply(
    model: mujoco.MjModel, data: mujoco.MjData, force_n: tuple[float, float, float], steps: int
) -> float:
    """Push the peg with ``force_n`` (base frame) at its centre of mass for ``steps``.

    Returns the lowest tip height above the mouth point along base z on the way [m].
    """
    body = model.body(TIP_FRAME).id
    lowest = np.inf
    for _ in range(steps):
        data.xfrc_applied[body, :3] = force_n
        mujoco.mj_step(model, data)
        lowest = min(lowest, float(data.xpos[body, 2]) - FEATURE[2])
    return lowest


def _max_penetration_m(data: mujoco.MjData) -> float:
    """Deepest penetration among the current contacts (0 without contacts) [m]."""
    return max([-float(data.contact[i].dist) for i in range(data.ncon)], default=0.0)


def _push(
    hole: PegHole, peg_diameter_m: float, force_n: float, start_xy_m: tuple[float, float] = (0.0, 0.0)
) -> dict:
    """Push an upright peg down with ``force_n`` for 1 s; tip in the hole frame, contacts, flags."""
    model, data = _peg_scene(hole, peg_diameter_m, start_xy_m=start_xy_m)
    lowest = _apply(model, data, (0.0, 0.0, -force_n), 1000)
    lateral, height = hole.tip_in_hole_frame(data)
    flags = hole.flags(model, data, 0.0)
    assert {type(v) for v in flags.values()} == {bool}, flags  # the truth passes them on as is
    return {
        "lateral": lateral,
        "height": height,
        "lowest": lowest,
        "penetration": _max_penetration_m(data),
        "speed_z": float(data.qvel[2]),
        "flags": flags,
    }


@pytest.mark.parametrize("cls", [PegHole6mm, PegHole3mm])
@pytest.mark.parametrize(("interference_m", "force_n"), [(5e-5, 100.0), (1e-5, 30.0)])
def test_interference_peg_stays_out_under_a_large_push(
    cls: type[PegHole], interference_m: float, force_n: float
) -> None:
    """A peg 0.05 mm larger than the hole (pushed with 12x the recipes' 8 N) or 0.01 mm larger stalls.

    Not as a rigid peg would, on the chamfer at depth chamfer - interference / 2: the soft walls
    take the whole radial overlap as penetration and let it pass the bore's edge. What holds it
    is friction on that overlap, and MuJoCo's regularised friction lets it creep on at about
    1 um/s per N of push: far from the floor in any process, and never ``inserted``.
    """
    hole = cls()
    out = _push(hole, hole.peg_diameter_m + hole.clearance_m + interference_m, force_n)
    print(
        f"{hole.name} {interference_m * 1e6:.0f} um oversize, {force_n:.0f} N: tip "
        f"{-out['lowest'] * 1e3:.3f} mm deep (bore from {hole.chamfer_m * 1e3:.1f} mm), "
        f"penetration {out['penetration'] * 1e6:.2f} um, sinking {-out['speed_z'] * 1e6:.1f} um/s"
    )
    assert out["penetration"] == pytest.approx(0.5 * interference_m, rel=1e-3)  # overlap all taken up
    # Within 1 mm of the bore's upper edge after 1 s, stalled (the push would drive a free peg at
    # force / damping = 0.4-5 m/s), not inserted.
    assert out["lowest"] > -(hole.chamfer_m + 0.001)
    assert abs(out["speed_z"]) < 1e-3 * force_n / SLIDE_DAMPING_NS_PER_M
    assert not out["flags"]["inserted"]


@pytest.mark.parametrize("cls", [PegHole6mm, PegHole3mm])
def test_design_peg_has_the_designed_play_at_full_depth(cls: type[PegHole]) -> None:
    """Pushed sideways at full depth, the peg travels the diametral clearance between the walls."""
    hole = cls()
    model, data = _peg_scene(hole, hole.peg_diameter_m)
    body = model.body(TIP_FRAME).id
    _apply(model, data, (0.0, 0.0, -INSERT_FORCE_N), 1000)
    _apply(model, data, (0.0, 0.0, 0.0), 100)  # let go: no load on the floor, so no floor friction
    x_m, penetration_m = [], []
    for sign in (1.0, -1.0):  # 2 N towards the bore flat at +x (segment 0), then at -x
        _apply(model, data, (2.0 * sign, 0.0, 0.0), 300)
        _, height = hole.tip_in_hole_frame(data)
        assert height < -(hole.depth_m - INSERTED_TOLERANCE_M)  # still at full depth
        assert hole.flags(model, data, 0.0)["inserted"]
        assert abs(data.qvel[0]) < 1e-6  # settled against the wall
        x_m.append(float(data.xpos[body, 0]))
        penetration_m.append(_max_penetration_m(data))
    travel_m = x_m[0] - x_m[1]
    print(
        f"{hole.name}: lateral travel at full depth {travel_m * 1e6:.2f} um, designed clearance "
        f"{hole.clearance_m * 1e6:.1f} um, wall penetrations {penetration_m[0] * 1e6:.2f} / "
        f"{penetration_m[1] * 1e6:.2f} um"
    )
    assert min(penetration_m) > 0.0 and max(penetration_m) < SOFTNESS_M
    # The flats at +-x are at +-r_h and the contact normals are along x, so the travel is the
    # clearance plus the two penetrations, exactly up to the collider's tolerance.
    assert travel_m == pytest.approx(hole.clearance_m + sum(penetration_m), abs=1e-8)
    # Hence within [30, 40] um for the LT hole and [70, 80] um for the HT one: LT is tighter.
    assert hole.clearance_m <= travel_m <= hole.clearance_m + 2.0 * SOFTNESS_M


@pytest.mark.parametrize("cls", [PegHole6mm, PegHole3mm])
@pytest.mark.parametrize("direction_rad", [0.0, math.pi / 32, 2.0])  # a flat, a corner, in between
@pytest.mark.parametrize("fraction", [0.8, 1.2])
def test_chamfer_captures_a_peg_within_its_capture_radius(
    cls: type[PegHole], direction_rad: float, fraction: float
) -> None:
    """Started ``fraction`` x the capture radius off the axis, the peg goes in (< 1) or rests on top (> 1).

    The capture radius r_h + chamfer - r_peg is geometric: within it the whole peg end lies over
    the chamfer, beyond it the far edge of the upright peg rests on the flat top surface.
    """
    hole = cls()
    offset_m = fraction * hole.capture_radius_m
    start = (offset_m * math.cos(direction_rad), offset_m * math.sin(direction_rad))
    out = _push(hole, hole.peg_diameter_m, INSERT_FORCE_N, start_xy_m=start)
    print(
        f"{hole.name} start {fraction} x {hole.capture_radius_m * 1e3:.3f} mm at {direction_rad:.2f} rad: "
        f"tip lateral {out['lateral'] * 1e6:.1f} um, height {out['height'] * 1e3:.4f} mm"
    )
    assert out["penetration"] < SOFTNESS_M
    if fraction < 1.0:
        # Centred by the chamfer and on the floor, within the radial play.
        assert abs(out["height"] + hole.depth_m) < SOFTNESS_M
        assert out["lateral"] < 0.5 * hole.clearance_m + SOFTNESS_M
        assert out["flags"]["inserted"] and out["flags"]["hole_found"]
    else:
        # On the top surface, its far edge still beyond the chamfer, and the hole not found.
        assert abs(out["height"]) < SOFTNESS_M
        assert hole.capture_radius_m < out["lateral"] <= offset_m + SOFTNESS_M
        assert not out["flags"]["hole_found"] and not out["flags"]["inserted"]


@pytest.mark.parametrize("cls", [PegHole6mm, PegHole3mm])
@pytest.mark.parametrize(
    ("fraction", "height_m", "found"),
    [
        (0.75, None, True),  # resting on the chamfer (a recorded T2 run: 0.76 mm off, 0.26 mm down)
        (0.95, None, False),  # on the chamfer by its rim, 0.05 mm down: within the drop's margin
        (0.5, -0.00005, False),  # over the mouth 0.05 mm below the top, not yet on the chamfer
        (1.05, None, False),  # its far edge on the flat top, within the lateral margin
    ],
)
def test_hole_found_is_the_peg_end_on_the_chamfer(
    cls: type[PegHole], fraction: float, height_m: float | None, found: bool
) -> None:
    """``hole_found`` for an upright peg held ``fraction`` x the capture radius off the axis.

    Held at ``height_m`` below the top surface, or (``None``) where its end rests: on the
    45-degree chamfer at depth capture radius - offset, on the flat top beyond it. Found once it
    is at least FOUND_DROP_M down, however long it rests there.
    """
    hole = cls()
    offset_m = fraction * hole.capture_radius_m
    target_m = -max(0.0, hole.capture_radius_m - offset_m) if height_m is None else height_m
    model, data = _peg_scene(hole, hole.peg_diameter_m, start_xy_m=(offset_m, 0.0))
    data.qpos[2] = target_m - 0.0005  # the tip starts 0.5 mm above the mouth
    mujoco.mj_forward(model, data)
    lateral, height = hole.tip_in_hole_frame(data)
    assert lateral == pytest.approx(offset_m, abs=1e-9)
    assert height == pytest.approx(target_m, abs=1e-9)
    assert hole.flags(model, data, 0.0)["hole_found"] is found


def test_tilted_hole_accepts_a_peg_free_to_turn_and_reports_depth_along_its_axis() -> None:
    """A hole tilted 2 mrad (and turned 0.5 rad) takes the LT peg held in a compliant wrist.

    Upright and rigid, the peg could not reach the floor: the bore allows clearance / bore length
    = 0.03 / 19 = 1.6 mrad of misalignment (measured: it stops about 18 mm deep). The ground
    truth reads the tip in the hole's frame.
    """
    hole = PegHole6mm()
    pose = FixturePose(FEATURE, 0.5, (1.2e-3, 1.6e-3))  # tilt 2.0 mrad
    assert pose.tilt_angle_rad == pytest.approx(2e-3)
    model, data = _peg_scene(hole, hole.peg_diameter_m, pose, wrist=True)
    body = model.body(TIP_FRAME).id
    _apply(model, data, (0.0, 0.0, -INSERT_FORCE_N), 1500)
    lateral, height = hole.tip_in_hole_frame(data)
    tip_from_mouth_m = data.xpos[body] - np.array(FEATURE)
    axis_hole = pose.rotation()[:, 2]
    axis_peg = data.xmat[body].reshape(3, 3)[:, 2]
    misalignment_rad = math.acos(min(1.0, float(axis_peg @ axis_hole)))
    lateral_base_m = math.hypot(*tip_from_mouth_m[:2])
    print(
        f"tilted {hole.name}: tip {lateral * 1e6:.1f} um off the hole axis, {-height * 1e3:.4f} mm deep "
        f"along it; {lateral_base_m * 1e6:.1f} um off the mouth's plumb line; peg tilt "
        f"{math.acos(axis_peg[2]) * 1e3:.2f} mrad, {misalignment_rad * 1e3:.2f} mrad from the hole axis"
    )
    assert _max_penetration_m(data) < SOFTNESS_M
    assert hole.flags(model, data, 0.0)["inserted"]
    # Height is measured along the tilted axis; on the floor, within the radial play of the axis.
    assert height == pytest.approx(float(tip_from_mouth_m @ axis_hole), abs=1e-12)
    assert abs(height + hole.depth_m) < SOFTNESS_M
    assert lateral < 0.5 * hole.clearance_m + SOFTNESS_M
    # In the base frame the tip is depth x tilt = 40 um off the mouth's vertical, more than the
    # radial play: the hole really is tilted.
    assert lateral_base_m == pytest.approx(
        hole.depth_m * pose.tilt_angle_rad, abs=0.5 * hole.clearance_m + SOFTNESS_M
    )
    # The wrist turned: the peg is within the rigid bore's allowance of the hole axis (1.6 mrad),
    # which upright (2 mrad off) it is not.
    assert misalignment_rad < hole.clearance_m / (hole.depth_m - hole.chamfer_m) < pose.tilt_angle_rad


def test_peg_held_at_too_large_a_tilt_jams_in_the_bore() -> None:
    """The LT peg held rigidly 5 mrad off the axis stops where the tilted peg spans the bore.

    A peg of radius r tilted by theta spans the bore of radius R once L sin(theta) + 2 r cos(theta)
    = 2 R, L being the length engaged below the bore's upper edge (at the chamfer's depth).
    """
    hole = PegHole6mm()
    tilt_rad = 5e-3
    model, data = _peg_scene(hole, hole.peg_diameter_m, peg_tilt_rad=(0.0, tilt_rad))
    _apply(model, data, (0.0, 0.0, -INSERT_FORCE_N), 1500)
    _, height = hole.tip_in_hole_frame(data)
    penetration_m = _max_penetration_m(data)
    r_peg = 0.5 * hole.peg_diameter_m

    def jam_depth_m(play_m: float) -> float:
        engaged_m = (2.0 * (hole.hole_radius_m - r_peg * math.cos(tilt_rad)) + play_m) / math.sin(tilt_rad)
        return hole.chamfer_m + engaged_m + r_peg * math.sin(tilt_rad)  # + the low edge below the tip

    print(
        f"{hole.name} held at {tilt_rad * 1e3:.0f} mrad: stopped {-height * 1e3:.3f} mm deep (rigid "
        f"geometry {jam_depth_m(0.0) * 1e3:.3f} mm), sinking {-data.qvel[2] * 1e6:.0f} um/s, "
        f"penetration {penetration_m * 1e6:.2f} um"
    )
    assert penetration_m < SOFTNESS_M
    assert jam_depth_m(0.0) - SOFTNESS_M < -height < jam_depth_m(2.0 * SOFTNESS_M) < hole.depth_m
    flags = hole.flags(model, data, 0.0)
    assert not flags["inserted"] and not hole.process_complete(flags)
    # Stalled: 8 N would drive a free peg at 0.4 m/s through the slides' damping.
    assert abs(data.qvel[2]) < 1e-3 * INSERT_FORCE_N / SLIDE_DAMPING_NS_PER_M


def test_peg_ht_process_succeeds_with_the_oracle(tmp_path: Path) -> None:
    path = recipes_dir() / "peg-ht.yaml"
    recipe = load_recipe(path)
    # Seed 3 draws a 0.9 mm offset: a short run (about 6 s simulated) through all four BOs.
    result = run_trial(recipe, path.read_text(encoding="utf-8"), "A", "oracle", 3, tmp_path / "peg.mcap")
    assert result.success, result.detail
    assert len(result.bo_end_times_s) == 4
    assert result.tank_min_j >= 0.0
