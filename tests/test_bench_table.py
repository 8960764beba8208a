"""The before/after speed table is rendered from two bench_loop.py --json reports (scripts/bench_loop.py)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_loop.py"


def _bench_module() -> Any:
    spec = importlib.util.spec_from_file_location("bench_loop", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def _report(version: str, loop_us: float, latency: bool) -> dict[str, Any]:
    row: dict[str, Any] = {
        "process": "usb",
        "loop_us": loop_us,
        "physics_us": 70.0,
        "pinocchio_us": 30.0,
        "floor_us": 50.0,
        "rtf": 1000.0 / loop_us,
    }
    if latency:
        row["latency"] = {"controller_us": {"p50": 1.0, "p99": 2.0, "p99.9": 1234.4, "max": 5.0}}
    other = {**row, "process": "touch"}
    return {"method": "oracle", "code_version": version, "rows": [row, other]}


def test_the_table_has_both_floors_each_reports_ratio_and_the_tail() -> None:
    table = _bench_module().speed_table(_report("0.1.0+old", 400.0, True), _report("0.1.0+new", 200.0, False))
    lines = table.splitlines()
    assert "before (0.1.0+old)" in lines[0] and "after (0.1.0+new)" in lines[0]
    usb = next(line for line in lines if line.startswith("| usb |"))
    # in-trial floor 70 + 30 = 100 us: 400 us is 4.0x of it, 200 us 2.0x; p99.9 where measured only
    assert usb == "| usb | 50 / 100 | 400 (4.0x), 2.5x | 200 (2.0x), 5.0x | 1234 -> - |"
    assert len(lines) == 2 + 2


def test_the_script_prints_the_table_from_two_files(tmp_path: Path) -> None:
    before, after = tmp_path / "before.json", tmp_path / "after.json"
    before.write_text(json.dumps(_report("0.1.0+old", 400.0, True)))
    new = _report("0.1.0+new", 200.0, True)
    after.write_text(json.dumps({**new, "rows": new["rows"][:1]}))  # usb only
    command = [sys.executable, str(SCRIPT), "--table", str(before), str(after)]
    out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    assert out.count("| usb |") == 1 and "| touch |" not in out  # only the processes in both


def test_latency_splits_each_step_into_controller_simulation_and_logging(
    tmp_path: Path, touch_recipe: Any, touch_text: str
) -> None:
    """One real touch trial: the parts of every slow step add up to it, and nothing stays patched."""
    from blendctl.executor import run_trial
    from blendctl.referee import Referee
    from blendctl.runlog import RunLogWriter

    bench = _bench_module()
    originals = (Referee.check, RunLogWriter.step)
    lat = bench.latency(lambda: run_trial(touch_recipe, touch_text, "A", "oracle", 1, tmp_path / "t.mcap"))
    assert (Referee.check, RunLogWriter.step) == originals
    split = lat["split_us"]
    assert set(split) == {"controller", "simulation", "logging"}
    for part in split.values():
        assert 0.0 < part["p50"] <= part["p99"] <= part["p99.9"] <= part["max"]
    assert split["controller"]["p50"] <= lat["controller_us"]["p50"]
    totals = [o["total_us"] for o in lat["outliers"]]
    assert len(totals) == 10 and totals == sorted(totals, reverse=True)
    assert totals[0] == lat["controller_us"]["max"]
    for o in lat["outliers"]:
        parts = o["controller_us"] + o["simulation_us"] + o["logging_us"]
        assert abs(parts - o["total_us"]) < 1e-6 * o["total_us"]
        assert o["sense_us"] + o["sequencer_us"] <= o["controller_us"] + 1e-9
        assert 0.0 <= o["off_cpu_us"] <= o["total_us"]
    assert lat["on_cpu_us"]["p50"] <= lat["controller_us"]["p50"]


def test_latency_tells_a_step_that_was_off_the_cpu(
    tmp_path: Path, touch_recipe: Any, touch_text: str
) -> None:
    """A step whose thread sleeps 40 ms is among the slowest, and off the CPU for those 40 ms."""
    import time

    from blendctl.executor import run_trial
    from blendctl.referee import Referee

    bench = _bench_module()
    check, calls = Referee.check, [0]

    def sleepy_check(self: Referee, t_s: float) -> None:
        calls[0] += 1
        if calls[0] == 300:
            time.sleep(0.04)
        check(self, t_s)

    Referee.check = sleepy_check  # type: ignore[method-assign]
    try:
        log = tmp_path / "t.mcap"
        lat = bench.latency(lambda: run_trial(touch_recipe, touch_text, "A", "oracle", 1, log))
    finally:
        Referee.check = check  # type: ignore[method-assign]
    # The 300th check runs in the loop's 300th step, k = 299. On a loaded host another step may
    # be preempted for longer than 40 ms, so the slept one need only be among the slowest ten.
    [slept] = [o for o in lat["outliers"] if o["step"] == 299]
    assert slept["off_cpu_us"] >= 39_000 and lat["off_cpu_us"]["max"] >= 39_000
    assert "off the CPU" in bench._outlier(slept)
