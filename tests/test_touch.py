"""End-to-end: the ``touch`` process on the simulated Panda, logs, determinism, interruption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from blendctl.executor import run_trial
from blendctl.recipe import Recipe, parse_recipe
from blendctl.runlog import read_run
from blendctl.switching.oracle import OraclePolicy

CLI = [sys.executable, "-m", "blendctl.cli"]


@pytest.mark.slow
@pytest.mark.parametrize("position", ["A", "B"])
def test_touch_succeeds_reaches_the_approach_pose_and_makes_contact(
    position: str, touch_recipe: Recipe, touch_text: str, tmp_path: Path
) -> None:
    result = run_trial(touch_recipe, touch_text, position, "oracle", 1, tmp_path / "run.mcap")
    assert result.success, result.detail
    assert result.tank_min_j >= 0.0
    run = read_run(result.log)
    assert run.outcome is not None and run.outcome["kind"] == "success"
    for name, values in run.fields.items():
        if name != "detector":  # NaN by design: the oracle has no detector
            assert np.all(np.isfinite(values)), f"non-finite values in {name}"
    assert np.all(run.fields["tank"][:, 0] >= 0.0)
    # At the end of move-to-pose the tool tip is at the approach pose (position + offset).
    goal = np.asarray(touch_recipe.positions.get(position).xyz_m)
    target = goal + np.asarray(touch_recipe.bos[0].offset_m)  # type: ignore[union-attr]
    t_end_move = next(e["t_s"] for e in run.events if e["kind"] == "bo_end" and e["index"] == 0)
    i = int(np.searchsorted(run.t_s, t_end_move))
    assert np.linalg.norm(run.fields["pqm"][i, :3] - target) < 0.002
    # The oracle ended establish-contact when the true contact force passed 1 N: the tip is on the surface.
    kinds = [e["kind"] for e in run.events]
    assert kinds[-3:] == ["bo_end", "process_end", "success"] and run.events[-3]["index"] == 1
    # The post-roll holds the pose contact was made at: fixed reference, no force target, and
    # the tool stays on the surface (within the fixture's height uncertainty).
    hold = run.fields["active_bo"][:, 0] == len(touch_recipe.bos)
    assert hold.sum() >= 0.99 * touch_recipe.simulation.post_roll_s / touch_recipe.simulation.dt_s
    assert np.ptp(run.fields["ref_pose"][hold], axis=0).max() == 0.0
    assert not run.fields["wrench_target"][hold].any()
    rnd = touch_recipe.simulation.randomisation  # the surface's height and the TCP length are uncertain
    assert abs(run.fields["pqm"][-1, 2] - goal[2]) < rnd.fixture_height_m + rnd.tool_length_m + 0.0005


@pytest.mark.slow
def test_same_seed_gives_identical_log_data(touch_recipe: Recipe, touch_text: str, tmp_path: Path) -> None:
    a = read_run(run_trial(touch_recipe, touch_text, "A", "oracle", 5, tmp_path / "a.mcap").log)
    b = read_run(run_trial(touch_recipe, touch_text, "A", "oracle", 5, tmp_path / "b.mcap").log)
    assert a.field_names == b.field_names
    assert np.array_equal(a.t_s, b.t_s)
    for name in a.field_names:
        assert np.array_equal(a.fields[name], b.fields[name], equal_nan=True), name
    # everything but the wall-clock time the loop took (the outcome's loop_wall_s)
    simulated = [[{k: v for k, v in e.items() if k != "loop_wall_s"} for e in r.events] for r in (a, b)]
    assert simulated[0] == simulated[1]
    assert a.outcome is not None and a.outcome["loop_wall_s"] > 0
    c = read_run(run_trial(touch_recipe, touch_text, "A", "oracle", 6, tmp_path / "c.mcap").log)
    assert not np.array_equal(a.fields["q"][:100], c.fields["q"][:100])  # another seed, another run


@pytest.mark.slow
def test_cli_run_json_and_exit_code(tmp_path: Path) -> None:
    proc = subprocess.run(
        [*CLI, "run", "touch", "--pos", "B", "--seed", "2", "--log-dir", str(tmp_path), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("success", "reason", "duration_s", "completion_time_s", "tank_min_j", "log"):
        assert key in line
    assert line["success"] is True and Path(line["log"]).exists()
    inspect = subprocess.run([*CLI, "inspect", line["log"]], capture_output=True, text=True, timeout=120)
    assert inspect.returncode == 0 and "success" in inspect.stdout


def _slow_touch(tmp_path: Path, touch_text: str) -> Path:
    """touch, but establish contact never reaches the plate and waits the longest timeout a recipe
    may have (MAX_BO_TIMEOUT_S, 120 s) for it."""
    from blendctl.recipe.schema import MAX_BO_TIMEOUT_S

    data = yaml.safe_load(touch_text)
    data["bos"][1]["max_travel_m"] = 0.005
    data["bos"][1]["timeout_s"] = MAX_BO_TIMEOUT_S
    path = tmp_path / "slow.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.mark.slow
def test_sigint_leaves_a_readable_log_ending_interrupted(tmp_path: Path, touch_text: str) -> None:
    recipe = _slow_touch(tmp_path, touch_text)
    logs = tmp_path / "logs"
    proc = subprocess.Popen(
        [*CLI, "run", str(recipe), "--pos", "A", "--log-dir", str(logs), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not list(logs.rglob("*.mcap")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # let it run for a while
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    (log,) = list(logs.rglob("*.mcap"))
    run = read_run(log)
    assert run.n_steps > 100
    assert run.events[-1]["kind"] == "interrupted"


class _Exploding(OraclePolicy):
    def done(self, inp, start_position):  # type: ignore[no-untyped-def]
        if inp.state.t_s > 0.3:
            raise RuntimeError("detector crashed")
        return super().done(inp, start_position)


@pytest.mark.slow
def test_exception_mid_run_closes_the_log_with_an_error_event(
    touch_recipe: Recipe, touch_text: str, tmp_path: Path
) -> None:
    with pytest.raises(RuntimeError, match="detector crashed"):
        run_trial(touch_recipe, touch_text, "A", "oracle", 1, tmp_path / "x.mcap", policy_factory=_Exploding)
    run = read_run(tmp_path / "x.mcap")
    assert run.events[-1]["kind"] == "error" and "detector crashed" in run.events[-1]["reason"]
    assert run.n_steps >= 300


@pytest.mark.slow
def test_timeout_is_reported_with_its_reason(touch_text: str, tmp_path: Path) -> None:
    data = yaml.safe_load(touch_text)
    data["bos"][1]["max_travel_m"] = 0.005  # never reaches the plate
    data["bos"][1]["timeout_s"] = 0.5
    recipe = parse_recipe(yaml.safe_dump(data), "short-timeout.yaml")
    result = run_trial(recipe, yaml.safe_dump(data), "A", "oracle", 1, tmp_path / "t.mcap")
    assert not result.success and result.reason == "bo_timeout"
    assert read_run(result.log).events[-1]["reason"] == "bo_timeout"


@pytest.mark.slow
@pytest.mark.parametrize("content", [b"", b"not an mcap file at all\n" * 10, None])
def test_inspect_rejects_bad_logs_cleanly(
    content: bytes | None, tmp_path: Path, touch_recipe, touch_text
) -> None:
    path = tmp_path / "bad.mcap"
    if content is None:  # a truncated real log
        good = run_trial(touch_recipe, touch_text, "A", "oracle", 1, tmp_path / "good.mcap").log
        blob = Path(good).read_bytes()
        path.write_bytes(blob[: len(blob) // 2])
    else:
        path.write_bytes(content)
    proc = subprocess.run([*CLI, "inspect", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert str(path) in proc.stderr.replace("\n", "")


def test_unknown_position_is_bad_input(tmp_path: Path) -> None:
    proc = subprocess.run(
        [*CLI, "run", "touch", "--pos", "Z", "--log-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "Z" in proc.stderr
    env_free = {k: v for k, v in os.environ.items()}
    proc = subprocess.run(
        [*CLI, "run", "no-such-process"], capture_output=True, text=True, timeout=60, env=env_free
    )
    assert proc.returncode == 2 and "touch" in proc.stderr


@pytest.mark.slow
def test_unusable_log_dir_is_bad_input(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder", encoding="utf-8")
    proc = subprocess.run(
        [*CLI, "run", "touch", "--log-dir", str(blocker)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--log-dir" in proc.stderr and str(blocker) in proc.stderr.replace("\n", "")
