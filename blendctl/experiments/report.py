"""The campaign report, rebuilt from the MCAP logs alone (paper Sec. IV, Fig. 5-7, Table III).

:func:`collect` reads every ``*.mcap`` under a folder (metadata and events; the result files a
campaign writes beside them are not read), skips and names what cannot count (unreadable or
truncated logs, interrupted runs, other code versions or overrides, duplicates), and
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
a target. :func:`write_report` writes ``report.md``, CSV and JSON files and PNG plots.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.experiments.campaign import METHODS, PAPER_VARIANTS
from blendctl.runlog import read_run
from blendctl.switching.oracle import TRUE_END_FLAG

WILSON_CONFIDENCE = 0.95

FAMILY = {"usb": "USB", "peg-ht": "Peg", "peg-lt": "Peg", "screw-big": "Screw", "screw-small": "Screw"}
"""Table III groups the variants by process: one USB, one peg and one screw row per method."""

PAPER_TABLE_III = {
    ("USB", "learned"): (32.683, 10.596),
    ("USB", "baseline"): (25.907, 13.278),
    ("Screw", "learned"): (4.726, 1.103),
    ("Screw", "baseline"): (3.084, 0.508),
    ("Peg", "learned"): (32.227, 7.088),
    ("Peg", "baseline"): (52.614, 10.817),
}
"""Table III: completion time mean and std [s] per process and method."""

PAPER_SUCCESS = {
    ("usb", "learned"): "8/10 (Sec. IV.A, Fig. 6)",
    ("usb", "baseline"): "4/10 (Sec. IV.A, Fig. 6)",
    ("screw-big", "learned"): "80-100 % (Sec. IV.A); 100 % full driving",
    ("screw-small", "learned"): "80-100 % (Sec. IV.A); 100 % full driving",
    ("screw-big", "baseline"): "0 % full driving; ~50 % within 2 mm (Sec. IV.A)",
    ("screw-small", "baseline"): "0 % full driving; ~50 % within 2 mm (Sec. IV.A)",
    ("peg-ht", "learned"): "80-90 % (Sec. IV.A), > 80 % at A and B (Fig. 7)",
    ("peg-lt", "learned"): "80-90 % (Sec. IV.A), > 80 % at A and B (Fig. 7)",
}
"""What the paper's text says of Fig. 6 / Fig. 7 (the bar heights themselves are not in the text)."""


class ReportError(BlendctlError):
    """Nothing usable to report on (no logs, or every log skipped)."""


@dataclass(frozen=True)
class Switch:
    """One BO's switching decision against its true end, from a log's events."""

    index: int
    kind: str
    model: str | None
    """Table II model deciding this BO kind (``None``: a recipe condition ends it)."""
    switch_s: float
    true_end_s: float | None
    """``None``: the true end never came during the run (a premature switch), or has no truth."""
    has_truth: bool = True
    """Whether the ground truth marks this BO kind's end at all (move-to-pose: no)."""

    @property
    def delay_s(self) -> float | None:
        """Switch minus true end [s]: > 0 late, < 0 early."""
        return None if self.true_end_s is None else self.switch_s - self.true_end_s


@dataclass(frozen=True)
class RunRecord:
    """One run as its log tells it."""

    path: str
    process: str
    position: str
    method: str
    seed: int
    code_version: str
    overrides: tuple[str, ...]
    outcome: str
    reason: str
    detail: str
    duration_s: float
    completion_time_s: float | None
    """When the last BO ended (``process_end``), successful runs only [s]."""
    tank_min_j: float | None
    tank_min_contact_j: float | None
    """The tank's minimum from the end of the first BO (move-to-pose) on: the contact-rich part [J]."""
    loop_wall_s: float | None
    switches: tuple[Switch, ...] = field(default_factory=tuple)

    @property
    def success(self) -> bool:
        """The referee's verdict."""
        return self.outcome == "success"

    @property
    def key(self) -> tuple[str, str, str, int]:
        """(process, position, method, seed): one trial of the protocol."""
        return (self.process, self.position, self.method, self.seed)

    @property
    def rtf(self) -> float | None:
        """Real-time factor of the control loop (simulated over wall-clock time)."""
        if not self.loop_wall_s or self.loop_wall_s <= 0:
            return None
        return self.duration_s / self.loop_wall_s


@dataclass
class Collection:
    """The runs a report counts, and what it skipped and why."""

    folder: Path
    records: list[RunRecord]
    skipped: list[tuple[str, str]]
    code_version: str
    overrides: tuple[str, ...]


def _record(path: Path) -> RunRecord:
    """Read one log into a :class:`RunRecord`; raise :class:`BlendctlError` saying why it cannot count."""
    run = read_run(path)  # LogError for unreadable, truncated, corrupt or foreign files
    meta, outcome = run.metadata, run.outcome
    if outcome is None:
        raise BlendctlError("the log has no outcome event")
    if outcome["kind"] == "interrupted":
        raise BlendctlError("the run was interrupted (Ctrl-C or a stopped campaign); run the campaign again")
    missing = [k for k in ("process", "position", "method", "seed", "recipe_yaml") if k not in meta]
    if missing:
        raise BlendctlError(f"not a blendctl trial log (metadata lacks {', '.join(missing)})")
    try:
        recipe = rc.parse_recipe(meta["recipe_yaml"], f"{path} (recipe in the log)")
        seed = int(meta["seed"])
        overrides = tuple(json.loads(meta.get("overrides", "[]")))
    except (ValueError, TypeError) as exc:
        raise BlendctlError(f"unreadable metadata ({exc})") from None
    true_ends: dict[int, float] = {}
    switches: list[Switch] = []
    completion: float | None = None
    for ev in run.events:
        if ev["kind"] == "true_end":
            true_ends.setdefault(int(ev["index"]), float(ev["t_s"]))
        elif ev["kind"] == "process_end":
            completion = float(ev["t_s"])
    for ev in run.events:
        if ev["kind"] == "bo_end":
            i = int(ev["index"])
            kind = recipe.bos[i].kind
            switches.append(
                Switch(
                    i,
                    kind,
                    rc.MODEL_FOR_KIND.get(kind),
                    float(ev["t_s"]),
                    true_ends.get(i),
                    kind in TRUE_END_FLAG,
                )
            )

    def num(key: str) -> float | None:
        value = outcome.get(key)
        return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None

    return RunRecord(
        path=str(path),
        process=meta["process"],
        position=meta["position"],
        method=meta["method"],
        seed=seed,
        code_version=meta.get("code_version", "?"),
        overrides=overrides,
        outcome=outcome["kind"],
        reason=str(outcome.get("reason", outcome["kind"])),
        detail=str(outcome.get("detail", "")),
        duration_s=_duration(num("duration_s"), run.t_s),
        completion_time_s=completion if outcome["kind"] == "success" else None,
        tank_min_j=num("tank_min_j"),
        tank_min_contact_j=_tank_min_after_first_bo(run),
        loop_wall_s=num("loop_wall_s"),
        switches=tuple(switches),
    )


def _tank_min_after_first_bo(run: Any) -> float | None:
    """Lowest tank energy logged from the first ``bo_end`` on, ``None`` without one [J]."""
    first = next((float(e["t_s"]) for e in run.events if e["kind"] == "bo_end"), None)
    tank = run.fields.get("tank")
    if first is None or tank is None:
        return None
    later = tank[run.t_s >= first, 0]
    return float(later.min()) if later.size else None


def _duration(logged: float | None, t_s: Any) -> float:
    """The outcome event's duration, else the last step's time (0 without steps) [s]."""
    if logged is not None:
        return logged
    return float(t_s[-1]) if len(t_s) else 0.0


def collect(
    folder: Path, code_version: str | None = None, progress: Callable[[int, int], None] | None = None
) -> Collection:
    """Every countable run under ``folder``, one per trial, of one code version and override set.

    Args:
        folder: Searched recursively for ``*.mcap``.
        code_version: Count only logs of this version (default: the one most logs have).
        progress: Called with (logs read, logs found) after each log.

    Raises:
        ReportError: No folder, no logs, or none usable (the reasons are in the message).
    """
    if not folder.is_dir():
        raise ReportError(f"{folder}: no such folder")
    paths = sorted(p for p in folder.rglob("*.mcap") if p.is_file() and ".partial" not in p.parts)
    if not paths:
        raise ReportError(f"{folder}: no *.mcap run logs here; run `blendctl campaign --out {folder}` first")
    good: list[RunRecord] = []
    skipped: list[tuple[str, str]] = []
    for i, p in enumerate(paths):
        try:
            good.append(_record(p))
        except BlendctlError as exc:
            skipped.append((str(p), str(exc).removeprefix(f"{p}: ").splitlines()[0]))
        except (KeyError, IndexError, TypeError, ValueError) as exc:  # events that no blendctl run writes
            skipped.append((str(p), f"malformed events ({type(exc).__name__}: {exc})"))
        if progress is not None:
            progress(i + 1, len(paths))
    if not good:
        raise ReportError(_nothing(folder, skipped))
    groups = Counter((r.code_version, r.overrides) for r in good)
    if code_version is not None:
        mine = [g for g in groups if g[0] == code_version]
        if not mine:
            have = ", ".join(sorted({g[0] for g in groups}))
            raise ReportError(f"{folder}: no log of code version {code_version} (the logs have {have})")
        version, overrides = max(mine, key=lambda g: groups[g])
    else:
        version, overrides = max(groups, key=lambda g: (groups[g], g[0]))
    records: dict[tuple[str, str, str, int], RunRecord] = {}
    for r in good:
        if r.code_version != version:
            skipped.append((r.path, f"made by code version {r.code_version}, the report counts {version}"))
        elif r.overrides != overrides:
            skipped.append(
                (r.path, f"run with --set {list(r.overrides)}, the report counts {list(overrides)}")
            )
        elif r.key in records:
            skipped.append((r.path, f"the same trial as {records[r.key].path}; counted once"))
        else:
            records[r.key] = r
    return Collection(folder, list(records.values()), skipped, version, overrides)


def _nothing(folder: Path, skipped: list[tuple[str, str]]) -> str:
    lines = [f"{folder}: none of the {len(skipped)} logs can be counted:"]
    lines += [f"  {p}: {why}" for p, why in skipped[:20]]
    if len(skipped) > 20:
        lines.append(f"  ... and {len(skipped) - 20} more")
    return "\n".join(lines)


def wilson(successes: int, n: int, confidence: float = WILSON_CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a success rate (scipy's binomtest; the SPEC's 8/10 -> 0.49-0.94)."""
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def _order(values: Iterable[str], first: Iterable[str]) -> list[str]:
    first = list(first)
    vals = set(values)
    return [v for v in first if v in vals] + sorted(vals - set(first))


def _stats(values: list[float]) -> tuple[float | None, float | None]:
    """(mean, sample std) or None where undefined."""
    if not values:
        return None, None
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else None)


def _decided_by(method: str, kind: str, model: str | None) -> str:
    """What ends a BO of ``kind`` under ``method``: a Table II model, the truth, a recipe condition."""
    if method == "learned" and model:
        return f"model {model}"
    if method in ("oracle", "delayed_oracle") and kind in TRUE_END_FLAG:
        return "ground truth" if method == "oracle" else "ground truth + hold"
    if method in ("learned", "oracle", "delayed_oracle"):
        return "recipe condition"
    return "position threshold" if method == "baseline" else method


def _pct(values: list[float], q: float) -> float:
    """The ``q`` quantile, an observed value (the nearest rank)."""
    return float(np.percentile(values, 100.0 * q, method="nearest"))


@dataclass
class Report:
    """The report's tables (rows of plain data) and where they came from."""

    folder: str
    code_version: str
    overrides: list[str]
    n_runs: int
    skipped: list[dict[str, str]]
    success: list[dict[str, Any]]
    completion: list[dict[str, Any]]
    tank: list[dict[str, Any]]
    failures: list[dict[str, Any]]
    switching: list[dict[str, Any]]
    speed: list[dict[str, Any]]
    runs: list[dict[str, Any]]
    switches: list[dict[str, Any]]


def build_report(coll: Collection) -> Report:
    """Compute every table of the report from the collected runs (see the module docstring)."""
    recs = coll.records
    variants = _order({r.process for r in recs}, PAPER_VARIANTS)
    positions = _order({r.position for r in recs}, ("A", "B"))
    methods = _order({r.method for r in recs}, METHODS)
    by = defaultdict(list)
    for r in recs:
        by[(r.process, r.position, r.method)].append(r)

    success = []
    for v in variants:
        for pos in positions:
            for m in methods:
                group = by.get((v, pos, m), [])
                if not group:
                    continue
                k, n = sum(r.success for r in group), len(group)
                lo, hi = wilson(k, n)
                success.append(
                    {
                        "variant": v,
                        "position": pos,
                        "method": m,
                        "n": n,
                        "successes": k,
                        "rate": k / n,
                        "ci_low": lo,
                        "ci_high": hi,
                        "paper": PAPER_SUCCESS.get((v, m), ""),
                    }
                )

    completion = []
    families = _order({FAMILY.get(v, v) for v in variants}, ("USB", "Peg", "Screw"))
    for label, members, paper in (
        *((f, [v for v in variants if FAMILY.get(v, v) == f], True) for f in families),
        # variant rows where a process groups several variants (the pegs, the screws)
        *(
            (v, [v], False)
            for v in variants
            if sum(FAMILY.get(u, u) == FAMILY.get(v, v) for u in variants) > 1
        ),
    ):
        for m in methods:
            group = [r for r in recs if r.process in members and r.method == m]
            if not group:
                continue
            times = [r.completion_time_s for r in group if r.success and r.completion_time_s is not None]
            mean, std = _stats(times)
            ref = PAPER_TABLE_III.get((label, m)) if paper else None
            completion.append(
                {
                    "process": label,
                    "grouping": "process (Table III)" if paper else "variant",
                    "method": m,
                    "n_success": len(times),
                    "n_runs": len(group),
                    "mean_s": mean,
                    "std_s": std,
                    "paper_mean_s": ref[0] if ref else None,
                    "paper_std_s": ref[1] if ref else None,
                }
            )

    tank = []
    for v in variants:
        for m in methods:
            mins = [
                r.tank_min_j for r in recs if r.process == v and r.method == m and r.tank_min_j is not None
            ]
            if mins:
                tank.append(
                    {
                        "variant": v,
                        "method": m,
                        "n": len(mins),
                        "min_j": min(mins),
                        "median_j": statistics.median(mins),
                        "max_j": max(mins),
                        "runs_at_or_below_zero": sum(x <= 0.0 for x in mins),
                        "lowest_after_move_j": min(
                            (
                                r.tank_min_contact_j
                                for r in recs
                                if r.process == v and r.method == m and r.tank_min_contact_j is not None
                            ),
                            default=None,
                        ),
                    }
                )

    failures = []
    for (v, pos, m), group in sorted(
        by.items(), key=lambda kv: (variants.index(kv[0][0]), kv[0][1], kv[0][2])
    ):
        reasons: dict[str, list[RunRecord]] = defaultdict(list)
        for r in group:
            if not r.success:
                reasons[r.reason].append(r)
        for reason, rs in sorted(reasons.items()):
            failures.append(
                {
                    "variant": v,
                    "position": pos,
                    "method": m,
                    "reason": reason,
                    "count": len(rs),
                    "seeds": " ".join(str(r.seed) for r in sorted(rs, key=lambda r: r.seed)),
                    "example": rs[0].detail,
                }
            )

    switching = []
    keys = sorted(
        {(r.method, s.kind, s.model) for r in recs for s in r.switches},
        key=lambda k: (methods.index(k[0]), rc.BO_KINDS.index(k[1]) if k[1] in rc.BO_KINDS else 99),
    )
    for m, kind, model in keys:
        sw = [s for r in recs if r.method == m for s in r.switches if s.kind == kind]
        delays = [round(1e3 * s.delay_s, 6) for s in sw if s.delay_s is not None]
        switching.append(
            {
                "method": m,
                "bo_kind": kind,
                "decided_by": _decided_by(m, kind, model),
                "n": len(sw),
                "no_true_end": sum(s.true_end_s is None for s in sw) if kind in TRUE_END_FLAG else None,
                "early": sum(d < 0 for d in delays),
                "median_ms": statistics.median(delays) if delays else None,
                "p10_ms": _pct(delays, 0.1) if delays else None,
                "p90_ms": _pct(delays, 0.9) if delays else None,
                "min_ms": min(delays) if delays else None,
                "max_ms": max(delays) if delays else None,
            }
        )

    speed = []
    for m in methods:
        rs = [r for r in recs if r.method == m and r.rtf is not None]
        if rs:
            rtfs = [r.rtf for r in rs if r.rtf is not None]
            speed.append(
                {
                    "method": m,
                    "n": len(rs),
                    "sim_s": sum(r.duration_s for r in rs),
                    "loop_wall_s": sum(r.loop_wall_s or 0.0 for r in rs),
                    "rtf_overall": sum(r.duration_s for r in rs) / sum(r.loop_wall_s or 0.0 for r in rs),
                    "rtf_min": min(rtfs),
                    "rtf_median": statistics.median(rtfs),
                    "rtf_max": max(rtfs),
                }
            )

    runs = [
        {
            "variant": r.process,
            "position": r.position,
            "method": r.method,
            "seed": r.seed,
            "outcome": r.outcome,
            "reason": r.reason,
            "duration_s": r.duration_s,
            "completion_time_s": r.completion_time_s,
            "tank_min_j": r.tank_min_j,
            "tank_min_after_move_j": r.tank_min_contact_j,
            "rtf": r.rtf,
            "log": str(Path(r.path).relative_to(coll.folder))
            if Path(r.path).is_relative_to(coll.folder)
            else r.path,
        }
        for r in sorted(
            recs, key=lambda r: (variants.index(r.process), r.position, methods.index(r.method), r.seed)
        )
    ]
    return Report(
        folder=str(coll.folder),
        code_version=coll.code_version,
        overrides=list(coll.overrides),
        n_runs=len(recs),
        skipped=[{"log": p, "why": w} for p, w in coll.skipped],
        success=success,
        completion=completion,
        tank=tank,
        failures=failures,
        switching=switching,
        speed=speed,
        runs=runs,
        switches=[
            {
                "variant": r.process,
                "position": r.position,
                "method": r.method,
                "seed": r.seed,
                "bo_index": s.index,
                "bo_kind": s.kind,
                "has_truth": s.has_truth,
                "switch_s": s.switch_s,
                "true_end_s": s.true_end_s,
                "delay_ms": None if s.delay_s is None else round(1e3 * s.delay_s, 6),
            }
            for r in recs
            for s in r.switches
        ],
    )


TABLES = ("success", "completion", "tank", "failures", "switching", "speed", "runs", "switches")
"""The report's tables, one CSV each."""


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


COLUMNS: dict[str, dict[str, str]] = {
    "success": {
        "variant": "variant",
        "position": "position",
        "method": "method",
        "successes": "successes",
        "n": "runs",
        "rate": "rate",
        "ci_low": "95 % CI low",
        "ci_high": "95 % CI high",
        "paper": "paper",
    },
    "completion": {
        "process": "process",
        "grouping": "grouping",
        "method": "method",
        "n_success": "successful runs",
        "n_runs": "runs",
        "mean_s": "mean [s]",
        "std_s": "std [s]",
        "paper_mean_s": "paper mean [s]",
        "paper_std_s": "paper std [s]",
    },
    "tank": {
        "variant": "variant",
        "method": "method",
        "n": "runs",
        "min_j": "lowest [J]",
        "median_j": "median [J]",
        "max_j": "highest [J]",
        "runs_at_or_below_zero": "runs at or below 0 J",
        "lowest_after_move_j": "lowest after move-to-pose [J]",
    },
    "failures": {
        "variant": "variant",
        "position": "position",
        "method": "method",
        "reason": "reason",
        "count": "runs",
        "seeds": "seeds",
        "example": "example",
    },
    "switching": {
        "method": "method",
        "bo_kind": "BO",
        "decided_by": "decided by",
        "n": "switches",
        "no_true_end": "no true end",
        "early": "early",
        "median_ms": "median [ms]",
        "p10_ms": "p10 [ms]",
        "p90_ms": "p90 [ms]",
    },
    "speed": {
        "method": "method",
        "n": "runs",
        "sim_s": "simulated [s]",
        "loop_wall_s": "loop wall [s]",
        "rtf_overall": "overall",
        "rtf_min": "slowest run",
        "rtf_median": "median",
        "rtf_max": "fastest",
    },
}
"""Columns (key -> header) each printed table shows, for report.md and the terminal."""

SECTIONS = (
    ("success", "Success rate (Fig. 6, Fig. 7), Wilson 95 % intervals", ""),
    (
        "completion",
        "Completion time of successful runs (Table III)",
        "From the start to the end of the last BO (the post-roll hold excluded); sample std.",
    ),
    ("tank", "Energy tank minimum per run (Fig. 5; E_tank(0) = 1 J)", ""),
    ("failures", "Failures by reason", ""),
    (
        "switching",
        "When each BO switched against its true end",
        "Switch time minus the ground truth's end of the BO (> 0: late). For learned runs the switch of a "
        "model-decided BO is the detector's fire. *no true end*: the switch came and the BO's true end never "
        "did (a premature transition).",
    ),
    (
        "speed",
        "Speed: real-time factor of the 1 kHz loop",
        "Simulated time over the control loop's wall time.",
    ),
)


def _md_table(rows: list[dict[str, Any]], columns: dict[str, str]) -> list[str]:
    lines = ["| " + " | ".join(columns.values()) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_fmt(r.get(k)) for k in columns) + " |" for r in rows]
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
    for name, title, note in SECTIONS:
        rows = getattr(rep, name)
        lines += ["", f"## {title}", ""] + ([note, ""] if note else [])
        lines += _md_table(rows, COLUMNS[name]) if rows else ["None."]
    if rep.skipped:
        lines += ["", f"## Skipped logs ({len(rep.skipped)})", ""]
        lines += [f"- `{s['log']}`: {s['why']}" for s in rep.skipped]
    lines += ["", "Files: " + ", ".join(f"`{t}.csv`" for t in TABLES) + ", `report.json`, plots `*.png`.", ""]
    return "\n".join(lines)


def write_report(rep: Report, out: Path, plots: bool = True) -> list[Path]:
    """Write ``report.md``, one CSV per table, ``report.json`` and (``plots``) the PNG plots into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "report.md", out / "report.json"]
    written[0].write_text(markdown(rep), encoding="utf-8")
    written[1].write_text(json.dumps(asdict(rep), indent=2), encoding="utf-8")
    for name in TABLES:
        rows: list[dict[str, Any]] = getattr(rep, name)
        path = out / f"{name}.csv"
        with path.open("w", newline="", encoding="utf-8") as fh:
            if rows:
                writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
        written.append(path)
    if plots:
        from blendctl.experiments.report_plots import plot_report

        written += plot_report(rep, out)
    return written
