"""Collecting the runs a report counts: every log under a folder read into a :class:`RunRecord`.

:func:`collect` reads every run log under a folder (:func:`~blendctl.timeline.find_logs`:
metadata and events; the result files a campaign writes beside them are not read), and skips and
names what cannot count (unreadable or truncated logs, interrupted runs, other code versions or
overrides, duplicates). Runs of different learned models (by the files' SHA-256 in the logs'
provenance) are refused: no report pools them. Each BO's switch and true end come from the one
reader of a log's BO timeline, :func:`~blendctl.timeline.bo_timeline`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from blendctl.errors import BlendctlError
from blendctl.experiments.report_tables import RunRecord, Switch
from blendctl.files import parse_json
from blendctl.provenance import model_hashes
from blendctl.runlog import RunLog, read_run
from blendctl.timeline import bo_timeline, find_logs, process_end_s
from blendctl.vocabulary import MODEL_FOR_KIND, TRUE_END_FLAG, Outcome


class ReportError(BlendctlError):
    """Nothing usable to report on (no logs, or every log skipped), or runs that must not be pooled."""


SHORT_HASH_CHARS = 12
"""Hex digits of a model file's SHA-256 shown in the refusal to pool different models."""


@dataclass
class Collection:
    """The runs a report counts, and what it skipped and why."""

    folder: Path
    records: list[RunRecord]
    skipped: list[tuple[str, str]]
    """(log path, why it does not count)."""
    code_version: str
    overrides: tuple[str, ...]


def read_record(path: Path) -> RunRecord:
    """Read one log into a :class:`RunRecord`; raise :class:`BlendctlError` saying why it cannot count."""
    return _read(path)[0]


def _read(path: Path) -> tuple[RunRecord, dict[str, str]]:
    """:func:`read_record`, and the SHA-256 per model file name the run loaded (none: not learned)."""
    run = read_run(path)  # LogError for unreadable, truncated, corrupt or foreign files
    meta, outcome = run.metadata, run.outcome
    if outcome is None:
        raise BlendctlError("the log has no outcome event")
    if outcome["kind"] == Outcome.INTERRUPTED:
        raise BlendctlError("the run was interrupted (Ctrl-C or a stopped campaign); run the campaign again")
    missing = [k for k in ("process", "position", "method", "seed", "recipe_yaml") if k not in meta]
    if missing:
        raise BlendctlError(f"not a blendctl trial log (metadata lacks {', '.join(missing)})")
    timeline = bo_timeline(run)  # LogError: no valid recipe, an event without a time
    try:
        seed = int(meta["seed"])
        overrides = tuple(parse_json(meta.get("overrides", "[]")))
        models = model_hashes(meta)
    except (ValueError, TypeError) as exc:
        raise BlendctlError(f"unreadable metadata ({exc})") from None
    # one switch per BO the policy ended: BOs end in their order, so this is the events' order too
    switches = tuple(
        Switch(
            bo.index, bo.kind, MODEL_FOR_KIND.get(bo.kind), bo.end_s, bo.true_end_s, bo.kind in TRUE_END_FLAG
        )
        for bo in timeline
        if bo.end_s is not None
    )
    first_end_s = timeline[0].end_s if timeline else None

    def num(key: str) -> float | None:
        value = outcome.get(key)
        return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None

    record = RunRecord(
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
        completion_time_s=process_end_s(run) if outcome["kind"] == Outcome.SUCCESS else None,
        tank_min_j=num("tank_min_j"),
        tank_min_contact_j=_tank_min_from(run, first_end_s),
        loop_wall_s=num("loop_wall_s"),
        switches=switches,
        completed=bool(outcome["completed"]) if "completed" in outcome else None,
        recoveries=int(outcome.get("recoveries", 0)),
        cycle_time_s=process_end_s(run)
        if outcome.get("completed", outcome["kind"] == Outcome.SUCCESS)
        else None,
    )
    return record, models


def _tank_min_from(run: RunLog, t0_s: float | None) -> float | None:
    """Lowest tank energy logged from ``t0_s`` (the first BO's end) on, ``None`` without it [J]."""
    tank = run.fields.get("tank")  # (n, 1) [J]
    if t0_s is None or tank is None:
        return None
    later = tank[run.t_s >= t0_s, 0]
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
    paths = find_logs(folder)
    if not paths:
        raise ReportError(f"{folder}: no *.mcap run logs here; run `blendctl campaign --out {folder}` first")
    good: list[RunRecord] = []
    models: dict[str, dict[str, str]] = {}
    skipped: list[tuple[str, str]] = []
    for i, p in enumerate(paths):
        try:
            record, hashes = _read(p)
            good.append(record)
            models[record.path] = hashes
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
    _refuse_mixed_models(folder, [(r.path, models[r.path]) for r in records.values()])
    return Collection(folder, list(records.values()), skipped, version, overrides)


def _refuse_mixed_models(folder: Path, runs: list[tuple[str, dict[str, str]]]) -> None:
    """Refuse runs whose model files of one name differ (by SHA-256), as code versions may not mix.

    Args:
        runs: Per counted log, its SHA-256 per model file name (empty: not a learned run).

    Raises:
        ReportError: A model file name has two or more hashes (each named with a log that has it).
    """
    logs: dict[str, dict[str, list[str]]] = {}  # file name -> sha256 -> logs
    for path, hashes in runs:
        for name, sha in hashes.items():
            logs.setdefault(name, {}).setdefault(sha, []).append(path)
    mixed = {name: by_sha for name, by_sha in sorted(logs.items()) if len(by_sha) > 1}
    if not mixed:
        return
    lines = [f"{folder}: the learned runs used different models; a report pools runs of one set of models:"]
    for name, by_sha in mixed.items():
        for sha, paths in sorted(by_sha.items(), key=lambda kv: -len(kv[1])):
            lines.append(f"  {name} sha256 {sha[:SHORT_HASH_CHARS]} in {len(paths)} logs, e.g. {paths[0]}")
    lines.append("report each set of models from its own folder")
    raise ReportError("\n".join(lines))


def _nothing(folder: Path, skipped: list[tuple[str, str]]) -> str:
    lines = [f"{folder}: none of the {len(skipped)} logs can be counted:"]
    lines += [f"  {p}: {why}" for p, why in skipped[:20]]
    if len(skipped) > 20:
        lines.append(f"  ... and {len(skipped) - 20} more")
    return "\n".join(lines)
