"""Provoked failures end with the right reason in the log and the JSON, exit 1, no traceback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from blendctl.executor import TrialSetup
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.runlog import read_run

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

CLI = [sys.executable, "-m", "blendctl.cli"]


def _run_failing(recipe: Path, log_dir: Path, *options: str) -> dict[str, Any]:
    """``blendctl run RECIPE --pos A ... --json``: assert exit 1 without a traceback; the trial's JSON."""
    proc = subprocess.run(
        [*CLI, "run", str(recipe), "--pos", "A", *options, "--log-dir", str(log_dir), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["success"] is False
    return result


def _recipe(name: str) -> dict[str, Any]:
    return yaml.safe_load((recipes_dir() / f"{name}.yaml").read_text(encoding="utf-8"))


def _short_timeout(d: dict[str, Any]) -> None:
    d["bos"][1]["timeout_s"] = 0.3  # contact cannot be made in 0.3 s from 3 cm above


def _early_threshold(d: dict[str, Any]) -> None:
    # peg-lt: "contact" 2 cm above the surface; find-hole starts in the air and no contact follows
    d["bos"][1]["termination"]["baseline"]["value_m"] = 0.02


def _early_last_threshold(d: dict[str, Any]) -> None:
    # touch: the last BO ended 2 cm above the surface: the hold stays there, the process is not done
    d["bos"][1]["termination"]["baseline"]["value_m"] = 0.02


def _empty_tank(d: dict[str, Any]) -> None:
    d["tank"]["initial_j"] = 1e-4


def _force_limit(d: dict[str, Any]) -> None:
    # the baseline's contact threshold 3 mm below the plate: establish contact keeps pressing, and
    # the press's net force on the plate stays above a 0.3 N limit for longer than 20 ms (the
    # landing spike alone, tens of N for a few ms, is no damage)
    d["bos"][1]["termination"]["baseline"]["value_m"] = -0.003
    d["simulation"]["max_contact_force_n"] = 0.3


CASES = [
    ("timeout", "touch", _short_timeout, "oracle", "bo_timeout"),
    ("premature", "peg-lt", _early_threshold, "baseline", "premature_transition"),
    ("early_last", "touch", _early_last_threshold, "baseline", "process_not_complete"),
    ("tank", "touch", _empty_tank, "oracle", "tank_empty"),
    ("damage", "touch", _force_limit, "baseline", "damage"),
]


@pytest.mark.parametrize(("name", "process", "mutate", "method", "reason"), CASES, ids=[c[0] for c in CASES])
def test_provoked_failure(
    name: str, process: str, mutate: Any, method: str, reason: str, tmp_path: Path
) -> None:
    data = _recipe(process)
    mutate(data)
    recipe = tmp_path / f"{name}.yaml"
    recipe.write_text(yaml.safe_dump(data), encoding="utf-8")
    result = _run_failing(recipe, tmp_path, "--switch", method)
    assert result["reason"] == reason, result
    last = read_run(result["log"]).events[-1]
    assert last["kind"] == "failure" and last["reason"] == reason


def test_fixture_beyond_the_search_radius_times_out_the_search(tmp_path: Path) -> None:
    data = yaml.safe_load((recipes_dir() / "usb.yaml").read_text(encoding="utf-8"))
    search = next(bo for bo in data["bos"] if bo["kind"] == "find_socket")
    data["simulation"]["randomisation"]["fixture_offset_m"] = 0.012
    recipe = tmp_path / "far.yaml"
    recipe.write_text(yaml.safe_dump(data), encoding="utf-8")
    seed = 4  # draws an 11.7 mm offset: beyond the spiral's reach, still on the socket housing
    offset = TrialSetup.draw(load_recipe(recipe), seed).fixture_offset_m
    assert math.hypot(*offset) > search["max_radius_m"] + 0.003
    result = _run_failing(recipe, tmp_path, "--seed", str(seed), "--switch", "oracle")
    assert result["reason"] == "bo_timeout" and "find_socket" in result["detail"], result
    assert read_run(result["log"]).events[-1]["reason"] == "bo_timeout"


def test_nan_in_the_sensors_ends_the_run_as_a_controller_fault(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from blendctl import executor

    calls = [0]
    original = executor.SensorNoise.next

    def broken(self: executor.SensorNoise) -> tuple[Any, Any, Any, Any]:
        calls[0] += 1
        q, dq, tau, wrench = original(self)
        return (q, dq, tau * np.nan if calls[0] > 500 else tau, wrench)  # a torque sensor dies at 0.5 s

    monkeypatch.setattr(executor.SensorNoise, "next", broken)
    recipe = load_recipe(recipes_dir() / "touch.yaml")
    text = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    result = executor.run_trial(recipe, text, "A", "oracle", 1, tmp_path / "nan.mcap")
    assert not result.success and result.reason == "controller_fault" and "NaN" in result.detail
    assert 0.49 < result.duration_s < 0.52
    assert read_run(result.log).events[-1]["reason"] == "controller_fault"


def test_nan_in_the_commanded_wrench_ends_the_run_as_a_controller_fault(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from blendctl import executor
    from blendctl.sequencer import BOSequencer

    calls = [0]
    original = BOSequencer.step

    def broken(self: BOSequencer, *args: Any) -> Any:
        calls[0] += 1
        cmd = original(self, *args)
        return (
            cmd._replace(wrench=cmd.wrench * np.nan) if calls[0] > 300 else cmd
        )  # a controller bug at 0.3 s

    monkeypatch.setattr(BOSequencer, "step", broken)
    recipe = load_recipe(recipes_dir() / "touch.yaml")
    text = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    result = executor.run_trial(recipe, text, "A", "oracle", 1, tmp_path / "nan.mcap")
    assert not result.success and result.reason == "controller_fault"
    assert "commanded torques" in result.detail and 0.29 < result.duration_s < 0.31
    assert read_run(result.log).events[-1]["reason"] == "controller_fault"
