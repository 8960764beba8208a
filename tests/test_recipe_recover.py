"""Every BO of every shipped recipe says what happens when it fails (issue 27, point 4).

The convention: a BO either declares ``recover`` or carries, inside its block of the recipe's
text, a comment line starting ``# no recover:`` that says why none applies. The recipes are read
as text (comments are not in the parsed model) and each block is matched to the parsed BO.
The slow test runs a search that a push threw off course and shows the declared recovery saves it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.recipe.overrides import load_with_overrides
from blendctl.runlog import read_run
from blendctl.vocabulary import EventKind, Method

NO_RECOVER = "# no recover:"
_BO_START = re.compile(r"^  - kind: (\w+)\s*$")
_RECOVER = re.compile(r"^    recover:")

SHIPPED = sorted(p.stem for p in recipes_dir().glob("*.yaml"))


def _bo_blocks(text: str) -> list[tuple[str, list[str]]]:
    """(kind, lines) of each BO item of the top-level ``bos:`` list, in order."""
    blocks: list[tuple[str, list[str]]] = []
    inside = False
    for line in text.splitlines():
        if line.startswith("bos:"):
            inside = True
            continue
        if not inside:
            continue
        if line and not line[0].isspace() and not line.startswith("#"):  # the next top-level key
            break
        start = _BO_START.match(line)
        if start:
            blocks.append((start.group(1), []))
        elif blocks:
            blocks[-1][1].append(line)
    return blocks


def test_the_shipped_recipes_are_found() -> None:
    assert {"usb", "peg-lt", "peg-ht", "screw-small", "screw-big", "touch"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_bo_declares_recover_or_says_why_not(name: str) -> None:
    path = recipes_dir() / f"{name}.yaml"
    blocks = _bo_blocks(path.read_text(encoding="utf-8"))
    recipe = load_recipe(path)
    assert [kind for kind, _ in blocks] == [bo.kind for bo in recipe.bos], "one text block per BO"
    for i, ((kind, lines), bo) in enumerate(zip(blocks, recipe.bos, strict=True)):
        declared = any(_RECOVER.match(line) for line in lines)
        assert declared == (bo.recover is not None), f"{name} BO {i} ({kind}): recover not at the BO's level"
        reasons = [line.strip() for line in lines if line.strip().startswith(NO_RECOVER)]
        if declared:
            assert not reasons, f"{name} BO {i} ({kind}) declares recover and says it has none"
        else:
            assert reasons, f"{name} BO {i} ({kind}): no recover and no '{NO_RECOVER} <why>' comment"
            assert len(reasons[0]) > len(NO_RECOVER) + 20, f"{name} BO {i} ({kind}): say why"


PUSH_SEARCH = (
    "simulation.recovery=true",
    "simulation.disturbances=[{kind: push, during: [find_socket, find_hole, find_screw], "
    "after_s: [0.1, 0.4], force_n: [10, 30], duration_s: [0.1, 0.3]}]",
)


@pytest.mark.slow
def test_a_search_pushed_off_course_recovers_and_completes(tmp_path: Path) -> None:
    """peg-lt at the training position T1, training seed 1007 (the push-search scenario's 29 N
    for 0.29 s): the peg comes to rest ~28 mm off the hole and the search times out; its recover
    goes back to move_to_pose and the second search finds the hole (oracle switching)."""
    recipe, text = load_with_overrides(recipes_dir() / "peg-lt.yaml", PUSH_SEARCH)
    log = tmp_path / "pushed.mcap"
    result = run_trial(recipe, text, "T1", Method.ORACLE, 1007, log)
    events = read_run(log).events
    assert [e["kind"] for e in events].count(EventKind.DISTURBANCE) == 1
    (rec,) = [e for e in events if e["kind"] == EventKind.RECOVERY]
    assert (rec["from_bo"], rec["to_bo"], rec["reason"]) == ("find_hole", "move_to_pose", "bo_timeout")
    assert result.completed is True and result.recoveries == 1


@pytest.mark.slow
def test_a_plug_pushed_onto_the_housing_flank_is_lifted_clear_and_completes(tmp_path: Path) -> None:
    """usb at T1, training seed 1007 (the push-search scenario's 29 N for 0.29 s): the push throws
    the plug off the lead-in onto the flank of the housing, below its top face, and the search
    times out. The recovery's move-to-pose first rises straight up to the approach height (a
    straight line to the approach dragged the plug into the flank and timed out), then the
    process completes (oracle switching)."""
    recipe, text = load_with_overrides(recipes_dir() / "usb.yaml", PUSH_SEARCH)
    log = tmp_path / "pushed.mcap"
    result = run_trial(recipe, text, "T1", Method.ORACLE, 1007, log)
    events = read_run(log).events
    (rec,) = [e for e in events if e["kind"] == EventKind.RECOVERY]
    assert (rec["from_bo"], rec["to_bo"], rec["reason"]) == ("find_socket", "move_to_pose", "bo_timeout")
    ends = [e for e in events if e["kind"] == EventKind.BO_END and e["bo"] == "move_to_pose"]
    assert len(ends) == 2 and ends[1]["cause"] == "pose_reached"
    assert result.completed is True and result.recoveries == 1
