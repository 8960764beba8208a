"""The five process variants of the paper: recipes follow Sec. III.B, Table I and Table II."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from blendctl.dynamics import PandaDynamics
from blendctl.executor import run_trial
from blendctl.recipe import Recipe, load_recipe, recipes_dir
from blendctl.runlog import RunLog, read_run
from blendctl.sim.robot import panda_urdf_with_tool
from blendctl.sim.tools import TOOLS

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

VARIANTS = {
    "usb": ["move_to_pose", "establish_contact", "find_socket", "plug", "unplug"],
    "peg-lt": ["move_to_pose", "establish_contact", "find_hole", "insert"],
    "peg-ht": ["move_to_pose", "establish_contact", "find_hole", "insert"],
    "screw-small": ["move_to_pose", "establish_contact", "find_screw", "screw"],
    "screw-big": ["move_to_pose", "establish_contact", "find_screw", "screw"],
}
X_A = (0.465, -0.156, 0.094, 0.962, -0.275, -0.002)
X_B = (0.381, 0.192, 0.025, 0.955, -0.297, -0.003)
TABLE_I_STIFFNESS = {
    "move_to_pose": (700, 700, 700, 50, 50, 50),
    "establish_contact": (700, 700, 700, 50, 50, 50),
    "find_socket": (450, 450, 0, 10, 10, 8),
    "find_hole": (700, 700, 0, 50, 50, 50),
}
TABLE_II = {
    "establish_contact": (0.90, 2),
    "find_hole": (0.90, 2),
    "find_socket": (0.85, 3),
    "plug": (0.80, 8),
    "screw_driving": (0.90, 4),
    "insert": (0.80, 8),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variant_recipe_follows_the_paper(variant: str) -> None:
    recipe = load_recipe(recipes_dir() / f"{variant}.yaml")
    assert [bo.kind for bo in recipe.bos] == VARIANTS[variant]  # Sec. III.B
    assert recipe.positions.A.xyz_m + recipe.positions.A.quat_xyz == X_A
    assert recipe.positions.B.xyz_m + recipe.positions.B.quat_xyz == X_B
    assert len(recipe.positions.training) >= 3
    assert recipe.tank.initial_j == 1.0  # E_tank(0) = 1 J (Fig. 5)
    for bo in recipe.bos:
        if bo.kind in TABLE_I_STIFFNESS:
            assert bo.gains.stiffness == TABLE_I_STIFFNESS[bo.kind]
        assert bo.gains.damping == "critical" and bo.gains.force_p == 0.5 and bo.gains.force_i == 0.5
        learned = bo.termination.learned
        if learned is not None:
            assert (learned.threshold, learned.moving_average) == TABLE_II[learned.model]
        assert bo.termination.baseline is not None or bo.termination.condition is not None
    assert recipe.simulation.randomisation.fixture_offset_m > 0.0  # the searches have real work


# --- end to end in the uncertain world ------------------------------------------------------------

# Tuning seeds of scripts/tune_baseline.py (never evaluation seeds), with the outcome the baseline
# has on them at A: it was tuned there, yet a position threshold cannot follow the trial's height
# uncertainty everywhere; the screw BO's threshold fits one tuning seed (105) and leaves the
# screw short on others (103): the paper's baseline failure, kept as a regression check.
ORACLE_SEEDS = (102, 103)
BASELINE_CASES = {
    "usb": {102: "success", 103: "success"},
    "peg-lt": {102: "success", 103: "success"},
    "peg-ht": {102: "success", 103: "success"},
    "screw-small": {105: "success", 103: "process_not_complete"},
    "screw-big": {105: "success", 103: "process_not_complete"},
}
END_TO_END = [(v, "oracle", s, "success") for v in VARIANTS for s in ORACLE_SEEDS] + [
    (v, "baseline", s, reason) for v, cases in BASELINE_CASES.items() for s, reason in cases.items()
]


def check_log(run: RunLog, recipe: Recipe) -> None:
    """What every run log must show (issue: a world as uncertain as a real cell)."""
    meta = run.metadata
    believed = json.loads(meta["fixture_pose_believed"])
    true = json.loads(meta["fixture_pose_true"])
    tool = json.loads(meta["tool_error"])
    assert set(believed) == set(true) == {"position_m", "yaw_rad", "tilt_rad", "tilt_angle_rad"}
    assert set(tool) == {"length_m", "mass_kg", "com_m"}
    rnd = recipe.simulation.randomisation
    offset = np.subtract(true["position_m"], believed["position_m"])
    assert np.hypot(*offset[:2]) <= rnd.fixture_offset_m + 1e-12
    assert abs(offset[2]) <= rnd.fixture_height_m + 1e-12
    assert abs(true["yaw_rad"] - believed["yaw_rad"]) <= rnd.fixture_yaw_rad + 1e-12
    assert believed["tilt_angle_rad"] == 0.0 and true["tilt_angle_rad"] <= rnd.fixture_tilt_rad + 1e-12
    assert abs(tool["length_m"]) <= rnd.tool_length_m + 1e-12
    # Through the post-roll after the last BO the reference pose stays fixed and f_d is zero.
    hold = run.fields["active_bo"][:, 0] == len(recipe.bos)
    if run.outcome is not None and run.outcome["reason"] in ("success", "process_not_complete"):
        assert abs(hold.sum() - recipe.simulation.post_roll_s / recipe.simulation.dt_s) <= 1
        assert np.all(np.diff(np.flatnonzero(hold)) == 1) and hold[-1]  # one stretch, to the end
    if hold.any():
        assert np.ptp(run.fields["ref_pose"][hold], axis=0).max() == 0.0
        assert not run.fields["wrench_target"][hold].any()
        assert not run.fields["weights"][hold].any()  # no BO acts in the hold


@pytest.mark.parametrize(("variant", "method", "seed", "reason"), END_TO_END)
def test_variant_end_to_end_at_a(variant: str, method: str, seed: int, reason: str, tmp_path: Path) -> None:
    path = recipes_dir() / f"{variant}.yaml"
    recipe = load_recipe(path)
    result = run_trial(recipe, path.read_text(encoding="utf-8"), "A", method, seed, tmp_path / "run.mcap")
    run = read_run(result.log)
    check_log(run, recipe)
    assert result.reason == reason, (result.reason, result.detail)
    assert len(result.bo_end_times_s) == len(recipe.bos)
    assert result.tank_min_j > 0.0
    true_ends = {e["index"] for e in run.events if e["kind"] == "true_end"}
    if reason == "success":
        assert true_ends == {i for i, bo in enumerate(recipe.bos) if bo.kind != "move_to_pose"}


def test_a_screw_threshold_a_few_mm_short_leaves_the_screw_short(tmp_path: Path) -> None:
    """The hold after the last BO does not drive the screw home: process_not_complete."""
    path = recipes_dir() / "screw-small.yaml"
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    screw = data["bos"][-1]["termination"]["baseline"]
    screw["value_m"] += 0.003  # 3 mm above the tuned seat height
    recipe = Recipe.model_validate(data)
    result = run_trial(recipe, yaml.safe_dump(data), "A", "baseline", 105, tmp_path / "short.mcap")
    assert result.reason == "process_not_complete", (result.reason, result.detail)
    run = read_run(result.log)
    check_log(run, recipe)
    assert "true_end" not in [e["kind"] for e in run.events if e.get("index") == len(recipe.bos) - 1]


def test_tank_counts_the_power_of_the_applied_torques(tmp_path: Path) -> None:
    """E_tank(k) = E(0) - sum q_dot^T (tau - g(q)) dt over the logged (measured) q, q_dot and tau."""
    path = recipes_dir() / "usb.yaml"
    recipe = load_recipe(path)
    result = run_trial(recipe, path.read_text(encoding="utf-8"), "A", "oracle", 102, tmp_path / "run.mcap")
    run = read_run(result.log)
    dyn = PandaDynamics(panda_urdf_with_tool(TOOLS[recipe.tool]))  # the controller's model
    q, dq, tau = (run.fields[n].astype(float) for n in ("q", "dq", "tau"))
    gravity = np.array([dyn.compute(qk, np.zeros(7))[3] for qk in q])
    power = np.einsum("ij,ij->i", dq, tau - gravity)
    energy = recipe.tank.initial_j - np.cumsum(power) * recipe.simulation.dt_s
    assert np.abs(energy - run.fields["tank"][:, 0]).max() < 1e-4
    # What the null-space posture term and the clipping add to x_dot^T f' of (25) (printed for
    # docs/design.md): the tank counts it, whatever its size.
    task = np.einsum("ij,ij->i", run.fields["pqm"][:, 6:12].astype(float), run.fields["wrench_applied"])
    extra = np.cumsum(power - task) * recipe.simulation.dt_s
    print(f"tank: null-space + clipping energy {extra[-1]:+.2e} J (extreme {np.abs(extra).max():.2e} J)")
