"""The report's tables on hand-built run records (no simulation, no logs) against a golden file.

The records below cover what the tables must get right: every paper variant and one other, both
positions, every campaign method and one outside the campaign, successes and failures of several
reasons, missing numbers (no tank, no loop time), switches early, late, premature and without a
true end, an empty tank, a log outside the report's folder and skipped logs.

``tests/golden/report_tables.json`` holds every table's rows (floats to 12 significant digits) and
``tests/golden/report.md`` the Markdown they print. After a change that is meant to change the
report, regenerate both and review the diff before committing it::

    BLENDCTL_REGEN_GOLDEN=1 python -m pytest tests/test_report_golden.py

(the test then writes the files and skips).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import pytest

from blendctl.experiments import report_tables as rt
from blendctl.experiments.report import Collection, build_report, markdown
from blendctl.vocabulary import MODEL_FOR_KIND, TRUE_END_FLAG, Method, Outcome

GOLDEN = Path(__file__).parent / "golden"
REGEN = os.environ.get("BLENDCTL_REGEN_GOLDEN") == "1"
FOLDER = Path("/campaign")

ROW_TYPES = (
    rt.SuccessRow,
    rt.RecoveryRow,
    rt.CompletionRow,
    rt.TankRow,
    rt.FailureRow,
    rt.SwitchingRow,
    rt.SpeedRow,
    rt.RunRow,
    rt.SwitchRow,
)


def _sw(index: int, kind: str, switch_s: float, true_end_s: float | None) -> rt.Switch:
    """A switch as the collector makes it: the model and whether a truth exists from the vocabulary."""
    return rt.Switch(index, kind, MODEL_FOR_KIND.get(kind), switch_s, true_end_s, kind in TRUE_END_FLAG)


def _run(
    process: str,
    position: str,
    method: str,
    seed: int,
    reason: str = Outcome.SUCCESS,
    *,
    completion_s: float | None = None,
    duration_s: float = 20.0,
    tank_min_j: float | None = 0.8,
    tank_min_contact_j: float | None = 0.75,
    loop_wall_s: float | None = 16.0,
    switches: tuple[rt.Switch, ...] = (),
    folder: Path = FOLDER,
    completed: bool | None = None,
    recoveries: int = 0,
) -> rt.RunRecord:
    success = reason == Outcome.SUCCESS
    done = success if completed is None else completed
    return rt.RunRecord(
        path=str(folder / "runs" / process / f"{position}-{method}-s{seed}.mcap"),
        process=process,
        position=position,
        method=method,
        seed=seed,
        code_version="0.1.0+golden",
        overrides=("bos.1.timeout_s=1.6",),
        outcome=Outcome.SUCCESS if success else Outcome.FAILURE,
        reason=reason,
        detail="" if success else f"{reason} in BO 1 at {duration_s:.1f} s",
        duration_s=duration_s,
        completion_time_s=completion_s if success else None,
        tank_min_j=tank_min_j,
        tank_min_contact_j=tank_min_contact_j,
        loop_wall_s=loop_wall_s,
        switches=switches,
        completed=completed,
        recoveries=recoveries,
        cycle_time_s=completion_s if done else None,
    )


def _usb_switches(offset_s: float) -> tuple[rt.Switch, ...]:
    return (
        _sw(0, "move_to_pose", 2.0 + offset_s, None),
        _sw(1, "establish_contact", 5.1 + offset_s, 5.0 + offset_s),  # 100 ms late
        _sw(2, "find_socket", 9.0 + offset_s, 9.25 + offset_s),  # 250 ms early
        _sw(3, "plug", 20.0 + offset_s, 19.9 + offset_s),
        _sw(4, "unplug", 24.0 + offset_s, 23.5 + offset_s),
    )


RECORDS = (
    _run("usb", "A", Method.LEARNED, 1, completion_s=30.5, duration_s=31.0, switches=_usb_switches(0.0)),
    # recovery on: a plug that missed went back to find_socket once and the process completed
    _run(
        "usb",
        "A",
        Method.LEARNED,
        4,
        "no_progress",
        completion_s=41.0,
        duration_s=41.5,
        completed=True,
        recoveries=1,
    ),
    _run("usb", "A", Method.LEARNED, 5, "no_progress", duration_s=60.0, completed=False, recoveries=2),
    _run(
        "usb",
        "A",
        Method.LEARNED,
        2,
        "premature_transition",
        duration_s=6.5,
        switches=(
            _sw(0, "move_to_pose", 2.0, None),
            _sw(1, "establish_contact", 4.0, 4.05),
            _sw(2, "find_socket", 6.0, None),
        ),
    ),
    _run(
        "usb",
        "A",
        Method.LEARNED,
        3,
        "tank_empty",
        duration_s=12.0,
        tank_min_j=-0.01,
        tank_min_contact_j=-0.01,
    ),
    _run(
        "usb",
        "A",
        Method.BASELINE,
        1,
        completion_s=25.25,
        duration_s=26.0,
        loop_wall_s=None,
        switches=_usb_switches(1.0),
    ),
    _run("usb", "B", Method.BASELINE, 2, "bo_timeout", duration_s=40.0, loop_wall_s=33.0),
    _run("usb", "B", Method.LEARNED, 1, completion_s=35.0, duration_s=35.5, switches=_usb_switches(3.0)),
    _run("peg-ht", "A", Method.LEARNED, 1, completion_s=32.0, duration_s=32.5, loop_wall_s=25.0),
    _run(
        "peg-lt",
        "A",
        Method.LEARNED,
        1,
        "bo_timeout",
        duration_s=60.0,
        tank_min_j=None,
        tank_min_contact_j=None,
    ),
    _run(
        "peg-lt",
        "B",
        Method.ORACLE,
        1,
        completion_s=28.0,
        duration_s=28.5,
        switches=(_sw(0, "move_to_pose", 1.5, None), _sw(1, "insert", 20.0, 20.0)),
    ),
    _run("screw-big", "A", Method.BASELINE, 1, "bo_timeout", duration_s=10.0),
    _run(
        "screw-small",
        "A",
        Method.LEARNED,
        1,
        completion_s=4.5,
        duration_s=5.0,
        loop_wall_s=4.0,
        switches=(_sw(0, "find_screw", 1.0, 0.9), _sw(1, "screw", 4.5, 4.4985)),
    ),
    _run(
        "screw-small",
        "A",
        Method.LEARNED,
        2,
        completion_s=5.25,
        duration_s=5.75,
        loop_wall_s=4.5,
        switches=(_sw(0, "find_screw", 1.25, 1.0), _sw(1, "screw", 5.25, 5.3)),
    ),
    _run(
        "touch",
        "A",
        Method.ORACLE,
        1,
        completion_s=3.0,
        duration_s=3.5,
        loop_wall_s=3.0,
        switches=(_sw(0, "move_to_pose", 1.0, None), _sw(1, "establish_contact", 2.0, 2.0)),
    ),
    _run(
        "usb",
        "A",
        Method.DELAYED_ORACLE,
        3,
        completion_s=31.0,
        duration_s=31.5,
        switches=(_sw(1, "establish_contact", 5.3, 5.0),),
    ),
    _run("touch", "B", Method.BASELINE, 1, "bo_timeout", duration_s=2.0, folder=Path("/elsewhere")),
)
"""Hand-built runs; the order is the collector's (sorted log paths do not matter to the tables)."""

SKIPPED = [("/campaign/runs/usb/corrupt.mcap", "the log is corrupt"), ("/campaign/x.mcap", "truncated")]


def _tables() -> dict[str, tuple[rt.Row, ...]]:
    """Every table function on :data:`RECORDS`, by table name."""
    return {
        "success": rt.success_table(RECORDS),
        "recoveries": rt.recovery_table(RECORDS),
        "completion": rt.completion_table(RECORDS),
        "tank": rt.tank_table(RECORDS),
        "failures": rt.failure_table(RECORDS),
        "switching": rt.switching_table(RECORDS),
        "speed": rt.speed_table(RECORDS),
        "runs": rt.run_table(RECORDS, FOLDER),
        "switches": rt.switch_table(RECORDS),
    }


def _plain(value: Any) -> Any:
    """JSON-ready, floats to 12 significant digits (the last bits may differ between libm builds)."""
    if isinstance(value, float):
        return float(f"{value:.12g}")
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _markdown() -> str:
    coll = Collection(FOLDER, list(RECORDS), SKIPPED, "0.1.0+golden", ("bos.1.timeout_s=1.6",))
    return markdown(build_report(coll))


def test_tables_match_the_golden_file() -> None:
    tables = _plain({name: [asdict(r) for r in rows] for name, rows in _tables().items()})
    path = GOLDEN / "report_tables.json"
    if REGEN:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(json.dumps(tables, indent=2) + "\n", encoding="utf-8")
        pytest.skip(f"regenerated {path}")
    golden = json.loads(path.read_text(encoding="utf-8"))
    assert list(tables) == list(golden)
    for name, rows in tables.items():
        assert rows == golden[name], f"table {name} differs from {path} (see the module docstring)"


def test_markdown_matches_the_golden_file() -> None:
    text = _markdown()
    path = GOLDEN / "report.md"
    if REGEN:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(text, encoding="utf-8")
        pytest.skip(f"regenerated {path}")
    assert text == path.read_text(encoding="utf-8")


def test_build_report_adds_up_the_table_functions() -> None:
    coll = Collection(FOLDER, list(RECORDS), SKIPPED, "0.1.0+golden", ())
    rep = build_report(coll)
    assert rep.tables() == _tables()
    assert list(rep.tables()) == list(rt.TABLES)
    assert rep.n_runs == len(RECORDS)
    assert [(s.log, s.why) for s in rep.skipped] == SKIPPED


@pytest.mark.parametrize("row", ROW_TYPES, ids=lambda t: t.__name__)
def test_every_field_has_one_column_with_its_unit(row: type[rt.Row]) -> None:
    names = [f.name for f in fields(row)]
    assert sorted(c.name for c in row.COLUMNS) == sorted(names)
    assert row.names() == tuple(names)
    for c in row.COLUMNS:
        # a field named in a unit says it in its header: mean_s -> "mean [s]"
        suffix = c.name.rsplit("_", 1)[-1]
        if suffix in ("s", "j", "ms") and not c.name.startswith("n_"):
            assert c.unit == {"s": "s", "j": "J", "ms": "ms"}[suffix], c
            assert c.title == f"{c.header} [{c.unit}]"


def test_recovery_table_by_hand() -> None:
    """usb A learned: 5 runs; strict 1 (seed 1), completed 2 (seeds 1, 4), 3 recoveries."""
    row = next(
        r for r in rt.recovery_table(RECORDS) if (r.variant, r.position, r.method) == ("usb", "A", "learned")
    )
    assert (row.n, row.strict, row.completed) == (5, 1, 2)
    assert row.recoveries_per_run == pytest.approx(3 / 5)
    assert row.cycle_s == pytest.approx((30.5 + 41.0) / 2)
    assert row.cycle_recovered_s == pytest.approx(41.0)
    assert row.recovery_cost_s == pytest.approx(41.0 - 30.5)
    assert (row.strict_low, row.strict_high) == pytest.approx(rt.wilson(1, 5))


def test_tables_count_every_run_once() -> None:
    success, runs = rt.success_table(RECORDS), rt.run_table(RECORDS, FOLDER)
    assert sum(r.n for r in success) == len(RECORDS)
    assert sum(r.successes for r in success) == sum(r.success for r in RECORDS)
    assert sum(r.count for r in rt.failure_table(RECORDS)) == sum(not r.success for r in RECORDS)
    assert len(runs) == len(RECORDS)
    assert len(rt.switch_table(RECORDS)) == sum(len(r.switches) for r in RECORDS)
    # Table III rows: per family (with the paper's numbers), then per variant where a family has several
    completion = rt.completion_table(RECORDS)
    groups = [(r.process, r.grouping) for r in completion]
    assert groups.index(("Peg", "process (Table III)")) < groups.index(("peg-ht", "variant"))
    assert all(r.paper_mean_s is None for r in completion if r.grouping == "variant")
    # the log outside the folder keeps its absolute path
    assert {r.log for r in runs if r.variant == "touch"} == {
        "runs/touch/A-oracle-s1.mcap",
        "/elsewhere/runs/touch/B-baseline-s1.mcap",
    }


def test_switching_delays_are_switch_minus_true_end() -> None:
    row = next(
        r for r in rt.switching_table(RECORDS) if (r.method, r.bo_kind) == (Method.LEARNED, "find_socket")
    )
    # 3 learned usb runs switched find_socket: -250 ms twice, and one premature (no true end)
    assert (row.n, row.no_true_end, row.early) == (3, 1, 2)
    assert row.median_ms == pytest.approx(-250.0) and row.decided_by == "model find_socket"
    move = next(r for r in rt.switching_table(RECORDS) if r.bo_kind == "move_to_pose")
    assert move.no_true_end is None and move.median_ms is None  # move-to-pose has no truth
