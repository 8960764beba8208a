"""The one reader of a log's BO timeline (blendctl.timeline): spans, recipe, dt and finding logs.

Hand-made event sequences go through a real MCAP file written with :class:`RunLogWriter` (a
blend, a hard switch, a missing true end, a run ending inside a blend), and one real touch run
checks the spans against the blend weights the loop logged.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blendctl.errors import LogError
from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.runlog import RunLog, RunLogWriter, read_run
from blendctl.timeline import (
    BOSpan,
    DisturbanceSpan,
    bo_timeline,
    disturbance_spans,
    event_rows,
    find_logs,
    process_end_s,
    run_dt_s,
    run_recipe,
)
from blendctl.vocabulary import EndCause, EventKind, Method

USB_TEXT = (recipes_dir() / "usb.yaml").read_text(encoding="utf-8")
USB_LABELS = "move_to_pose,establish_contact,find_socket,plug,unplug"
"""The usb recipe's five BOs, as the loop writes them into ``bo_labels``."""

Event = tuple[float, EventKind | str, dict[str, Any]]


def _log(path: Path, events: list[Event], **meta: str) -> RunLog:
    """A closed run log of 0.1 s steps up to 10 s with ``events``, in order, read back."""
    metadata = {"process": "usb", "recipe_yaml": USB_TEXT, "bo_labels": USB_LABELS, **meta}
    with RunLogWriter(path, metadata, {"q": 1}) as log:
        for t_s, kind, data in events:
            log.event(t_s, kind, **data)
        for k in range(101):
            log.step(0.1 * k, np.zeros(1, np.float32))
        log.close("success", "hand-made")
    return read_run(path)


def test_blended_bos_start_at_their_blend_and_take_over_at_its_end(tmp_path: Path) -> None:
    events: list[Event] = [
        (0.0, EventKind.BO_START, {"index": 0, "bo": "move_to_pose"}),
        (2.0, EventKind.BO_END, {"index": 0}),
        (2.0, EventKind.BLEND_START, {"src": 0, "dst": 1}),
        (2.5, EventKind.BLEND_END, {"bo": "establish_contact"}),
        (3.1, EventKind.TRUE_END, {"index": 1}),
        (3.4, EventKind.BO_END, {"index": 1}),
        (3.4, EventKind.BLEND_START, {"src": 1, "dst": 2}),
        (3.4, EventKind.TRUE_END, {"index": 2}),  # the goal met on arrival: truth while blending in
        (3.9, EventKind.BLEND_END, {"bo": "find_socket"}),
        (4.2, EventKind.BO_END, {"index": 2}),
        (4.2, EventKind.BLEND_START, {"src": 2, "dst": 3}),  # the log ends inside this blend
    ]
    spans = bo_timeline(_log(tmp_path / "blend.mcap", events, dt_s="0.002"))
    assert spans == [
        BOSpan(0, "move_to_pose", "move_to_pose", 0.0, 0.0, 2.0, None),
        BOSpan(1, "establish_contact", "establish_contact", 2.0, 2.5, 3.4, 3.1),
        BOSpan(2, "find_socket", "find_socket", 3.4, 3.9, 4.2, 3.4),
        BOSpan(3, "plug", "plug", 4.2, None, None, None),
        BOSpan(4, "unplug", "unplug", None, None, None, None),
    ]
    assert [s.blended_in for s in spans] == [False, True, True, True, False]


def test_hard_switch_takes_over_at_once_and_a_missing_true_end_is_none(tmp_path: Path) -> None:
    events: list[Event] = [
        (0.0, EventKind.BO_START, {"index": 0}),
        (1.5, EventKind.BO_END, {"index": 0}),
        (1.5, EventKind.BO_START, {"index": 1}),  # the baseline: no blend
        (2.0, EventKind.TRUE_END, {"index": 1}),
        (2.7, EventKind.BO_END, {"index": 1}),  # ended by the switch before its truth: none follows
        (2.7, EventKind.BO_START, {"index": 2}),
        (3.3, EventKind.BO_END, {"index": 2}),
        (3.3, EventKind.BO_START, {"index": 3}),
        (4.0, EventKind.BO_END, {"index": 3}),
        (4.0, EventKind.BO_START, {"index": 4}),
        (5.0, EventKind.BO_END, {"index": 4}),
        (5.0, EventKind.PROCESS_END, {"post_roll_s": 0.5}),
        (5.1, EventKind.TRUE_END, {"index": 2}),  # pending: the truth after the switch
    ]
    run = _log(tmp_path / "hard.mcap", events)
    spans = bo_timeline(run)
    assert [(s.start_s, s.current_s, s.end_s, s.true_end_s) for s in spans] == [
        (0.0, 0.0, 1.5, None),
        (1.5, 1.5, 2.7, 2.0),
        (2.7, 2.7, 3.3, 5.1),
        (3.3, 3.3, 4.0, None),
        (4.0, 4.0, 5.0, None),
    ]
    assert not any(s.blended_in for s in spans)
    assert process_end_s(run) == 5.0


def test_first_event_counts_and_foreign_events_are_ignored(tmp_path: Path) -> None:
    events: list[Event] = [
        (0.0, EventKind.BO_START, {"index": 0}),
        (0.5, "contact", {"index": 1}),  # not a BO event
        (0.7, EventKind.TRUE_END, {"index": 9}),  # no BO 9 in the recipe
        (0.8, EventKind.TRUE_END, {"index": "1"}),  # not an integer index
        (0.9, EventKind.BLEND_END, {"bo": "x"}),  # no blend under way: nothing ends
        (1.0, EventKind.BO_END, {"index": 0}),
        (1.0, EventKind.BO_START, {"index": 1}),
        (1.2, EventKind.TRUE_END, {"index": 1}),
        (1.4, EventKind.TRUE_END, {"index": 1}),  # a later copy: the first one counts
        (2.0, EventKind.BO_END, {"index": 1}),
        (2.2, EventKind.BO_END, {"index": 1}),
    ]
    run = _log(tmp_path / "odd.mcap", events, bo_labels="only,two")  # not one label per BO
    spans = bo_timeline(run)
    assert [s.label for s in spans] == [bo.label for bo in run_recipe(run).bos]
    assert spans[0] == BOSpan(0, "move_to_pose", "move_to_pose", 0.0, 0.0, 1.0, None)
    assert spans[1] == BOSpan(1, "establish_contact", "establish_contact", 1.0, 1.0, 2.0, 1.2)
    assert process_end_s(run) is None
    bad = dataclasses.replace(run, events=[*run.events, {"t_s": math.inf, "kind": EventKind.BO_END}])
    with pytest.raises(LogError, match=r"event 12 \(bo_end\) has no finite t_s"):
        bo_timeline(bad)


def test_event_rows_name_each_events_bo_and_its_cause(tmp_path: Path) -> None:
    """What ``inspect`` shows: the BO each event is about, and why where the event says."""
    events: list[Event] = [
        (0.0, EventKind.BO_START, {"index": 0, "bo": "move_to_pose"}),
        (2.0, EventKind.BO_END, {"index": 0, "bo": "move_to_pose", "cause": EndCause.POSE_REACHED}),
        (2.0, EventKind.BLEND_START, {"src": 0, "dst": 1}),
        (2.5, EventKind.BLEND_END, {"bo": "establish_contact"}),
        (2.7, EventKind.DISTURBANCE, {"what": "push", "index": 0}),  # index: the disturbance's
        (3.4, EventKind.BO_END, {"index": 1, "cause": EndCause.DETECTOR}),  # no label: from the index
        (3.4, EventKind.BLEND_START, {"src": 1, "dst": 2}),
        (3.9, EventKind.BLEND_END, {"bo": "find_socket"}),
        (5.0, EventKind.RECOVERY, {"reason": "no_progress", "src": 2, "from_bo": "find_socket", "dst": 0}),
        (5.0, EventKind.BLEND_START, {"src": 2, "dst": 0}),
    ]
    run = _log(tmp_path / "rows.mcap", events)
    rows = [(r["kind"], r["bo"], r["cause"]) for r in event_rows(run)]
    assert rows == [
        ("bo_start", "move_to_pose", None),
        ("bo_end", "move_to_pose", "pose_reached"),
        ("blend_start", "establish_contact", None),
        ("blend_end", "establish_contact", None),
        ("disturbance", "establish_contact", "push"),  # the BO current when it came
        ("bo_end", "establish_contact", "detector"),
        ("blend_start", "find_socket", None),
        ("blend_end", "find_socket", None),
        ("recovery", "find_socket", "no_progress"),
        ("blend_start", "move_to_pose", None),
        ("success", "find_socket", "hand-made"),  # the outcome's reason
    ]
    assert [r["t_s"] for r in event_rows(run)][:2] == [0.0, 2.0]
    spans = bo_timeline(run)
    assert [s.end_cause for s in spans] == ["pose_reached", "detector", None, None, None]


def test_dt_and_recipe_come_from_the_log(tmp_path: Path) -> None:
    events: list[Event] = [(0.0, EventKind.BO_START, {"index": 0})]
    assert run_dt_s(_log(tmp_path / "dt.mcap", events, dt_s="0.0005")) == 0.0005
    plain = _log(tmp_path / "plain.mcap", events)  # no dt_s: the recipe's step
    assert run_dt_s(plain) == run_recipe(plain).simulation.dt_s == 0.001
    assert run_recipe(plain).name == "usb"
    with pytest.raises(LogError, match="dt_s must be a positive number"):
        run_dt_s(_log(tmp_path / "baddt.mcap", events, dt_s="fast"))
    with pytest.raises(LogError, match="dt_s must be a positive number"):
        run_dt_s(_log(tmp_path / "zerodt.mcap", events, dt_s="0"))
    none = _log(tmp_path / "none.mcap", events, recipe_yaml="")
    for read in (run_recipe, bo_timeline, run_dt_s):
        with pytest.raises(LogError, match=r"none\.mcap: no recipe_yaml in the metadata"):
            read(none)
    old = _log(tmp_path / "old.mcap", events, recipe_yaml=USB_TEXT.replace("kind: plug", "kind: plug_in"))
    with pytest.raises(LogError, match=r"old\.mcap: the log's recipe_yaml does not validate") as exc:
        bo_timeline(old)
    assert "bos.3" in str(exc.value).splitlines()[0]  # the first line names the problem


def test_find_logs_skips_hidden_entries_and_keeps_failed_runs(tmp_path: Path) -> None:
    root = tmp_path / ".cache" / "record"  # a folder below a hidden one is searched all the same
    for rel in (
        "usb/T1-s1000.mcap",
        "usb/failed/T2-s1001.mcap",
        "runs/usb/A/learned-s1.mcap",
        "b.mcap",
        "usb/.partial/T3-s1002.mcap",
        ".partial/x.mcap",
        "usb/.hidden.mcap",
        "usb/T1-s1000.mcap.labels.json",
        "usb/notes.txt",
    ):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(b"")
    (root / "folder.mcap").mkdir()  # a folder is not a log
    assert find_logs(root) == [
        root / "b.mcap",
        root / "runs/usb/A/learned-s1.mcap",
        root / "usb/T1-s1000.mcap",
        root / "usb/failed/T2-s1001.mcap",
    ]
    assert find_logs(tmp_path / "missing") == []


@pytest.fixture(scope="module")
def touch_run(tmp_path_factory: pytest.TempPathFactory) -> RunLog:
    """A real delayed-oracle touch run at a training position (a blend into establish contact)."""
    path = recipes_dir() / "touch.yaml"
    log = tmp_path_factory.mktemp("timeline") / "touch.mcap"
    result = run_trial(
        load_recipe(path), path.read_text(encoding="utf-8"), "T1", Method.DELAYED_ORACLE, 6000, log
    )
    assert result.success, result.reason
    return read_run(log)


def test_spans_of_a_real_run_agree_with_the_logged_weights(touch_run: RunLog) -> None:
    spans = bo_timeline(touch_run)
    dt_s = run_dt_s(touch_run)
    assert dt_s == float(touch_run.metadata["dt_s"])
    np.testing.assert_allclose(np.diff(touch_run.t_s), dt_s, atol=1e-9)
    t, weights = touch_run.t_s, touch_run.fields["weights"]

    def step(t_s: float | None) -> int:
        assert t_s is not None
        return int(np.searchsorted(t, t_s - 0.5 * dt_s))

    first, contact = spans
    assert (first.start_s, first.current_s) == (0.0, 0.0) and not first.blended_in
    assert contact.blended_in and contact.start_s == first.end_s
    assert contact.start_s is not None and contact.current_s is not None and contact.true_end_s is not None
    assert contact.start_s < contact.current_s < contact.true_end_s
    i_start, i_current, i_end = step(contact.start_s), step(contact.current_s), step(contact.end_s)
    assert weights[i_start - 1, 0] == 1.0  # the first BO alone until the blend
    assert np.all(weights[i_start:i_current, 1] < 1.0)  # sharing the weight while it blends in
    assert np.all(weights[i_current:i_end, 1] == 1.0)  # alone from its blend end on
    assert np.all(weights[i_end:] == 0.0)  # the last BO's end: the post-roll hold alone
    assert process_end_s(touch_run) == contact.end_s


def test_disturbance_spans_pair_each_start_with_its_end(tmp_path: Path) -> None:
    """In start order, each start with its own end (by index); one the run ended inside lasts to
    the last step; a foreign event is ignored."""
    events: list[Event] = [
        (1.0, EventKind.DISTURBANCE, {"what": "push", "index": 1, "during": "find_socket"}),
        (1.2, EventKind.DISTURBANCE_END, {"what": "push", "index": 1}),
        (0.5, EventKind.DISTURBANCE, {"what": "fixture_shift", "index": 0, "during": "establish_contact"}),
        (0.55, EventKind.DISTURBANCE_END, {"what": "fixture_shift", "index": 0}),
        (9.0, EventKind.DISTURBANCE, {"what": "push", "index": 2, "during": "plug"}),
        (3.0, EventKind.DISTURBANCE, {"what": "push", "index": "x"}),  # not an index
    ]
    run = _log(tmp_path / "disturbed.mcap", events)
    assert disturbance_spans(run) == [
        DisturbanceSpan("fixture_shift", "establish_contact", 0.5, 0.55),
        DisturbanceSpan("push", "find_socket", 1.0, 1.2),
        DisturbanceSpan("push", "plug", 9.0, 10.0),
    ]
    assert disturbance_spans(_log(tmp_path / "calm.mcap", [])) == []
