"""Printing a :class:`~blendctl.experiments.report_tables.Report`: Markdown, CSV, JSON, the terminal, plots.

Every printed header comes from the rows' own columns (:class:`~blendctl.experiments.report_tables.Column`);
this module only lays them out. The plots are drawn by :mod:`blendctl.experiments.report_plots`
(matplotlib, imported only when plots are asked for).
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from blendctl.experiments.report_tables import TABLES, Report, Row

if TYPE_CHECKING:
    from rich.table import Table


@dataclass(frozen=True)
class Section:
    """One printed table of the report."""

    table: str
    """The :class:`Report`'s table (one of :data:`TABLES`)."""
    title: str
    note: str = ""
    """A paragraph under the title (report.md only)."""


SECTIONS = (
    Section("success", "Success rate (Fig. 6, Fig. 7), Wilson 95 % intervals"),
    Section(
        "recoveries",
        "Strict and completed verdicts, recoveries and cycle time",
        "Strict: the paper's verdict (a premature transition or a failed BO fails the run). Completed: "
        "the goal met after the hold, recoveries allowed (recipe `simulation.recovery: true`). Cycle "
        "time: the end of the last BO of completed runs; recovery cost: the mean cycle time of "
        "completed runs that recovered minus that of those that did not.",
    ),
    Section(
        "completion",
        "Completion time of successful runs (Table III)",
        "From the start to the end of the last BO (the post-roll hold excluded); sample std.",
    ),
    Section("tank", "Energy tank minimum per run (Fig. 5; E_tank(0) = 1 J)"),
    Section("failures", "Failures by reason"),
    Section(
        "switching",
        "When each BO switched against its true end",
        "Switch time minus the ground truth's end of the BO (> 0: late). For learned runs the switch of a "
        "model-decided BO is the detector's fire. *no true end*: the switch came and the BO's true end never "
        "did (a premature transition).",
    ),
    Section(
        "speed",
        "Speed: real-time factor of the 1 kHz loop",
        "Simulated time over the control loop's wall time.",
    ),
)
"""The tables report.md and the terminal show, in order (``runs`` and ``switches``: CSV and JSON only)."""


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _md_table(rows: tuple[Row, ...]) -> list[str]:
    columns = rows[0].shown()
    lines = ["| " + " | ".join(c.title for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_fmt(getattr(r, c.name)) for c in columns) + " |" for r in rows]
    return lines


def markdown(rep: Report) -> str:
    """The report as Markdown (``report.md``)."""
    lines = [
        "# blendctl campaign report",
        "",
        f"Rebuilt from the logs in `{rep.folder}` by `blendctl report`: {rep.n_runs} runs of code version "
        f"`{rep.code_version}`; recipe overrides: {' '.join(rep.overrides) or 'none'}. "
        "The paper's numbers are a reference from its text and Table III, not a target.",
    ]
    tables = rep.tables()
    for section in SECTIONS:
        rows = tables[section.table]
        lines += ["", f"## {section.title}", ""] + ([section.note, ""] if section.note else [])
        lines += _md_table(rows) if rows else ["None."]
    if rep.skipped:
        lines += ["", f"## Skipped logs ({len(rep.skipped)})", ""]
        lines += [f"- `{s.log}`: {s.why}" for s in rep.skipped]
    lines += ["", "Files: " + ", ".join(f"`{t}.csv`" for t in TABLES) + ", `report.json`, plots `*.png`.", ""]
    return "\n".join(lines)


def terminal_tables(rep: Report) -> list[Table]:
    """The printed tables as rich tables (``blendctl report``), numbers rounded to 3 digits."""
    from rich.markup import escape
    from rich.table import Table

    from blendctl.errors import printable

    def cell(value: Any) -> str:
        return (
            "-"
            if value is None
            else f"{value:.3g}"
            if isinstance(value, float)
            else escape(printable(str(value)))
        )

    shown = []
    tables = rep.tables()
    for section in SECTIONS:
        rows = tables[section.table]
        if not rows:
            continue
        table = Table(title=section.title)
        columns = rows[0].shown()
        for c in columns:
            table.add_column(escape(c.title))
        for row in rows:
            table.add_row(*(cell(getattr(row, c.name)) for c in columns))
        shown.append(table)
    return shown


def _write_csv(rows: tuple[Row, ...], path: Path) -> Path:
    """One table as CSV: its fields as the header, ``None`` as an empty cell; no rows, an empty file."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        if rows:
            writer = csv.writer(fh)
            writer.writerow(rows[0].names())
            writer.writerows(r.values() for r in rows)
    return path


def write_report(rep: Report, out: Path, plots: bool = True) -> list[Path]:
    """Write ``report.md``, one CSV per table, ``report.json`` and (``plots``) the PNG plots into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "report.md", out / "report.json"]
    written[0].write_text(markdown(rep), encoding="utf-8")
    written[1].write_text(json.dumps(asdict(rep), indent=2), encoding="utf-8")
    written += [_write_csv(rows, out / f"{name}.csv") for name, rows in rep.tables().items()]
    if plots:
        from blendctl.experiments.report_plots import plot_report

        written += plot_report(rep, out)
    return written
