"""The report's tables: pure functions from run records to frozen rows that carry their columns.

Each table is one function of the collected :class:`RunRecord` s returning a tuple of frozen rows
(mink's style: small typed results); every row type names its fields' headers and units once, in
its ``COLUMNS``, so ``report.md``, the CSV files and the terminal all print the same words. The
report (:class:`Report`) only holds them; :func:`blendctl.experiments.report.build_report` adds
them up and :mod:`blendctl.experiments.report_render` prints them.

Nothing here reads a log or draws: this module imports the vocabulary, ``statistics`` and numpy
(scipy lazily, for :func:`wilson`), so hand-built records test it (``tests/test_report_golden.py``).
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from blendctl.vocabulary import (
    BO_KINDS,
    CAMPAIGN_METHODS,
    EVALUATION_POSITIONS,
    PAPER_VARIANTS,
    TRUE_END_FLAG,
    Method,
    Outcome,
)

WILSON_CONFIDENCE = 0.95
"""Confidence of the success rates' score intervals [-]."""

FAMILY = {"usb": "USB", "peg-ht": "Peg", "peg-lt": "Peg", "screw-big": "Screw", "screw-small": "Screw"}
"""Table III groups the variants by process: one USB, one peg and one screw row per method."""

PROCESS_ORDER = ("USB", "Peg", "Screw")
"""Table III's processes, in the report's order."""

PAPER_TABLE_III: dict[tuple[str, str], tuple[float, float]] = {
    ("USB", Method.LEARNED): (32.683, 10.596),
    ("USB", Method.BASELINE): (25.907, 13.278),
    ("Screw", Method.LEARNED): (4.726, 1.103),
    ("Screw", Method.BASELINE): (3.084, 0.508),
    ("Peg", Method.LEARNED): (32.227, 7.088),
    ("Peg", Method.BASELINE): (52.614, 10.817),
}
"""Table III: completion time mean and std [s] per process and method."""

PAPER_SUCCESS: dict[tuple[str, str], str] = {
    ("usb", Method.LEARNED): "8/10 (Sec. IV.A, Fig. 6)",
    ("usb", Method.BASELINE): "4/10 (Sec. IV.A, Fig. 6)",
    ("screw-big", Method.LEARNED): "80-100 % (Sec. IV.A); 100 % full driving",
    ("screw-small", Method.LEARNED): "80-100 % (Sec. IV.A); 100 % full driving",
    ("screw-big", Method.BASELINE): "0 % full driving; ~50 % within 2 mm (Sec. IV.A)",
    ("screw-small", Method.BASELINE): "0 % full driving; ~50 % within 2 mm (Sec. IV.A)",
    ("peg-ht", Method.LEARNED): "80-90 % (Sec. IV.A), > 80 % at A and B (Fig. 7)",
    ("peg-lt", Method.LEARNED): "80-90 % (Sec. IV.A), > 80 % at A and B (Fig. 7)",
}
"""What the paper's text says of Fig. 6 / Fig. 7 (the bar heights themselves are not in the text)."""


# --- the tables' input: one run as its log tells it ---------------------------------------------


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
    completed: bool | None = None
    """Whether the process was completed (goal met after the hold), recoveries allowed; ``None``:
    the log predates the completed verdict, so it equals the strict one."""
    recoveries: int = 0
    """Recoveries the run made (back to an earlier BO after a failure) [-]."""
    cycle_time_s: float | None = None
    """When the last BO ended, for completed runs (strict successes or not) [s]."""

    @property
    def is_completed(self) -> bool:
        """The completed verdict (the strict one for logs without it)."""
        return self.success if self.completed is None else self.completed

    @property
    def success(self) -> bool:
        """The referee's verdict."""
        return self.outcome == Outcome.SUCCESS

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


# --- rows ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Column:
    """One column of a report table: a row's field, the words over it and its unit."""

    name: str
    """The row's field: the CSV header and the JSON key."""
    header: str
    """What report.md and the terminal print over the column (the unit follows in brackets)."""
    unit: str = ""
    """Physical unit, e.g. ``"s"``, ``"J"``, ``"ms"``; ``""`` for counts, ratios and words."""
    shown: bool = True
    """Whether the printed tables show it (else it is in the CSV and JSON files only)."""

    @property
    def title(self) -> str:
        """The printed header: ``"mean [s]"``."""
        return f"{self.header} [{self.unit}]" if self.unit else self.header


@dataclass(frozen=True)
class Row:
    """A row of a report table: its fields are the CSV columns, in order; ``COLUMNS`` names each once."""

    COLUMNS: ClassVar[tuple[Column, ...]] = ()
    """Every field's column, in the printed order."""

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The fields in their declared order: the CSV header [-]."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def shown(cls) -> tuple[Column, ...]:
        """The columns report.md and the terminal print, in order."""
        return tuple(c for c in cls.COLUMNS if c.shown)

    def values(self) -> tuple[Any, ...]:
        """The row's values in :meth:`names`' order (a CSV line)."""
        return tuple(getattr(self, name) for name in self.names())


@dataclass(frozen=True)
class SuccessRow(Row):
    """Success of one variant, position and method, with its Wilson score interval (Fig. 6, Fig. 7)."""

    variant: str
    position: str
    method: str
    n: int
    successes: int
    rate: float
    ci_low: float
    ci_high: float
    paper: str

    COLUMNS = (
        Column("variant", "variant"),
        Column("position", "position"),
        Column("method", "method"),
        Column("successes", "successes"),
        Column("n", "runs"),
        Column("rate", "rate"),
        Column("ci_low", "95 % CI low"),
        Column("ci_high", "95 % CI high"),
        Column("paper", "paper"),
    )


@dataclass(frozen=True)
class RecoveryRow(Row):
    """Strict and completed verdicts of one variant, position and method, and what recovery cost.

    Strict is the paper's verdict (a premature transition or a failed BO fails the run);
    completed counts every run whose goal was met after the hold, recoveries allowed.
    """

    variant: str
    position: str
    method: str
    n: int
    strict: int
    strict_low: float
    strict_high: float
    completed: int
    completed_low: float
    completed_high: float
    recoveries_per_run: float
    cycle_s: float | None
    cycle_recovered_s: float | None
    recovery_cost_s: float | None

    COLUMNS = (
        Column("variant", "variant"),
        Column("position", "position"),
        Column("method", "method"),
        Column("n", "runs"),
        Column("strict", "strict"),
        Column("strict_low", "strict CI low"),
        Column("strict_high", "strict CI high"),
        Column("completed", "completed"),
        Column("completed_low", "completed CI low"),
        Column("completed_high", "completed CI high"),
        Column("recoveries_per_run", "recoveries per run"),
        Column("cycle_s", "cycle time, completed", "s"),
        Column("cycle_recovered_s", "cycle time, recovered", "s"),
        Column("recovery_cost_s", "recovery cost", "s"),
    )


@dataclass(frozen=True)
class CompletionRow(Row):
    """Completion time of the successful runs of one process (or variant) and method (Table III)."""

    process: str
    grouping: str
    method: str
    n_success: int
    n_runs: int
    mean_s: float | None
    std_s: float | None
    paper_mean_s: float | None
    paper_std_s: float | None

    COLUMNS = (
        Column("process", "process"),
        Column("grouping", "grouping"),
        Column("method", "method"),
        Column("n_success", "successful runs"),
        Column("n_runs", "runs"),
        Column("mean_s", "mean", "s"),
        Column("std_s", "std", "s"),
        Column("paper_mean_s", "paper mean", "s"),
        Column("paper_std_s", "paper std", "s"),
    )


@dataclass(frozen=True)
class TankRow(Row):
    """The energy tank's minimum over the runs of one variant and method (Fig. 5, (25))."""

    variant: str
    method: str
    n: int
    min_j: float
    median_j: float
    max_j: float
    runs_at_or_below_zero: int
    lowest_after_move_j: float | None

    COLUMNS = (
        Column("variant", "variant"),
        Column("method", "method"),
        Column("n", "runs"),
        Column("min_j", "lowest", "J"),
        Column("median_j", "median", "J"),
        Column("max_j", "highest", "J"),
        Column("runs_at_or_below_zero", "runs at or below 0 J"),
        Column("lowest_after_move_j", "lowest after move-to-pose", "J"),
    )


@dataclass(frozen=True)
class FailureRow(Row):
    """The failed runs of one variant, position and method that failed for one reason."""

    variant: str
    position: str
    method: str
    reason: str
    count: int
    seeds: str
    example: str

    COLUMNS = (
        Column("variant", "variant"),
        Column("position", "position"),
        Column("method", "method"),
        Column("reason", "reason"),
        Column("count", "runs"),
        Column("seeds", "seeds"),
        Column("example", "example"),
    )


@dataclass(frozen=True)
class SwitchingRow(Row):
    """When the BOs of one kind switched against their true ends, under one method."""

    method: str
    bo_kind: str
    decided_by: str
    n: int
    no_true_end: int | None
    early: int
    median_ms: float | None
    p10_ms: float | None
    p90_ms: float | None
    min_ms: float | None
    max_ms: float | None

    COLUMNS = (
        Column("method", "method"),
        Column("bo_kind", "BO"),
        Column("decided_by", "decided by"),
        Column("n", "switches"),
        Column("no_true_end", "no true end"),
        Column("early", "early"),
        Column("median_ms", "median", "ms"),
        Column("p10_ms", "p10", "ms"),
        Column("p90_ms", "p90", "ms"),
        Column("min_ms", "min", "ms", shown=False),
        Column("max_ms", "max", "ms", shown=False),
    )


@dataclass(frozen=True)
class SpeedRow(Row):
    """The control loop's real-time factor over the runs of one method (simulated over wall time)."""

    method: str
    n: int
    sim_s: float
    loop_wall_s: float
    rtf_overall: float
    rtf_min: float
    rtf_median: float
    rtf_max: float

    COLUMNS = (
        Column("method", "method"),
        Column("n", "runs"),
        Column("sim_s", "simulated", "s"),
        Column("loop_wall_s", "loop wall", "s"),
        Column("rtf_overall", "overall"),
        Column("rtf_min", "slowest run"),
        Column("rtf_median", "median"),
        Column("rtf_max", "fastest"),
    )


@dataclass(frozen=True)
class RunRow(Row):
    """One counted run (``runs.csv``)."""

    variant: str
    position: str
    method: str
    seed: int
    outcome: str
    reason: str
    duration_s: float
    completion_time_s: float | None
    tank_min_j: float | None
    tank_min_after_move_j: float | None
    rtf: float | None
    log: str
    """The log's path, relative to the report's folder where it lies inside it."""

    COLUMNS = (
        Column("variant", "variant"),
        Column("position", "position"),
        Column("method", "method"),
        Column("seed", "seed"),
        Column("outcome", "outcome"),
        Column("reason", "reason"),
        Column("duration_s", "duration", "s"),
        Column("completion_time_s", "completion time", "s"),
        Column("tank_min_j", "tank minimum", "J"),
        Column("tank_min_after_move_j", "tank minimum after move-to-pose", "J"),
        Column("rtf", "real-time factor"),
        Column("log", "log"),
    )


@dataclass(frozen=True)
class SwitchRow(Row):
    """One BO's switch in one run (``switches.csv``)."""

    variant: str
    position: str
    method: str
    seed: int
    bo_index: int
    bo_kind: str
    has_truth: bool
    switch_s: float
    true_end_s: float | None
    delay_ms: float | None

    COLUMNS = (
        Column("variant", "variant"),
        Column("position", "position"),
        Column("method", "method"),
        Column("seed", "seed"),
        Column("bo_index", "BO index"),
        Column("bo_kind", "BO"),
        Column("has_truth", "has a true end"),
        Column("switch_s", "switch", "s"),
        Column("true_end_s", "true end", "s"),
        Column("delay_ms", "switch - true end", "ms"),
    )


@dataclass(frozen=True)
class SkippedLog:
    """A log the report could not count, and why."""

    log: str
    why: str


TABLES = ("success", "recoveries", "completion", "tank", "failures", "switching", "speed", "runs", "switches")
"""The report's tables, one CSV each (its name the file's stem and the JSON key)."""


@dataclass(frozen=True)
class Report:
    """The report's tables and where they came from (``report.json`` in this order)."""

    folder: str
    code_version: str
    overrides: tuple[str, ...]
    n_runs: int
    skipped: tuple[SkippedLog, ...]
    success: tuple[SuccessRow, ...]
    recoveries: tuple[RecoveryRow, ...]
    completion: tuple[CompletionRow, ...]
    tank: tuple[TankRow, ...]
    failures: tuple[FailureRow, ...]
    switching: tuple[SwitchingRow, ...]
    speed: tuple[SpeedRow, ...]
    runs: tuple[RunRow, ...]
    switches: tuple[SwitchRow, ...]

    def tables(self) -> dict[str, tuple[Row, ...]]:
        """Every table by its name, in :data:`TABLES`' order."""
        return {name: getattr(self, name) for name in TABLES}


# --- the table functions ------------------------------------------------------------------------


def wilson(successes: int, n: int, confidence: float = WILSON_CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a success rate (scipy's binomtest; 8/10 -> 0.49-0.94, docs/design.md)."""
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def _order(values: Iterable[str], first: Iterable[str]) -> list[str]:
    """``values`` without repeats: those in ``first`` in its order, then the others sorted."""
    first = [str(v) for v in first]  # plain strings, not the vocabulary's enums
    vals = set(values)
    return [v for v in first if v in vals] + sorted(vals - set(first))


def _variants(recs: Sequence[RunRecord]) -> list[str]:
    return _order({r.process for r in recs}, PAPER_VARIANTS)


def _positions(recs: Sequence[RunRecord]) -> list[str]:
    return _order({r.position for r in recs}, EVALUATION_POSITIONS)


def _methods(recs: Sequence[RunRecord]) -> list[str]:
    return _order({r.method for r in recs}, CAMPAIGN_METHODS)


def _by_trial_group(recs: Sequence[RunRecord]) -> dict[tuple[str, str, str], list[RunRecord]]:
    """The records by (variant, position, method), in the records' order."""
    by: dict[tuple[str, str, str], list[RunRecord]] = defaultdict(list)
    for r in recs:
        by[(r.process, r.position, r.method)].append(r)
    return by


def _stats(values: list[float]) -> tuple[float | None, float | None]:
    """(mean, sample std) or None where undefined."""
    if not values:
        return None, None
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else None)


def _pct(values: list[float], q: float) -> float:
    """The ``q`` quantile, an observed value (the nearest rank)."""
    return float(np.percentile(values, 100.0 * q, method="nearest"))


def _delay_ms(s: Switch) -> float | None:
    """The switch's delay in ms, rounded to 1 ns so that float noise does not show [ms]."""
    return None if s.delay_s is None else round(1e3 * s.delay_s, 6)


def decided_by(method: str, kind: str, model: str | None) -> str:
    """What ends a BO of ``kind`` under ``method``: a Table II model, the truth, a recipe condition."""
    if method == Method.LEARNED and model:
        return f"model {model}"
    if method in (Method.ORACLE, Method.DELAYED_ORACLE) and kind in TRUE_END_FLAG:
        return "ground truth" if method == Method.ORACLE else "ground truth + hold"
    if method in (Method.LEARNED, Method.ORACLE, Method.DELAYED_ORACLE):
        return "recipe condition"
    return "position threshold" if method == Method.BASELINE else method


def _cells(recs: Sequence[RunRecord]) -> Iterator[tuple[str, str, str, list[RunRecord]]]:
    """(variant, position, method, runs) of every non-empty cell, in the report's order."""
    by = _by_trial_group(recs)
    for v in _variants(recs):
        for pos in _positions(recs):
            for m in _methods(recs):
                group = by.get((v, pos, m), [])
                if group:
                    yield v, pos, m, group


def success_table(recs: Sequence[RunRecord]) -> tuple[SuccessRow, ...]:
    """Success per variant, position and method with Wilson 95 % score intervals (Fig. 6, Fig. 7)."""
    rows = []
    for v, pos, m, group in _cells(recs):
        k, n = sum(r.success for r in group), len(group)
        lo, hi = wilson(k, n)
        rows.append(SuccessRow(v, pos, m, n, k, k / n, lo, hi, PAPER_SUCCESS.get((v, m), "")))
    return tuple(rows)


def _mean(values: Sequence[float]) -> float | None:
    return statistics.fmean(values) if values else None


def recovery_table(recs: Sequence[RunRecord]) -> tuple[RecoveryRow, ...]:
    """Strict and completed rates with Wilson 95 % intervals, recoveries per run, cycle times.

    The cycle time is the end of the last BO of completed runs; the recovery cost is the mean cycle
    time of completed runs that recovered minus that of completed runs that did not (``None``
    where either is missing).
    """
    rows = []
    for v, pos, m, group in _cells(recs):
        n = len(group)
        strict = sum(r.success for r in group)
        done = [r for r in group if r.is_completed]
        cycles = [r.cycle_time_s for r in done if r.cycle_time_s is not None]
        with_rec = [r.cycle_time_s for r in done if r.recoveries and r.cycle_time_s is not None]
        without = [r.cycle_time_s for r in done if not r.recoveries and r.cycle_time_s is not None]
        rec_mean, plain_mean = _mean(with_rec), _mean(without)
        rows.append(
            RecoveryRow(
                v,
                pos,
                m,
                n,
                strict,
                *wilson(strict, n),
                len(done),
                *wilson(len(done), n),
                sum(r.recoveries for r in group) / n,
                _mean(cycles),
                rec_mean,
                None if rec_mean is None or plain_mean is None else rec_mean - plain_mean,
            )
        )
    return tuple(rows)


def completion_table(recs: Sequence[RunRecord]) -> tuple[CompletionRow, ...]:
    """Completion time mean and sample std of the successful runs (Table III).

    One row per process family and method as Table III groups them (with the paper's numbers),
    then one per variant and method where a family holds several variants (the pegs, the screws).
    """
    variants, methods = _variants(recs), _methods(recs)
    families = _order({FAMILY.get(v, v) for v in variants}, PROCESS_ORDER)
    rows = []
    for label, members, paper in (
        *((f, [v for v in variants if FAMILY.get(v, v) == f], True) for f in families),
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
            rows.append(
                CompletionRow(
                    process=label,
                    grouping="process (Table III)" if paper else "variant",
                    method=m,
                    n_success=len(times),
                    n_runs=len(group),
                    mean_s=mean,
                    std_s=std,
                    paper_mean_s=ref[0] if ref else None,
                    paper_std_s=ref[1] if ref else None,
                )
            )
    return tuple(rows)


def tank_table(recs: Sequence[RunRecord]) -> tuple[TankRow, ...]:
    """Each run's tank minimum, summarised per variant and method (Fig. 5; E_tank(0) = 1 J, (25))."""
    rows = []
    for v in _variants(recs):
        for m in _methods(recs):
            mine = [r for r in recs if r.process == v and r.method == m]
            mins = [r.tank_min_j for r in mine if r.tank_min_j is not None]
            if mins:
                rows.append(
                    TankRow(
                        variant=v,
                        method=m,
                        n=len(mins),
                        min_j=min(mins),
                        median_j=statistics.median(mins),
                        max_j=max(mins),
                        runs_at_or_below_zero=sum(x <= 0.0 for x in mins),
                        lowest_after_move_j=min(
                            (r.tank_min_contact_j for r in mine if r.tank_min_contact_j is not None),
                            default=None,
                        ),
                    )
                )
    return tuple(rows)


def failure_table(recs: Sequence[RunRecord]) -> tuple[FailureRow, ...]:
    """The failed runs per variant, position, method and reason, with their seeds and one detail."""
    variants = _variants(recs)
    rows = []
    for (v, pos, m), group in sorted(
        _by_trial_group(recs).items(), key=lambda kv: (variants.index(kv[0][0]), kv[0][1], kv[0][2])
    ):
        reasons: dict[str, list[RunRecord]] = defaultdict(list)
        for r in group:
            if not r.success:
                reasons[r.reason].append(r)
        for reason, rs in sorted(reasons.items()):
            seeds = " ".join(str(r.seed) for r in sorted(rs, key=lambda r: r.seed))
            rows.append(FailureRow(v, pos, m, reason, len(rs), seeds, rs[0].detail))
    return tuple(rows)


def switching_table(recs: Sequence[RunRecord]) -> tuple[SwitchingRow, ...]:
    """When each BO kind switched against its true end, per method (learned: the detector's fire)."""
    methods = _methods(recs)
    keys = sorted(
        {(r.method, s.kind, s.model) for r in recs for s in r.switches},
        key=lambda k: (methods.index(k[0]), BO_KINDS.index(k[1]) if k[1] in BO_KINDS else 99),
    )
    rows = []
    for m, kind, model in keys:
        sw = [s for r in recs if r.method == m for s in r.switches if s.kind == kind]
        delays = [d for d in map(_delay_ms, sw) if d is not None]
        rows.append(
            SwitchingRow(
                method=m,
                bo_kind=kind,
                decided_by=decided_by(m, kind, model),
                n=len(sw),
                no_true_end=sum(s.true_end_s is None for s in sw) if kind in TRUE_END_FLAG else None,
                early=sum(d < 0 for d in delays),
                median_ms=statistics.median(delays) if delays else None,
                p10_ms=_pct(delays, 0.1) if delays else None,
                p90_ms=_pct(delays, 0.9) if delays else None,
                min_ms=min(delays) if delays else None,
                max_ms=max(delays) if delays else None,
            )
        )
    return tuple(rows)


def speed_table(recs: Sequence[RunRecord]) -> tuple[SpeedRow, ...]:
    """The control loop's real-time factor per method: overall (summed times) and per run."""
    rows = []
    for m in _methods(recs):
        rs = [r for r in recs if r.method == m and r.rtf is not None]
        if rs:
            rtfs = [r.rtf for r in rs if r.rtf is not None]
            rows.append(
                SpeedRow(
                    method=m,
                    n=len(rs),
                    sim_s=sum(r.duration_s for r in rs),
                    loop_wall_s=sum(r.loop_wall_s or 0.0 for r in rs),
                    rtf_overall=sum(r.duration_s for r in rs) / sum(r.loop_wall_s or 0.0 for r in rs),
                    rtf_min=min(rtfs),
                    rtf_median=statistics.median(rtfs),
                    rtf_max=max(rtfs),
                )
            )
    return tuple(rows)


def run_table(recs: Sequence[RunRecord], folder: Path) -> tuple[RunRow, ...]:
    """Every counted run by variant, position, method and seed; logs relative to ``folder``."""
    variants, methods = _variants(recs), _methods(recs)
    return tuple(
        RunRow(
            variant=r.process,
            position=r.position,
            method=r.method,
            seed=r.seed,
            outcome=r.outcome,
            reason=r.reason,
            duration_s=r.duration_s,
            completion_time_s=r.completion_time_s,
            tank_min_j=r.tank_min_j,
            tank_min_after_move_j=r.tank_min_contact_j,
            rtf=r.rtf,
            log=str(Path(r.path).relative_to(folder)) if Path(r.path).is_relative_to(folder) else r.path,
        )
        for r in sorted(
            recs, key=lambda r: (variants.index(r.process), r.position, methods.index(r.method), r.seed)
        )
    )


def switch_table(recs: Sequence[RunRecord]) -> tuple[SwitchRow, ...]:
    """Every BO switch of every run, in the records' order."""
    return tuple(
        SwitchRow(
            variant=r.process,
            position=r.position,
            method=r.method,
            seed=r.seed,
            bo_index=s.index,
            bo_kind=s.kind,
            has_truth=s.has_truth,
            switch_s=s.switch_s,
            true_end_s=s.true_end_s,
            delay_ms=_delay_ms(s),
        )
        for r in recs
        for s in r.switches
    )
