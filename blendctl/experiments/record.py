"""Recording training data (paper Sec. III.A): successful delayed-oracle runs at training positions.

Attempt i of a variant runs at training position ``i mod n`` with seed ``seed_start + i`` (seeds
>= 1000 by default: disjoint from the evaluation seeds 1-10 and the baseline's tuning seeds
101-105). The switch is the delayed oracle: every BO keeps running for a random 0.1-0.6 s hold
after its true end, and the log records the true end (``true_end`` events) beside the switching
events. Only successes count towards the target.

Crash safety: a run is written under ``OUT/VARIANT/.partial/`` and moved to ``OUT/VARIANT/`` by
``os.replace`` only once it succeeded; a failed attempt is noted in ``OUT/VARIANT/failed.jsonl``
(its log moved to ``failed/``). An interrupted ``record`` run again skips what is there (the
finished files and the noted failures), removes half-written partials and goes on. A variant's
folder is locked while it records (``.lock``, an OS file lock released when the process ends),
so a second ``record`` on the same folder stops with a clear error instead of racing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.executor import run_trial
from blendctl.experiments.locks import folder_lock

METHOD = "delayed_oracle"
SEED_START = 1000
"""First recording seed: disjoint from evaluation (1-10) and baseline tuning (101-105) seeds."""
MAX_ATTEMPTS_FACTOR = 3
"""Give up on a variant after this many attempts per requested success."""

RecordProgress = Callable[[str, int, int, str], None]
"""Called after each attempt with (variant, successes, attempts, what happened)."""


@dataclass(frozen=True)
class RecordSummary:
    """What one variant's recording left in its folder."""

    variant: str
    successes: int
    attempts: int
    failed: int
    folder: Path


def _attempt(recipe: rc.Recipe, i: int, seed_start: int) -> tuple[str, int]:
    names = list(recipe.positions.training)
    if not names:
        raise BlendctlError(f"{recipe.name}: the recipe has no training positions to record at")
    return names[i % len(names)], seed_start + i


def record_variant(
    recipe: rc.Recipe,
    recipe_text: str,
    runs: int,
    out: Path,
    seed_start: int = SEED_START,
    progress: RecordProgress | None = None,
) -> RecordSummary:
    """Record ``runs`` successful delayed-oracle runs of ``recipe`` under ``out/<name>/``.

    Raises:
        BlendctlError: No training positions, too many failed attempts, or another record is
            writing the same folder.
    """
    folder = out / recipe.name
    (folder / ".partial").mkdir(parents=True, exist_ok=True)
    with folder_lock(folder, "blendctl record"):
        return _record(recipe, recipe_text, runs, folder, seed_start, progress)


def _record(
    recipe: rc.Recipe,
    recipe_text: str,
    runs: int,
    folder: Path,
    seed_start: int,
    progress: RecordProgress | None,
) -> RecordSummary:
    partial = folder / ".partial"
    failed_dir = folder / "failed"
    for stale in partial.glob("*.mcap"):  # half-written by an interrupted record
        stale.unlink()
    failed_log = folder / "failed.jsonl"
    failed: set[int] = set()
    if failed_log.exists():
        for line in failed_log.read_text(encoding="utf-8").splitlines():
            try:
                failed.add(int(json.loads(line)["seed"]))
            except (ValueError, KeyError, TypeError):
                continue  # a line cut by a crash
    done = 0
    i = 0
    limit = MAX_ATTEMPTS_FACTOR * runs
    while done < runs:
        if i >= limit:
            raise BlendctlError(
                f"{recipe.name}: only {done} successful runs in {i} attempts (seeds {seed_start}-"
                f"{seed_start + i - 1}); see {failed_log}"
            )
        position, seed = _attempt(recipe, i, seed_start)
        name = f"{position}-s{seed}.mcap"
        final = folder / name
        i += 1
        if final.exists():
            done += 1
            continue
        if seed in failed:
            continue
        result = run_trial(recipe, recipe_text, position, METHOD, seed, partial / name)
        if result.success:
            os.replace(partial / name, final)
            done += 1
            what = f"{position} seed {seed}: success"
        else:
            failed_dir.mkdir(exist_ok=True)
            os.replace(partial / name, failed_dir / name)
            with failed_log.open("a", encoding="utf-8") as f:
                entry = {"seed": seed, "position": position, "reason": result.reason, "detail": result.detail}
                f.write(json.dumps(entry) + "\n")
            failed.add(seed)
            what = f"{position} seed {seed}: {result.reason}"
        if progress is not None:
            progress(recipe.name, done, i, what)
    return RecordSummary(recipe.name, done, i, len(failed), folder)
