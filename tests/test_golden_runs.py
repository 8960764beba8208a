"""Runs stay bit-identical: a small set of real trials against their golden record.

``tests/golden/runs.json`` holds, for each trial below, the SHA-256 of every ``/step`` field's
float32 bytes, the events (without wall times) and the result's numbers. A refactoring must
leave all of it equal. The file was first written from logs of the code before the BO
sequencer was split out of the executor (issue 13), so it pins the behaviour across that change.

Bit-identity holds on one kind of CPU with one set of the libraries that do the arithmetic, not
across them: numpy's BLAS picks its kernels by CPU (with or without fused multiply-adds), and so
do numpy's SIMD loops and torch's CPU kernels (AVX2 or AVX-512). An AMD EPYC (Zen 3, AVX2) ran
the oracle and learned touch trials an ulp apart from the record of the machine before it:
``tau`` and the tank's energy in the last digit, the detector's output, and every event at the
same millisecond. On that same CPU, MuJoCo 4.2.0 ran the learned trial's contact phase an ulp
apart from MuJoCo 4.1.0 (``dq`` and the true contact wrench; 2026-12-22), a fresh install having
taken the new release. So the file keeps one record per platform (:func:`platform_key`: the CPU
and those libraries' versions), and

* on a platform that has a record, every bit must match it (the refactoring check);
* on every platform, the run must agree with every platform's record as far as round-off can
  move it (:func:`assert_agrees`): the same outcome and events, the times within a few detector
  periods.

After a change that is *meant* to change what a run computes, regenerate this platform's record
(the others are then stale: remove them, or the changed trials from them, or regenerate each on
its machine) and say why in the commit:

    BLENDCTL_REGEN_GOLDEN=1 python -m pytest tests/test_golden_runs.py
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path
from typing import Any

import pytest

from blendctl.executor import run_trial
from blendctl.provenance import versions
from blendctl.recipe import Recipe
from blendctl.runlog import read_run
from blendctl.vocabulary import Method

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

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

TIME_TOLERANCE_S = 0.06
"""How far round-off may move an event across platforms: three periods of the 50 Hz detector
(a detector output an ulp off may cross its threshold one call earlier or later)."""

ENERGY_TOLERANCE_J = 0.01
"""How far the tank's energies may move across platforms (1 % of its 1 J start: the power of a
few tens of milliseconds of a BO, at the time tolerance above)."""


def platform_key() -> str:
    """What decides round-off: the CPU (vendor, family, model, AVX-512 or not), the C library,
    and the versions of Python and of the libraries that compute a run (MuJoCo, pinocchio,
    torch, numpy, numba: :func:`blendctl.provenance.versions`)."""
    info: dict[str, str] = {}
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text(encoding="utf-8", errors="replace").splitlines():
            name, sep, value = line.partition(":")
            if not sep:
                break  # the end of the first processor's block
            info.setdefault(name.strip(), value.strip())
    flags = set(info.get("flags", "").split())
    cpu = " ".join(
        (
            info.get("vendor_id", platform.processor() or "unknown"),
            f"family {info.get('cpu family', '?')} model {info.get('model', '?')}",
            "avx512f" if "avx512f" in flags else ("avx2" if "avx2" in flags else "no-avx2"),
        )
    )
    libc = " ".join(platform.libc_ver())
    libraries = ", ".join(f"{name} {version}" for name, version in versions().items())
    return f"{platform.system()} {platform.machine()}, {cpu} | {libc}, {libraries}"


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


def _close(got: Any, want: Any, key: str) -> bool:
    """Whether a result or event entry agrees: times and energies within their tolerance."""
    if isinstance(want, list) and isinstance(got, list):
        return len(got) == len(want) and all(_close(g, w, key) for g, w in zip(got, want, strict=True))
    if isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        tolerance = ENERGY_TOLERANCE_J if key.endswith("_j") else TIME_TOLERANCE_S
        return abs(got - want) <= tolerance
    return bool(got == want)


def assert_agrees(got: dict[str, Any], want: dict[str, Any], platform_name: str) -> None:
    """``got`` is ``want`` up to round-off: the outcome, the events in order, times and energies close."""
    where = f"(against the record of {platform_name})"
    for key, value in want["result"].items():
        have = got["result"][key]
        assert _close(have, value, key), f"result {key}: {have!r} != {value!r} {where}"
    assert len(got["events"]) == len(want["events"]), f"the events differ {where}"
    for ev, ev_want in zip(got["events"], want["events"], strict=True):
        assert set(ev) == set(ev_want), f"event {ev} != {ev_want} {where}"
        assert all(_close(ev[k], ev_want[k], k) for k in ev_want), f"event {ev} != {ev_want} {where}"
    max_steps = round(TIME_TOLERANCE_S * 1000)  # the touch recipe's 1 kHz loop
    assert abs(got["n_steps"] - want["n_steps"]) <= max_steps, f"the run's length {where}"


def trial_id(position: str, method: str, seed: int) -> str:
    return f"touch/{position}-{method}-s{seed}"


@pytest.fixture(scope="module")
def golden() -> dict[str, dict[str, Any]]:
    """Platform key -> trial id -> fingerprint."""
    return dict(json.loads(GOLDEN.read_text(encoding="utf-8"))["platforms"])


@pytest.fixture(scope="module")
def runs(touch_recipe: Recipe, touch_text: str, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Trial id -> fingerprint of each pinned trial, run here once."""
    out = tmp_path_factory.mktemp("golden")
    prints = {}
    for position, method, seed in TRIALS:
        log = out / f"{position}-{method}-{seed}.mcap"
        result = run_trial(touch_recipe, touch_text, position, method, seed, log).to_json()
        prints[trial_id(position, method, seed)] = fingerprint(log, result)
    return prints


def test_regenerate(runs: dict[str, Any]) -> None:
    """With ``BLENDCTL_REGEN_GOLDEN=1``: write this platform's record (the others are kept)."""
    if not REGEN:
        pytest.skip("BLENDCTL_REGEN_GOLDEN is not set")
    data = json.loads(GOLDEN.read_text(encoding="utf-8")) if GOLDEN.exists() else {"platforms": {}}
    data["platforms"][platform_key()] = runs
    GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")


@pytest.mark.parametrize(("position", "method", "seed"), TRIALS, ids=[trial_id(*t) for t in TRIALS])
def test_run_matches_this_platforms_record(
    position: str, method: Method, seed: int, runs: dict[str, Any], golden: dict[str, dict[str, Any]]
) -> None:
    key = platform_key()
    trial = trial_id(position, method, seed)
    if REGEN or trial not in golden.get(key, {}):
        pytest.skip(f"no golden record of {trial} for {key!r}: BLENDCTL_REGEN_GOLDEN=1 writes one")
    got, want = runs[trial], golden[key][trial]
    assert got["n_steps"] == want["n_steps"]
    assert got["steps_sha256"] == want["steps_sha256"], "a /step field changed"
    assert got["events"] == want["events"]
    assert got["result"] == want["result"]


@pytest.mark.parametrize(("position", "method", "seed"), TRIALS, ids=[trial_id(*t) for t in TRIALS])
def test_run_agrees_with_every_platforms_record(
    position: str, method: Method, seed: int, runs: dict[str, Any], golden: dict[str, dict[str, Any]]
) -> None:
    trial = trial_id(position, method, seed)
    got = runs[trial]
    held = {name: record[trial] for name, record in golden.items() if trial in record}
    assert held, f"no platform's record holds {trial}"
    for name, record in held.items():  # a platform's record made before a trial changed lacks it
        assert_agrees(got, record, name)


def test_a_moved_event_or_another_outcome_disagrees(runs: dict[str, Any]) -> None:
    """The agreement check can fail: a BO end 0.1 s later, or a failure, is not round-off."""
    got = runs[trial_id("A", Method.ORACLE, 1)]
    assert_agrees(got, got, "itself")
    late = json.loads(json.dumps(got))
    late["events"][1]["t_s"] += 0.1
    with pytest.raises(AssertionError, match="event"):
        assert_agrees(got, late, "a moved record")
    failed = json.loads(json.dumps(got))
    failed["result"]["success"] = False
    with pytest.raises(AssertionError, match="success"):
        assert_agrees(got, failed, "a failed record")
