"""What once set the controller's p99.9 stays out of the loop: big noise draws and garbage collections."""

from __future__ import annotations

import gc
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blendctl import executor
from blendctl import recipe as rc
from blendctl.recipe import load_recipe, recipes_dir

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)


def test_sensor_noise_does_not_depend_on_the_block_size() -> None:
    """Small blocks keep each draw short; the values are those of one big draw, bit for bit."""
    cfg = rc.Noise(joint_position_rad=1e-4, joint_velocity_rad_s=1e-3)
    small = executor.SensorNoise(cfg, np.random.default_rng([7, 1]))
    big = executor.SensorNoise(cfg, np.random.default_rng([7, 1]))
    big.BLOCK = 1000  # the block size until 2026-12-17
    assert small.BLOCK < 100
    for _ in range(2 * big.BLOCK + 3):
        for x, y in zip(big.next(), small.next(), strict=True):
            np.testing.assert_array_equal(x, y)


def test_no_garbage_collection_runs_inside_the_loop(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    enabled: list[bool] = []  # at each physics step
    collections = [0]
    at_step: list[int] = []  # collections so far, at each physics step
    step = executor.mujoco.mj_step

    def recording_step(model: Any, data: Any) -> None:
        enabled.append(gc.isenabled())
        at_step.append(collections[0])
        step(model, data)

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        collections[0] += phase == "start"

    monkeypatch.setattr(executor.mujoco, "mj_step", recording_step)
    path = recipes_dir() / "touch.yaml"
    gc.callbacks.append(on_gc)
    try:
        result = executor.run_trial(
            load_recipe(path), path.read_text(encoding="utf-8"), "A", "oracle", 1, tmp_path / "t.mcap"
        )
    finally:
        gc.callbacks.remove(on_gc)
    assert result.success, result.reason
    assert len(enabled) > 1000 and not any(enabled)  # collection off at every step
    assert at_step[-1] == at_step[0]  # none ran between the first physics step and the last
    assert gc.isenabled()  # and back on after the run
