"""The tactile-memory chain on a small scale: record -> label -> train -> learned switching.

Through the CLI, as a user runs it: a few delayed-oracle runs of ``touch`` at its training
positions, labelled from the signals (checked against the simulator's true ends), a briefly
trained establish-contact model, and a learned run that switches on it. Also: ``record``
resumes after an interruption without counting a half-written run.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from blendctl.memory.label import read_labels
from blendctl.runlog import read_run

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

CLI = [sys.executable, "-m", "blendctl.cli"]
SEED_START = 2000  # recording seeds: never evaluation (1-10) or tuning (101-105) seeds


def _cli(*args: str, ok: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=600)
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr[-3000:]
    if ok:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec")
    _cli("record", "touch", "--runs", "2", "--out", str(out), "--seed-start", str(SEED_START))
    # An interrupted record: a half-written run is left in .partial; the next call removes it,
    # keeps the finished runs, and records only what is missing.
    partial = out / "touch" / ".partial" / "T9-s9999.mcap"
    partial.write_bytes(b"half a file")
    before = sorted(p.name for p in (out / "touch").glob("*.mcap"))
    _cli("record", "touch", "--runs", "4", "--out", str(out), "--seed-start", str(SEED_START))
    after = sorted(p.name for p in (out / "touch").glob("*.mcap"))
    assert set(before) <= set(after) and len(after) == 4
    assert not partial.exists()
    _cli("label", *map(str, sorted((out / "touch").glob("*.mcap"))))
    return out


def test_recorded_runs_are_delayed_oracle_successes_at_training_positions(recorded: Path) -> None:
    for log in sorted((recorded / "touch").glob("*.mcap")):
        run = read_run(log)
        assert run.metadata["method"] == "delayed_oracle"
        assert run.metadata["position"] not in ("A", "B")
        assert int(run.metadata["seed"]) >= SEED_START
        assert run.outcome is not None and run.outcome["kind"] == "success"
        kinds = [e["kind"] for e in run.events]
        assert "true_end" in kinds  # the truth is in the log beside the switching events
        true_end = next(e["t_s"] for e in run.events if e["kind"] == "true_end")
        bo_end = next(e["t_s"] for e in run.events if e["kind"] == "bo_end" and e["index"] == 1)
        assert 0.1 - 1e-6 <= bo_end - true_end <= 0.6 + 1e-3  # the delayed oracle's hold


def test_label_train_and_switch_on_the_learned_model(recorded: Path, tmp_path: Path) -> None:
    for log in sorted((recorded / "touch").glob("*.mcap")):
        labels = read_labels(log)
        (bo,) = [b for b in labels.bos if b.kind == "establish_contact"]
        assert bo.true_end_s is not None and abs(bo.label_s - bo.true_end_s) < 0.05
    models = tmp_path / "models"
    _cli("train", "establish_contact", "--logs", str(recorded), "--out", str(models), "--budget-s", "15")
    sidecar = json.loads((models / "establish_contact.json").read_text(encoding="utf-8"))
    assert sidecar["model"] == "establish_contact" and sidecar["window"] == 500
    proc = _cli(
        "run", "touch", "--pos", "A", "--switch", "learned", "--models", str(models), "--seed", "7",
        "--log-dir", str(tmp_path / "runs"), "--json",
        ok=False,
    )  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    run = read_run(result["log"])
    assert run.metadata["method"] == "learned"
    detector = run.fields["detector"]
    in_contact_bo = run.fields["active_bo"][:, 0] == 1
    assert np.isfinite(detector[in_contact_bo, 0]).any()  # the model ran in establish contact
    y_hat = detector[np.isfinite(detector[:, 0]), 0]
    assert np.all((y_hat >= 0.0) & (y_hat <= 1.0))


def test_a_corrupt_or_mismatched_model_is_bad_input(recorded: Path, tmp_path: Path) -> None:
    models = tmp_path / "models"
    _cli("train", "establish_contact", "--logs", str(recorded), "--out", str(models), "--budget-s", "5")
    weights = models / "establish_contact.safetensors"
    cases = {
        "truncated": lambda: weights.write_bytes(weights.read_bytes()[:100]),
        "garbage": lambda: weights.write_bytes(b"not a model at all" * 10),
    }
    good = weights.read_bytes()
    for name, spoil in cases.items():
        weights.write_bytes(good)
        spoil()
        proc = _cli(
            "run", "touch", "--switch", "learned", "--models", str(models), "--log-dir", str(tmp_path / name),
            ok=False,
        )  # fmt: skip
        assert proc.returncode == 2, (name, proc.stderr[-2000:])
        assert "establish_contact" in proc.stderr
    # A sidecar for another window length: refused at load, naming the field.
    weights.write_bytes(good)
    sidecar = models / "establish_contact.json"
    data = json.loads(sidecar.read_text(encoding="utf-8"))
    data["window"] = 250
    sidecar.write_text(json.dumps(data), encoding="utf-8")
    proc = _cli(
        "run", "touch", "--switch", "learned", "--models", str(models), "--log-dir", str(tmp_path), ok=False
    )
    assert proc.returncode == 2 and "window" in proc.stderr, proc.stderr[-2000:]


def test_a_second_record_on_the_same_folder_is_refused(tmp_path: Path) -> None:
    import fcntl

    folder = tmp_path / "touch"
    folder.mkdir()
    with (folder / ".lock").open("w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running record holds it
        proc = _cli("record", "touch", "--runs", "1", "--out", str(tmp_path), ok=False)
    assert proc.returncode == 2 and "another `blendctl record`" in proc.stderr, proc.stderr[-2000:]
