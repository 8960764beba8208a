"""The controller and the baseline never read the ground truth: replace it with garbage, nothing changes.

Every ground-truth query of the world goes through :class:`blendctl.sim.truth.GroundTruth`
(true contact wrench, fixture flags, process completion). Here it answers garbage: random
flags and random wrenches (bounded below the controller-fault limit, so the referee lets the
run go on). A baseline run must command bit-identical torques; the oracle, which is handed
the truth, must not (otherwise this test could not fail).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, parse_recipe, recipes_dir
from blendctl.runlog import read_run
from blendctl.sim.truth import GroundTruth

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

PROCESS = "screw-small"
SEED = 105  # a tuning seed (scripts/tune_baseline.py) the baseline succeeds on; not an evaluation seed


def _garbage_truth(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(0)
    real_update = GroundTruth.update

    def garbage(self: GroundTruth) -> None:
        real_update(self)  # the fixture's own bookkeeping runs; what it reports is thrown away
        self.wrench_true = rng.normal(0.0, 50.0, 6)
        self.normal_force_n = float(rng.uniform(0.0, 100.0))  # below the 150 N fault limit
        self.flags = {key: bool(rng.random() < 0.5) for key in self.flags}

    monkeypatch.setattr(GroundTruth, "update", garbage)
    monkeypatch.setattr(GroundTruth, "process_complete", lambda self: bool(rng.random() < 0.5))


def _runs(method: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    path = recipes_dir() / f"{PROCESS}.yaml"
    recipe, text = load_recipe(path), path.read_text(encoding="utf-8")
    clean = read_run(run_trial(recipe, text, "A", method, SEED, tmp_path / f"{method}-clean.mcap").log)
    with monkeypatch.context() as m:
        _garbage_truth(m)
        dirty = read_run(run_trial(recipe, text, "A", method, SEED, tmp_path / f"{method}-garbage.mcap").log)
    return clean, dirty


def test_baseline_torques_are_bit_identical_when_the_truth_is_garbage(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clean, dirty = _runs("baseline", tmp_path, monkeypatch)
    assert clean.outcome is not None and clean.outcome["reason"] == "success", clean.outcome
    # The referee saw garbage but the run is as long: the controller and the baseline decided alone.
    assert clean.n_steps == dirty.n_steps
    for name in ("tau", "q", "dq", "wrench_cmd", "ref_pose", "wrench_target", "active_bo", "tank"):
        assert np.array_equal(clean.fields[name], dirty.fields[name]), name
    assert [e for e in clean.events if e["kind"] in ("bo_end", "bo_start")] == [
        e for e in dirty.events if e["kind"] in ("bo_end", "bo_start")
    ]
    assert not np.array_equal(clean.fields["wrench_true"], dirty.fields["wrench_true"])  # garbage was in


def test_the_oracle_does_read_the_truth(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    clean, dirty = _runs("oracle", tmp_path, monkeypatch)
    n = min(clean.n_steps, dirty.n_steps)
    assert not np.array_equal(clean.fields["tau"][:n], dirty.fields["tau"][:n])


def test_the_reflex_trips_on_the_sensed_f_ext_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The collision reflex is handed the robot's estimate, never the truth: with the truth garbage
    (its wrench +-50 N, so a reflex on it would trip at other times), the same push trips it at the
    same step and the robot commands bit-identical torques (touch at T1, baseline, recovery on)."""
    data = yaml.safe_load((recipes_dir() / "touch.yaml").read_text(encoding="utf-8"))
    data["simulation"] |= {
        "recovery": True,
        "reflex": {},
        "disturbances": [
            {"kind": "push", "during": "establish_contact", "after_s": [0.3, 0.3], "force_n": [50.0, 50.0],
             "duration_s": [0.2, 0.2], "direction_rad": [0.0, 0.0]}
        ],
    }  # fmt: skip
    data["bos"][1]["recover"] = {"back_to": "move_to_pose", "when": ["timeout"], "max_tries": 1}
    text = yaml.safe_dump(data, sort_keys=False)
    recipe = parse_recipe(text, "touch-reflex.yaml")
    clean = read_run(run_trial(recipe, text, "T1", "baseline", 1000, tmp_path / "clean.mcap").log)
    with monkeypatch.context() as m:
        _garbage_truth(m)
        dirty = read_run(run_trial(recipe, text, "T1", "baseline", 1000, tmp_path / "garbage.mcap").log)
    kinds = ("reflex", "recovery", "bo_start", "bo_end")
    reflexes = [e for e in clean.events if e["kind"] in kinds]
    assert any(e["kind"] == "reflex" for e in reflexes)  # it did trip
    assert reflexes == [e for e in dirty.events if e["kind"] in kinds]
    n = min(clean.n_steps, dirty.n_steps)
    assert np.array_equal(clean.fields["tau"][:n], dirty.fields["tau"][:n])
    assert not np.array_equal(clean.fields["wrench_true"][:n], dirty.fields["wrench_true"][:n])
