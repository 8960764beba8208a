"""Peg-hole fixtures: physics sanity on small scenes, ground truth, and one end-to-end process."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.sim.fixtures.peg import PegHole, PegHole3mm, PegHole6mm
from blendctl.sim.robot import TIP_FRAME
from blendctl.sim.scene import CONTACT_SOLREF, configure

FEATURE = np.array([0.4, 0.0, 0.03])  # hole mouth [m]
PEG_MASS_KG = 2.0  # about the Panda's translational Cartesian inertia at the tool tip [kg]
FRICTION = 0.4


def _peg_scene(
    hole: PegHole, peg_diameter_m: float, start_xy_m: tuple[float, float] = (0.0, 0.0)
) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The fixture and a peg on x/y/z slide joints (no tilt), its tip 0.5 mm above the mouth plane."""
    spec = mujoco.MjSpec()
    configure(spec, 0.001)
    hole.add_to(spec, FEATURE, FRICTION, CONTACT_SOLREF)
    body = spec.worldbody.add_body()
    body.name = TIP_FRAME
    body.pos = FEATURE + np.array([start_xy_m[0], start_xy_m[1], 0.0005])
    body.mass = PEG_MASS_KG
    body.inertia = np.array([1e-3, 1e-3, 1e-4])
    body.explicitinertial = True
    for axis in np.eye(3):
        joint = body.add_joint()
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = axis
        joint.damping = np.array([20.0, 0.0, 0.0])
    geom = body.add_geom()  # tip at the body origin, peg body above it
    geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    geom.size = np.array([0.5 * peg_diameter_m, 0.015, 0.0])
    geom.pos = np.array([0.0, 0.0, 0.015])
    geom.friction = np.array([FRICTION, 0.005, 0.0001])
    geom.solref = np.array(CONTACT_SOLREF)
    geom.group = 1
    model = spec.compile()
    hole.bind(model)
    return model, mujoco.MjData(model)


def _push(hole: PegHole, peg_diameter_m: float, force_n: float, start_xy_m=(0.0, 0.0)) -> dict:
    """Push the peg down with ``force_n`` for 1 s; tip (lateral, height) relative to the hole and flags."""
    model, data = _peg_scene(hole, peg_diameter_m, start_xy_m)
    body = model.body(TIP_FRAME).id
    lowest = np.inf
    for _ in range(1000):
        data.xfrc_applied[body, 2] = -force_n
        mujoco.mj_step(model, data)
        lowest = min(lowest, hole.tip_in_hole_frame(data)[1])
    lateral, height = hole.tip_in_hole_frame(data)
    return {"lateral": lateral, "height": height, "lowest": lowest, "flags": hole.flags(model, data, 0.0)}


@pytest.mark.parametrize("cls", [PegHole6mm, PegHole3mm])
@pytest.mark.parametrize(("interference_m", "force_n"), [(5e-5, 100.0), (1e-5, 30.0)])
def test_interference_peg_stays_out_under_a_large_push(
    cls: type[PegHole], interference_m: float, force_n: float
) -> None:
    hole = cls()
    # Larger than the hole by 0.05 mm (pushed with 12x the recipes' 8 N insertion force) or by
    # only 0.01 mm: the clearance is resolved, not swallowed by contact softness.
    out = _push(hole, hole.peg_diameter_m + hole.clearance_m + interference_m, force_n)
    # It rests on the chamfer (1 mm deep) and never passes into the bore beyond soft-contact
    # penetration; the design peg goes 20 mm down.
    assert out["lowest"] > -(hole.chamfer_m + 0.001)
    assert not out["flags"]["inserted"]


@pytest.mark.parametrize("cls", [PegHole6mm, PegHole3mm])
def test_design_peg_enters_to_full_depth_under_a_moderate_push(cls: type[PegHole]) -> None:
    hole = cls()
    # Started 0.5 mm off the axis (inside the chamfer's capture radius): the chamfer centres it.
    out = _push(hole, hole.peg_diameter_m, 8.0, start_xy_m=(0.0005, 0.0))
    assert out["height"] < -(hole.depth_m - 0.0002)  # on the floor
    assert out["lateral"] < 0.5 * hole.clearance_m + 1e-5
    assert out["flags"]["inserted"] and out["flags"]["hole_found"]


def test_peg_beside_the_hole_rests_on_the_surface_without_finding_it() -> None:
    hole = PegHole6mm()
    out = _push(hole, hole.peg_diameter_m, 5.0, start_xy_m=(0.003, 0.0))  # 3 mm off: outside capture
    assert abs(out["height"]) < 5e-5
    assert not out["flags"]["hole_found"] and not out["flags"]["inserted"]


def test_clearances_are_the_papers() -> None:
    assert PegHole6mm.clearance_m == pytest.approx(0.03e-3)  # LT: < 0.03 mm
    assert PegHole3mm.clearance_m == pytest.approx(0.07e-3)  # HT: < 0.07 mm
    for cls in (PegHole6mm, PegHole3mm):
        assert cls().capture_radius_m > 0.001  # 1 mm chamfer plus the radial clearance


def test_peg_ht_process_succeeds_with_the_oracle(tmp_path: Path) -> None:
    path = recipes_dir() / "peg-ht.yaml"
    recipe = load_recipe(path)
    # Seed 3 draws a 0.9 mm offset: a short run (about 6 s simulated) through all four BOs.
    result = run_trial(recipe, path.read_text(encoding="utf-8"), "A", "oracle", 3, tmp_path / "peg.mcap")
    assert result.success, result.detail
    assert len(result.bo_end_times_s) == 4
    assert result.tank_min_j >= 0.0
