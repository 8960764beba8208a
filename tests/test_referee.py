"""The referee on real worlds: flags are plain bools, and a switch far from the goal is premature.

Regression: a fixture flag computed from numpy comparisons is ``numpy.False_``, which is not
``False``; the referee's "true end not yet happened" test (``is False``) then let a search that
ended with the tool nowhere near the socket or hole pass unjudged.
"""

from __future__ import annotations

import pytest

from blendctl.executor import build_trial_world
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.referee import PREMATURE_GRACE_S, Referee, RunEnded
from blendctl.sim.truth import GroundTruth
from blendctl.trial import TrialSetup

VARIANTS = ("usb", "peg-ht", "peg-lt", "screw-small", "screw-big", "touch")


def _truth(variant: str) -> tuple[GroundTruth, list]:
    recipe = load_recipe(recipes_dir() / f"{variant}.yaml")
    _, _, world = build_trial_world(recipe, "A", TrialSetup.draw(recipe, 1))
    truth = GroundTruth(world)
    truth.update()
    return truth, list(recipe.bos)


@pytest.mark.parametrize("variant", VARIANTS)
def test_flags_are_python_bools(variant: str) -> None:
    truth, _ = _truth(variant)
    assert truth.flags
    assert {k: type(v) for k, v in truth.flags.items()} == dict.fromkeys(truth.flags, bool)


@pytest.mark.parametrize("variant", ["usb", "peg-ht", "peg-lt"])
def test_a_search_ended_with_the_tool_in_the_air_is_premature(variant: str) -> None:
    truth, bos = _truth(variant)  # the robot at its start pose, far above the fixture
    search = next(i for i, bo in enumerate(bos) if bo.kind in ("find_socket", "find_hole"))
    referee = Referee(truth, bos, max_contact_force_n=1e9)
    referee.bo_ended(search, 1.0)
    referee.check(1.0 + PREMATURE_GRACE_S / 2)  # within the grace: not yet
    with pytest.raises(RunEnded) as ended:
        referee.check(1.0 + 2 * PREMATURE_GRACE_S)
    assert (ended.value.success, ended.value.reason) == (False, "premature_transition")
