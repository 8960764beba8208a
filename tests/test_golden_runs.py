"""Runs stay bit-identical: a small set of real trials against their golden record.

``tests/golden/runs.json`` holds, for each trial below, the SHA-256 of every ``/step`` field's
float32 bytes, the events (without wall times) and the result's numbers. A refactoring must
leave all of it equal. The file was first written from logs of the code before the BO
sequencer was split out of the executor (issue 13), so it pins the behaviour across that change.

After a change that is *meant* to change what a run computes, regenerate it and say why in the
commit:

    BLENDCTL_REGEN_GOLDEN=1 python -m pytest tests/test_golden_runs.py
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import pytest

from blendctl.executor import run_trial
from blendctl.recipe import Recipe
from blendctl.runlog import read_run
from blendctl.vocabulary import Method

GOLDEN = Path(__file__).parent / "golden" / "runs.json"
REGEN = os.environ.get("BLENDCTL_REGEN_GOLDEN") == "1"

TRIALS = (
    ("A", Method.ORACLE, 1),  # sigmoid blends
    ("B", Method.BASELINE, 2),  # hard switches
    ("A", Method.LEARNED, 1),  # the detector thread and its wait
)
"""(position, method, seed) of the touch trials pinned."""

WALL_KEYS = frozenset({"loop_wall_s"})
"""Entries that are wall-clock measurements, not results."""

RESULT_KEYS = (
    "success",
    "reason",
    "detail",
    "duration_s",
    "completion_time_s",
    "tank_min_j",
    "bo_end_times_s",
    "bo_tank_change_j",
)


def fingerprint(log: Path, result: dict[str, Any]) -> dict[str, Any]:
    """What must not change: per-field hashes of /step, the events, the result's numbers."""
    run = read_run(log)
    steps = {name: hashlib.sha256(values.tobytes()).hexdigest() for name, values in run.fields.items()}
    steps["t_s"] = hashlib.sha256(run.t_s.tobytes()).hexdigest()
    events = [{k: v for k, v in ev.items() if k not in WALL_KEYS} for ev in run.events]
    return {
        "n_steps": run.n_steps,
        "steps_sha256": steps,
        "events": events,
        "result": {k: result[k] for k in RESULT_KEYS},
    }


def trial_id(position: str, method: str, seed: int) -> str:
    return f"touch/{position}-{method}-s{seed}"


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    if REGEN:
        return {}
    return dict(json.loads(GOLDEN.read_text(encoding="utf-8")))


@pytest.mark.parametrize(("position", "method", "seed"), TRIALS, ids=[trial_id(*t) for t in TRIALS])
def test_run_matches_its_golden_record(
    position: str,
    method: Method,
    seed: int,
    touch_recipe: Recipe,
    touch_text: str,
    golden: dict[str, Any],
    tmp_path: Path,
) -> None:
    log = tmp_path / "run.mcap"
    result = run_trial(touch_recipe, touch_text, position, method, seed, log).to_json()
    got = fingerprint(log, result)
    key = trial_id(position, method, seed)
    if REGEN:
        data = json.loads(GOLDEN.read_text(encoding="utf-8")) if GOLDEN.exists() else {}
        data[key] = got
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        pytest.skip(f"regenerated {GOLDEN.name}: {key}")
    want = golden[key]
    assert got["n_steps"] == want["n_steps"]
    assert got["steps_sha256"] == want["steps_sha256"], "a /step field changed"
    assert got["events"] == want["events"]
    assert got["result"] == want["result"]
