"""The referee on real worlds: flags are plain bools, and a switch far from the goal is premature.

Regression: a fixture flag computed from numpy comparisons is ``numpy.False_``, which is not
``False``; the referee's "true end not yet happened" test (``is False``) then let a search that
ended with the tool nowhere near the socket or hole pass unjudged.
"""

from __future__ import annotations

import numpy as np
import pytest

from blendctl.executor import build_trial_world
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.referee import DAMAGE_HOLD_S, PREMATURE_GRACE_S, Referee, RunEnded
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


def _hold_force(
    referee: Referee, truth: GroundTruth, force_n: tuple[float, float, float], ms: int, t0: float
) -> None:
    for k in range(ms):
        truth.fixture_force_n = np.array(force_n)
        referee.check(t0 + k * 1e-3)


def test_damage_is_a_net_force_above_the_limit_held_for_its_time() -> None:
    truth, bos = _truth("peg-lt")  # the robot far above the hole: nothing else to judge
    referee = Referee(truth, bos, max_contact_force_n=150.0)
    # a 20-step spike (19 ms above the limit) is a solver transient, not a load the part carries
    _hold_force(referee, truth, (120.0, 0.0, 100.0), 20, 1.0)  # |F| = 156 N
    _hold_force(referee, truth, (0.0, 0.0, 0.0), 1, 1.02)  # below again: the clock restarts
    # a squeeze from several sides sums to kilonewtons of normal force with no net load
    truth.normal_force_n = 3000.0
    _hold_force(referee, truth, (3.0, -2.0, 1.0), 100, 1.1)
    with pytest.raises(RunEnded) as ended:
        _hold_force(referee, truth, (0.0, 160.0, 0.0), 21, 2.0)  # 20 ms held
    assert (ended.value.success, ended.value.completed, ended.value.reason) == (False, False, "damage")
    assert "150 N limit for 20 ms from 2.000 s (peak 160 N)" in ended.value.detail
    assert DAMAGE_HOLD_S == 0.02


def test_damage_stays_the_reason_after_an_earlier_recovered_failure() -> None:
    truth, bos = _truth("peg-lt")
    referee = Referee(truth, bos, max_contact_force_n=150.0, lenient=True)
    referee.bo_failed("no_progress", "BO 3 (insert) went less than 2 mm down")
    end = referee.ended(RunEnded(False, "damage", "net force on the part above the limit"))
    assert (end.reason, end.completed) == ("damage", False)
