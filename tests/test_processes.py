"""The five process variants of the paper: recipes follow Sec. III.B, Table I and Table II."""

from __future__ import annotations

import pytest

from blendctl.recipe import load_recipe, recipes_dir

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
