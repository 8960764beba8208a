"""BO ends labelled from the signals (blendctl.memory.label, ``blendctl label``).

Three delayed-oracle runs at training positions (seeds >= 1000, never an evaluation seed) are
recorded once for the module: usb at T1 (contact, socket search, plug), peg-ht at T2 with a
seed whose peg lands on the chamfer and slides into the mouth while contact is held (the search
finds its goal met on arrival; a run of the training set, ``blendctl record peg-ht``), and
screw-small at T1 (the clutch torque at the seat); each with a seed of its variant's block. Every
label must lie within 50 ms of the simulator's true end, which the labeller never sees.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import ruptures as rpt
from typer.testing import CliRunner

from blendctl.cli import app
from blendctl.errors import LogError
from blendctl.executor import run_trial
from blendctl.memory.label import (
    CHANNELS,
    DECIMATE_ABOVE,
    RunLabels,
    change_point,
    error_stats,
    label_run,
    labels_path,
    read_labels,
    write_labels,
)
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.runlog import RunLog, RunLogWriter, read_run

RUNS = (("usb", "T1", 1000), ("peg-ht", "T2", 3006), ("screw-small", "T1", 4000))
"""(process, training position, seed) of the recorded runs."""

TOLERANCE_S = 0.05
"""Acceptance: a label within 50 ms of the true end."""


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One delayed-oracle log per run of :data:`RUNS`, by process name."""
    folder = tmp_path_factory.mktemp("label_runs")
    out = {}
    for process, pos, seed in RUNS:
        path = recipes_dir() / f"{process}.yaml"
        result = run_trial(
            load_recipe(path),
            path.read_text(encoding="utf-8"),
            pos,
            "delayed_oracle",
            seed,
            folder / f"{process}-{pos}-{seed}.mcap",
        )
        assert result.success, result.reason
        out[process] = Path(result.log)
    return out


@pytest.fixture(scope="module")
def labelled(logs: dict[str, Path]) -> dict[str, RunLabels]:
    return {name: label_run(read_run(path)) for name, path in logs.items()}


@pytest.mark.slow
def test_every_label_within_50_ms_of_the_true_end(labelled: dict[str, RunLabels]) -> None:
    kinds = {b.kind for lab in labelled.values() for b in lab.bos}
    assert kinds == {"establish_contact", "find_socket", "plug", "find_hole", "insert", "screw"}
    for name, lab in labelled.items():
        for b in lab.bos:
            assert b.true_end_s is not None, (name, b)
            assert b.segment_start_s <= b.label_s <= b.segment_end_s, (name, b)
            assert abs(b.label_s - b.true_end_s) <= TOLERANCE_S, (name, b.kind, b.error_s)
            assert b.channels == CHANNELS[b.kind]
    # the peg landed in the chamfer: its search found the goal met when it became active
    find_hole = next(b for b in labelled["peg-ht"].bos if b.kind == "find_hole")
    assert find_hole.method == "on_arrival" and find_hole.label_s == find_hole.segment_start_s
    assert all(b.method == "change_point" for b in labelled["usb"].bos)


@pytest.mark.slow
def test_labels_do_not_depend_on_the_truth(logs: dict[str, Path], labelled: dict[str, RunLabels]) -> None:
    """Garbage in the true ends and the simulator's contact wrench leaves every label as it was."""
    run = read_run(logs["usb"])
    rng = np.random.default_rng(0)
    events = [{**ev, "t_s": ev["t_s"] + 1.234} if ev["kind"] == "true_end" else ev for ev in run.events]
    fields = {
        **run.fields,
        "wrench_true": rng.normal(0, 100, run.fields["wrench_true"].shape).astype(np.float32),
    }
    garbled = dataclasses.replace(run, events=events, fields=fields)
    again = label_run(garbled)
    assert [b.label_s for b in again.bos] == [b.label_s for b in labelled["usb"].bos]
    shifted = [b.error_s for b in again.bos]
    assert all(e is not None and abs(e + 1.234) < 0.06 for e in shifted)
    no_truth = dataclasses.replace(run, events=[ev for ev in run.events if ev["kind"] != "true_end"])
    blind = label_run(no_truth)
    assert [b.label_s for b in blind.bos] == [b.label_s for b in labelled["usb"].bos]
    assert all(b.true_end_s is None and b.error_s is None for b in blind.bos)


@pytest.mark.slow
def test_labels_file_round_trip_beside_an_untouched_log(logs: dict[str, Path], tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    log.write_bytes(logs["screw-small"].read_bytes())
    before = log.read_bytes()
    labels = label_run(read_run(log))
    written = write_labels(log, labels)
    assert written == labels_path(log) == tmp_path / "run.mcap.labels.json"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap", "run.mcap.labels.json"]  # no temp file
    assert log.read_bytes() == before
    assert read_labels(log) == labels
    data = json.loads(written.read_text(encoding="utf-8"))
    assert data["log"] == "run.mcap" and [e["label_s"] for e in data["bos"]] == [
        b.label_s for b in labels.bos
    ]
    write_labels(log, labels)  # replacing works too
    assert read_labels(log) == labels
    log.write_bytes(before + b"\0")  # the log changed: its labels are stale
    with pytest.raises(LogError, match="stale"):
        read_labels(log)
    with pytest.raises(LogError, match="no labels file"):
        read_labels(tmp_path / "other.mcap")
    written.write_text("{not json", encoding="utf-8")
    with pytest.raises(LogError, match="not JSON"):
        read_labels(log)


def _no_events_log(path: Path) -> Path:
    with RunLogWriter(path, {"process": "usb"}, {"pqm": 32}) as log:
        for k in range(200):
            log.step(k * 1e-3, np.zeros(32, dtype=np.float32))
        log.close("success", "no BO ran")
    return path


def _truncated_log(src: Path, path: Path) -> Path:
    data = src.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.6)])
    return path


@pytest.mark.slow
def test_label_run_refuses_unlabellable_logs(logs: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no BO events"):
        label_run(read_run(_no_events_log(tmp_path / "none.mcap")))
    partial = read_run(_truncated_log(logs["usb"], tmp_path / "cut.mcap"), allow_truncated=True)
    assert partial.truncated
    with pytest.raises(LogError, match="truncated"):
        label_run(partial)
    run = read_run(logs["usb"])
    only_move: RunLog = dataclasses.replace(
        run,
        events=[ev for ev in run.events if ev.get("index", ev.get("dst")) == 0 or ev["kind"] == "success"],
    )
    with pytest.raises(LogError, match="no BO with a Table II model"):
        label_run(only_move)


@pytest.mark.slow
def test_cli_labels_a_folder_and_summarises(logs: dict[str, Path]) -> None:
    folder = next(iter(logs.values())).parent
    result = CliRunner().invoke(app, ["label", str(folder)], env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    for path in logs.values():
        assert labels_path(path).is_file()
        assert path.name in result.output
    assert "labels against the true ends, 3 logs" in result.output


@pytest.mark.slow
def test_cli_bad_logs_exit_2_without_traceback(logs: dict[str, Path], tmp_path: Path) -> None:
    bad = {
        "truncated": _truncated_log(logs["usb"], tmp_path / "cut.mcap"),
        "garbage": tmp_path / "garbage.mcap",
        "no events": _no_events_log(tmp_path / "none.mcap"),
    }
    bad["garbage"].write_bytes(b"this is not an MCAP file\n" * 10)
    good = tmp_path / "good.mcap"
    good.write_bytes(logs["screw-small"].read_bytes())
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "blendctl.cli", "label", *map(str, [*bad.values(), good])],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    for path in bad.values():
        assert f"error: {path}" in proc.stderr
    assert "3 of 4 logs could not be labelled" in proc.stderr
    assert labels_path(good).is_file()  # the good log was labelled all the same
    assert not any(labels_path(p).exists() for p in bad.values())
    for path in bad.values():  # each alone, in-process
        result = CliRunner().invoke(app, ["label", str(path)])
        assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output


def test_change_point_coarse_then_refined_equals_full_rate() -> None:
    """On a long window the block-mean search refined at full rate finds KernelCPD's exact break."""
    rng = np.random.default_rng(3)
    n = 3 * DECIMATE_ABOVE
    t = np.arange(n)
    ramp = np.clip((t - 3711) / 80.0, 0.0, 1.0)  # a change spread over 80 samples, off the block grid
    x = np.column_stack([ramp + rng.normal(0, 0.3, n), 2.0 * ramp + rng.normal(0, 1.0, n)])
    z = (x - x.mean(0)) / x.std(0)
    exact = rpt.KernelCPD(kernel="linear", min_size=50).fit(z).predict(n_bkps=1)[0]
    assert change_point(x, 50) == exact
    assert abs(exact - 3751) < 15
    short = x[2000:5000:2][: DECIMATE_ABOVE - 1]  # short windows are searched at full rate
    zs = (short - short.mean(0)) / short.std(0)
    assert change_point(short, 25) == rpt.KernelCPD(kernel="linear", min_size=25).fit(zs).predict(n_bkps=1)[0]


def test_error_stats_by_hand() -> None:
    def lab(kind: str, errors_ms: list[float]) -> RunLabels:
        from blendctl.memory.label import BOLabel

        bos = tuple(
            BOLabel(i, kind, kind, 0.0, 9.0, 0.5, 5.0 + e / 1e3, "change_point", CHANNELS[kind], 5.0)
            for i, e in enumerate(errors_ms)
        )
        return RunLabels("x.mcap", "p", "T1", "1000", bos)

    stats = error_stats([lab("plug", [10.0, -30.0, 60.0]), lab("insert", [5.0])])
    by = {s.kind: s for s in stats}
    assert [s.kind for s in stats] == ["insert", "plug", "all"]
    assert by["plug"].n == 3 and by["plug"].median_ms == pytest.approx(30.0)
    assert by["plug"].within_20ms == pytest.approx(1 / 3) and by["plug"].within_50ms == pytest.approx(2 / 3)
    assert by["all"].n == 4 and by["all"].median_ms == pytest.approx(20.0)
    assert error_stats([]) == []


def test_a_disturbance_is_left_out_of_the_change_point_search() -> None:
    """``undisturbed`` drops each disturbance's samples until DISTURBANCE_SETTLE_S after its end;
    a step in the mean inside a left-out stretch puts the break at its end, where the search
    takes up the signal again."""
    from blendctl.memory.label import DISTURBANCE_SETTLE_S, change_point, undisturbed

    t = np.arange(1000) * 1e-3
    kept = undisturbed(t, 100, 900, [(0.3, 0.4)])
    end = 0.4 + DISTURBANCE_SETTLE_S
    assert kept[0] == 100 and kept[-1] == 899 and 299 in kept and 300 not in kept
    assert set(range(100, 900)) - set(kept) == {k for k in range(300, 900) if t[k] < end}
    signal = np.where(t >= 0.35, 1.0, 0.0)[:, None] + np.random.default_rng(0).normal(0, 0.05, (1000, 1))
    b = change_point(signal[kept], 50)
    assert t[kept[b]] == pytest.approx(end, abs=1.5e-3)
    np.testing.assert_array_equal(undisturbed(t, 100, 900, []), np.arange(100, 900))


def test_a_search_is_labelled_only_within_its_reach_of_the_believed_goal() -> None:
    """The reach is the spiral's radius plus the fixture's offset tolerance; no other BO has one."""
    from blendctl.memory.label import search_reach_m

    for name in ("usb", "peg-lt", "screw-small"):
        recipe = load_recipe(recipes_dir() / f"{name}.yaml")
        offset = recipe.simulation.randomisation.fixture_offset_m
        for i, bo in enumerate(recipe.bos):
            reach = search_reach_m(recipe, i)
            if bo.kind in ("find_socket", "find_hole"):
                assert reach == bo.max_radius_m + offset
            else:
                assert reach is None


def test_a_failed_search_is_labelled_no_event_up_to_where_it_left_the_reach(tmp_path: Path) -> None:
    """usb: find_socket never ends and the run fails by its timeout; the tip leaves the search's
    reach (9.5 mm) at 3.0 s, so the no-event segment ends there. The insertion after no search of
    its own takes the process's reach (the last search's)."""
    from blendctl.memory.label import NO_EVENT, process_reach_m
    from blendctl.vocabulary import PQM_NAMES

    text = (recipes_dir() / "usb.yaml").read_text(encoding="utf-8")
    recipe = load_recipe(recipes_dir() / "usb.yaml")
    search = [bo.kind for bo in recipe.bos].index("find_socket")
    assert process_reach_m(recipe, search + 1) == process_reach_m(recipe, search) == pytest.approx(0.0095)
    assert process_reach_m(recipe, 0) is None
    n, t = 4000, np.arange(4000) * 1e-3
    pqm = np.zeros((n, len(PQM_NAMES)), dtype=np.float32)
    pqm[:, PQM_NAMES.index("dist_x")] = np.where(t >= 3.0, 0.02, 0.001)  # thrown 20 mm off at 3.0 s
    meta = {
        "process": "usb",
        "position": "T1",
        "method": "delayed_oracle",
        "seed": "1500",
        "recipe_yaml": text,
    }
    log = tmp_path / "failed.mcap"
    with RunLogWriter(log, meta, {"pqm": len(PQM_NAMES)}) as w:
        w.event(0.0, "bo_start", index=0, bo="move_to_pose")
        w.event(0.5, "bo_end", index=0, bo="move_to_pose")
        w.event(0.5, "blend_start", src=0, dst=1)
        w.event(1.0, "blend_end", bo="establish_contact")
        w.event(1.5, "bo_end", index=1, bo="establish_contact")
        w.event(1.5, "blend_start", src=1, dst=search)
        w.event(2.0, "blend_end", bo="find_socket")
        for k in range(n):
            w.step(float(t[k]), pqm[k])
        w.close("failure", "bo_timeout", detail="BO 2 (find_socket) did not end")
    bo = next(b for b in label_run(read_run(log)).bos if b.kind == "find_socket")
    assert bo.method == NO_EVENT and bo.segment_end_s == bo.label_s == pytest.approx(2.999)
