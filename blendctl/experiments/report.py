"""The campaign report, rebuilt from the MCAP logs alone (paper Sec. IV, Fig. 5-7, Table III).

Three rooms, and this module adds them up:

* collecting (:mod:`~blendctl.experiments.report_collect`): :func:`collect` reads every
  ``*.mcap`` under a folder into a :class:`RunRecord` and skips and names what cannot count;
* the tables (:mod:`~blendctl.experiments.report_tables`): one pure function per table, each
  returning frozen rows that carry their headers and units;
* printing (:mod:`~blendctl.experiments.report_render`): :func:`write_report` writes
  ``report.md``, CSV and JSON files and PNG plots (:mod:`~blendctl.experiments.report_plots`).

:func:`build_report` computes:

* success per variant, position and method with Wilson 95 % score intervals (Fig. 6, Fig. 7);
* completion time (the last BO's end, successful runs) mean and sample std per process and
  method (Table III), per variant and per process family as the paper groups them;
* the energy tank's minimum per run (Fig. 5; E_tank(0) = 1 J must never reach zero, (25));
* failures by reason;
* when each BO's switch came against its true end, per Table II model and method (for learned
  runs the switch is the detector's fire);
* the real-time factor of the control loop.

The paper's own numbers (from its text and Table III) stand beside ours for reference, never as
a target.
"""

from __future__ import annotations

from blendctl.experiments.report_collect import Collection, ReportError, collect, read_record
from blendctl.experiments.report_render import SECTIONS, markdown, terminal_tables, write_report
from blendctl.experiments.report_tables import (
    TABLES,
    Column,
    Report,
    Row,
    RunRecord,
    SkippedLog,
    Switch,
    completion_table,
    failure_table,
    recovery_table,
    run_table,
    speed_table,
    success_table,
    switch_table,
    switching_table,
    tank_table,
    wilson,
)

__all__ = [
    "SECTIONS",
    "TABLES",
    "Collection",
    "Column",
    "Report",
    "ReportError",
    "Row",
    "RunRecord",
    "Switch",
    "build_report",
    "collect",
    "markdown",
    "read_record",
    "terminal_tables",
    "wilson",
    "write_report",
]


def build_report(coll: Collection) -> Report:
    """Every table of the report from the collected runs (see the module docstring)."""
    recs = coll.records
    return Report(
        folder=str(coll.folder),
        code_version=coll.code_version,
        overrides=coll.overrides,
        n_runs=len(recs),
        skipped=tuple(SkippedLog(log, why) for log, why in coll.skipped),
        success=success_table(recs),
        recoveries=recovery_table(recs),
        completion=completion_table(recs),
        tank=tank_table(recs),
        failures=failure_table(recs),
        switching=switching_table(recs),
        speed=speed_table(recs),
        runs=run_table(recs, coll.folder),
        switches=switch_table(recs),
    )
