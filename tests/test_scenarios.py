"""The disturbance scenarios (blendctl.experiments.scenarios): one definition for the campaigns
of scripts/scenarios.sh and for bench_loop.py --scenario."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from blendctl.experiments import scenarios
from blendctl.recipe import Recipe, apply_overrides, resolve_process

PROCESSES = ("usb", "peg-lt", "peg-ht", "screw-small", "screw-big")
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "scenarios.sh"


def _recipe(process: str, name: str) -> Recipe:
    path = resolve_process(process)
    return apply_overrides(path.read_text(encoding="utf-8"), list(scenarios.overrides(name)), str(path))[0]


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_every_scenario_applies_to_every_process_with_recovery_on(name: str) -> None:
    for process in PROCESSES:
        recipe = _recipe(process, name)
        assert recipe.simulation.recovery
        disturbances = recipe.simulation.disturbances
        assert len(disturbances) == (0 if name == "recovery-on" else 1)
        labels = {bo.label for bo in recipe.bos}
        for dist in disturbances:  # a search or insertion BO this recipe has is named
            assert labels & set(dist.during), (process, dist.during)


def test_the_distances_and_pushes_are_the_declared_ones() -> None:
    shift = _recipe("usb", "shift-insert-2mm").simulation.disturbances[0]
    assert shift.kind == "fixture_shift" and tuple(shift.distance_m) == (0.002, 0.002)
    push = _recipe("usb", "push-search").simulation.disturbances[0]
    assert push.kind == "push" and tuple(push.force_n) == (10.0, 30.0)
    assert tuple(push.duration_s) == (0.1, 0.3)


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
