"""The disturbance scenarios (blendctl.experiments.scenarios): one definition for the campaigns
of scripts/scenarios.sh and for bench_loop.py --scenario."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from blendctl.errors import RecipeError
from blendctl.experiments import scenarios
from blendctl.recipe import Recipe, Reflex, apply_overrides, disturbance_bo, resolve_process
from blendctl.recipe.schema import MAX_PUSH_N

PROCESSES = ("usb", "peg-lt", "peg-ht", "screw-small", "screw-big")
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "scenarios.sh"
RECIPES = Path(__file__).resolve().parents[1] / "recipes"

N_DISTURBANCES = {"recovery-on": 0, "reflex-push-large": 2, "contact-and-screw": 3}
"""Disturbances a scenario declares (one where not named)."""

INTENDED_BOS: dict[str, dict[str, list[str]]] = {
    "reflex-push-large": {
        "usb": ["find_socket", "plug"],
        "peg-lt": ["find_hole", "insert"],
        "peg-ht": ["find_hole", "insert"],
        "screw-small": ["find_screw", "screw"],
        "screw-big": ["find_screw", "screw"],
    },
    "contact-and-screw": {
        "usb": ["establish_contact", "find_socket", "plug"],
        "peg-lt": ["establish_contact", "find_hole", "insert"],
        "peg-ht": ["establish_contact", "find_hole", "insert"],
        "screw-small": ["establish_contact", "find_screw", "screw"],
        "screw-big": ["establish_contact", "find_screw", "screw"],
    },
}
"""The BO each disturbance of the two later scenarios acts in, per process, in their order."""

SHORTEST_CONTACT_S = 1.537
"""Shortest establish contact measured (first active to end): oracle, peg-lt and peg-ht at T3,
seed 102 (blendctl/experiments/scenarios.py)."""


def _recipe(process: str, name: str) -> Recipe:
    path = resolve_process(process)
    return apply_overrides(path.read_text(encoding="utf-8"), list(scenarios.overrides(name)), str(path))[0]


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_every_scenario_applies_to_every_process_with_recovery_on(name: str) -> None:
    for process in PROCESSES:
        recipe = _recipe(process, name)
        assert recipe.simulation.recovery
        disturbances = recipe.simulation.disturbances
        assert len(disturbances) == N_DISTURBANCES.get(name, 1)
        labels = {bo.label for bo in recipe.bos}
        for dist in disturbances:  # a search or insertion BO this recipe has is named
            assert labels & set(dist.during), (process, dist.during)


def test_the_distances_and_pushes_are_the_declared_ones() -> None:
    shift = _recipe("usb", "shift-insert-2mm").simulation.disturbances[0]
    assert shift.kind == "fixture_shift" and tuple(shift.distance_m) == (0.002, 0.002)
    push = _recipe("usb", "push-search").simulation.disturbances[0]
    assert push.kind == "push" and tuple(push.force_n) == (10.0, 30.0)
    assert tuple(push.duration_s) == (0.1, 0.3)


@pytest.mark.parametrize("name", list(INTENDED_BOS))
def test_the_later_scenarios_act_in_the_intended_bos_of_each_process(name: str) -> None:
    for process, expected in INTENDED_BOS[name].items():
        recipe = _recipe(process, name)
        acts_in = []
        for dist in recipe.simulation.disturbances:
            i = disturbance_bo(dist.during, recipe.bos)
            assert i is not None, (process, dist.during)
            acts_in.append(recipe.bos[i].label)
        assert acts_in == expected, (process, acts_in)


@pytest.mark.parametrize("name", list(INTENDED_BOS))
def test_the_later_scenarios_apply_to_every_shipped_recipe_with_the_named_bos(name: str) -> None:
    """Every shipped recipe (touch too) validates with the scenario where it has a BO for each
    disturbance; one that lacks one is refused, naming the disturbance."""
    applied = set()
    for path in sorted(RECIPES.glob("*.yaml")):
        text = path.read_text(encoding="utf-8")
        plain = apply_overrides(text, list(scenarios.overrides("recovery-on")), path.name)[0]
        kinds = {bo.kind for bo in plain.bos} | {bo.label for bo in plain.bos}
        wanted = [set(labels) for labels in _during(name)]
        if all(kinds & w for w in wanted):
            recipe = apply_overrides(text, list(scenarios.overrides(name)), path.name)[0]
            assert recipe.simulation.recovery and len(recipe.simulation.disturbances) == len(wanted)
            applied.add(path.stem)
        else:
            with pytest.raises(RecipeError, match=r"simulation\.disturbances"):
                apply_overrides(text, list(scenarios.overrides(name)), path.name)
    assert applied == set(PROCESSES)  # touch has no search: these scenarios skip it


def _during(name: str) -> list[tuple[str, ...]]:
    """The ``during`` of each disturbance of scenario ``name`` (read through the usb recipe)."""
    return [tuple(d.during) for d in _recipe("usb", name).simulation.disturbances]


def test_the_large_pushes_trip_the_default_reflex_when_nothing_holds_the_tool() -> None:
    """reflex-push-large: the reflex at its defaults, and every push horizontal and large enough that
    its larger axis (at least |F| / sqrt 2) passes the x/y thresholds, within MAX_PUSH_N."""
    for process in PROCESSES:
        sim = _recipe(process, "reflex-push-large").simulation
        assert sim.recovery and sim.reflex == Reflex()
        for push in sim.disturbances:
            assert push.kind == "push" and tuple(push.elevation_rad) == (0.0, 0.0)
            assert tuple(push.force_n) == (40.0, 60.0) and push.force_n[1] <= MAX_PUSH_N
            assert push.force_n[0] / math.sqrt(2) > max(sim.reflex.force_n[:2])
            assert tuple(push.duration_s) == (0.1, 0.3) and push.duration_s[1] < sim.reflex.hold_s
            assert tuple(push.after_s) == (0.1, 0.4)


def test_contact_and_screw_disturbs_establish_contact_before_its_shortest_end() -> None:
    for process in PROCESSES:
        sim = _recipe(process, "contact-and-screw").simulation
        assert sim.reflex is None  # the reflex stays off: the disturbances alone
        push, shift, push_in = sim.disturbances
        assert push.kind == "push" and push.during == ("establish_contact",)
        assert push.after_s[1] + push.duration_s[1] < SHORTEST_CONTACT_S
        assert tuple(push.force_n) == (10.0, 30.0)
        assert shift.kind == "fixture_shift" and tuple(shift.distance_m) == (0.001, 0.001)
        assert push_in.kind == "push" and tuple(push_in.force_n) == (10.0, 30.0)


def test_the_campaign_script_runs_every_scenario_by_default() -> None:
    text = SCRIPT.read_text(encoding="utf-8")
    default = text.split("names=(", 2)[2].split(")", 1)[0].split()
    assert default == list(scenarios.SCENARIOS)


def test_the_module_prints_a_scenarios_overrides_and_refuses_an_unknown_one() -> None:
    run = [sys.executable, "-m", "blendctl.experiments.scenarios"]
    ok = subprocess.run([*run, "push-insert"], capture_output=True, text=True, check=False)
    assert ok.returncode == 0 and ok.stdout.splitlines() == list(scenarios.overrides("push-insert"))
    bad = subprocess.run([*run, "push-everywhere"], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "unknown scenario 'push-everywhere'" in bad.stderr
    assert "push-insert" in bad.stderr and "Traceback" not in bad.stderr
    none = subprocess.run(run, capture_output=True, text=True, check=False)
    assert none.returncode == 2 and "usage" in none.stderr


def test_the_campaign_script_refuses_an_unknown_scenario_before_running_anything(tmp_path: Path) -> None:
    env = {
        **os.environ,
        "BLENDCTL_SCENARIOS_OUT": str(tmp_path),
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
    }
    bad = subprocess.run(
        ["bash", str(SCRIPT), "push-everywhere"], capture_output=True, text=True, check=False, env=env
    )
    assert bad.returncode == 2 and "unknown scenario" in bad.stderr
    assert not any(tmp_path.iterdir())
