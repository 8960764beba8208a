"""Recording training data (paper Sec. III.A): successful delayed-oracle runs at training positions.

Attempt i of a variant runs at training position ``i mod n`` with seed ``start + i``. ``start``
is the variant's own seed block (:func:`seed_block`), so two variants never meet the same world,
and no recording seed is an evaluation (1-10) or tuning (101-105) seed (:func:`check_seed_start`).
The switch is the delayed oracle: every BO keeps running for a random 0.1-0.6 s hold after its
true end, and the log records the true end (``true_end`` events) beside the switching events.

What a variant keeps is the first N successful attempts in attempt order: it depends on the
seeds alone, not on how many workers ran them or in which order they finished. The attempts of
all variants run on the campaign's worker pool (:mod:`blendctl.experiments.backends`); at most as
many run as could still be needed (:func:`next_attempts`), and a variant is done once no
undecided attempt comes before its N-th success (:func:`recorded`). After
``MAX_ATTEMPTS_FACTOR * N`` attempts with fewer successes it gives up.

Workers hand each log back as bytes; only this process writes the folders, every file
atomically (:func:`blendctl.files.write_atomic`):

    OUT/VARIANT/POS-sSEED.mcap           a success
    OUT/VARIANT/failed/POS-sSEED.mcap    a failure's log; then its note in OUT/VARIANT/failed.jsonl
    OUT/VARIANT/.partial/                scratch of those writes, emptied at every start
    OUT/VARIANT/.lock                    an OS file lock, held while a record writes the folder

Disturbed recordings (``disturbed=True``, ``blendctl record --disturbed``) teach the detectors
what is not their event: attempt i is pushed (i even) or bumped (i odd), with seeds from
:data:`DISTURBED_SEED_OFFSET` into the variant's block (:func:`disturbed_recipes`). They go to
the same folders, told apart by their seeds and their logs' ``disturbance`` events.

So an interrupted ``record`` (Ctrl-C, a killed process) run again keeps the finished runs, skips
the noted failures, redoes the rest and counts nothing twice; a second ``record`` on the same
folder stops with a clear error instead of racing.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import zlib
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.experiments.backends import open_backend
from blendctl.experiments.locks import folder_lock
from blendctl.experiments.tasks import RunOutput, RunTask
from blendctl.files import inside, parse_json, read_limited, write_atomic
from blendctl.recipe.overrides import apply_overrides
from blendctl.vocabulary import (
    EVALUATION_SEEDS,
    RECORD_DERIVED_BLOCKS_START,
    RECORD_METHOD,
    RECORD_SEED_BLOCKS,
    SEED_BLOCK_SIZE,
    TUNING_SEEDS,
)

MAX_ATTEMPTS_FACTOR = 3
"""Give up on a variant after this many attempts per requested success."""
MAX_RUNS = 40
"""Most successes one record asks for per variant (the trainer uses at most 40 runs per model);
``MAX_ATTEMPTS_FACTOR * MAX_RUNS`` attempts fit one seed block (``SEED_BLOCK_SIZE``)."""
FAILED_DIR = "failed"
FAILED_LOG = "failed.jsonl"

MAX_FAILURES_BYTES = 64 << 20
"""Largest noted-failures file read [bytes]: one line of ~200 bytes per failed attempt."""
PARTIAL_DIR = ".partial"

DISTURBED_SEED_OFFSET = 500
"""A disturbed recording's seeds start this far into the variant's block (``seed_block``): the
undisturbed ones use its first ``MAX_ATTEMPTS_FACTOR * MAX_RUNS`` (120), so the two never share a
world."""

PUSHED_KINDS = ("establish_contact", "find_socket", "find_hole", "find_screw", "insert", "plug", "screw")
"""BO kinds a disturbed recording pushes during: every BO a detector decides, and the screw's
search (a push there reaches the screw-driving detector's first windows)."""
BUMPED_KINDS = ("find_socket", "find_hole", "find_screw", "insert", "plug", "screw")
"""BO kinds it bumps the fixture during: the searches and the insertions, as the scenarios do
(a bump before contact only moves where the tool lands)."""
PUSH = "{kind: push, during: %s, after_s: [0.1, 1.5], force_n: [10, 30], duration_s: [0.1, 0.3]}"
"""One push: the ranges of the push scenarios (``blendctl.experiments.scenarios``)."""
BUMP = "{kind: fixture_shift, during: %s, after_s: [0.1, 1.5], distance_m: [0.001, 0.002]}"
"""One bump: the 1-2 mm of the shift scenarios."""


def disturbed_recipes(recipe: rc.Recipe, text: str, source: str) -> tuple[str, ...]:
    """The recipe texts of a disturbed recording: ``(pushed, bumped)``, or ``(pushed,)`` for a
    process without a search or an insertion (touch).

    Pushed: one push (:data:`PUSH`) during each BO of a :data:`PUSHED_KINDS` kind; bumped: one
    fixture shift (:data:`BUMP`) during each BO of a :data:`BUMPED_KINDS` kind, all drawn from
    the trial's seed like any declared disturbance.

    Raises:
        BlendctlError: the recipe has no BO to push during.
    """
    out = []
    for kinds, template in ((PUSHED_KINDS, PUSH), (BUMPED_KINDS, BUMP)):
        labels = [bo.label for bo in recipe.bos if bo.kind in kinds]
        if labels:
            listed = ", ".join(template % label for label in labels)
            out.append(apply_overrides(text, [f"simulation.disturbances=[{listed}]"], source)[1])
    if not out:
        raise BlendctlError(f"{recipe.name}: no BO of the kinds {', '.join(PUSHED_KINDS)} to disturb")
    return tuple(out)


def seed_block(name: str) -> int:
    """First recording seed of the process ``name``: its own block of ``SEED_BLOCK_SIZE`` seeds.

    A shipped process has its block in :data:`~blendctl.vocabulary.RECORD_SEED_BLOCKS`; another
    recipe's block is derived from its name, the same on every machine and run (``crc32``; two
    such names share a block with a chance of 1 in 1000), from
    :data:`~blendctl.vocabulary.RECORD_DERIVED_BLOCKS_START` on.
    """
    if name in RECORD_SEED_BLOCKS:
        return RECORD_SEED_BLOCKS[name]
    return RECORD_DERIVED_BLOCKS_START + SEED_BLOCK_SIZE * (zlib.crc32(name.encode("utf-8")) % 1000)


def check_seed_start(start: int, runs: int) -> None:
    """Refuse a first seed whose attempts could reach an evaluation or tuning seed.

    Raises:
        BlendctlError: A negative start, or one whose ``MAX_ATTEMPTS_FACTOR * runs`` seeds meet
            :data:`EVALUATION_SEEDS` or :data:`TUNING_SEEDS`.
    """
    if start < 0:
        raise BlendctlError(f"--seed-start must be >= 0, got {start}")
    seeds = range(start, start + MAX_ATTEMPTS_FACTOR * runs)
    for reserved, what in ((EVALUATION_SEEDS, "evaluation"), (TUNING_SEEDS, "baseline tuning")):
        if seeds.start < reserved.stop and reserved.start < seeds.stop:
            raise BlendctlError(
                f"--seed-start {start}: --runs {runs} may use seeds {seeds.start}-{seeds.stop - 1} "
                f"(up to {MAX_ATTEMPTS_FACTOR} attempts per run), which meet the {what} seeds "
                f"{reserved.start}-{reserved.stop - 1}; training data must never come from those worlds. "
                f"Give a start of {TUNING_SEEDS.stop} or more, or none (each variant's own block)"
            )


def next_attempts(outcomes: Mapping[int, bool], running: Collection[int], runs: int, limit: int) -> list[int]:
    """Attempts to start now: the undecided ones, not yet running, that could still be needed.

    Walking the attempts in order, each success and each undecided attempt could be one of the
    first ``runs`` successes; once they add up to ``runs``, no later attempt can be. So at most
    what is still needed runs at once, and no attempt runs that the first ``runs`` successes in
    attempt order would not reach.

    Args:
        outcomes: Success (``True``) or failure of each decided attempt, by attempt index.
        running: Attempts started and not yet decided.
        runs: Successes wanted.
        limit: Attempts allowed (indices ``0 .. limit - 1``).
    """
    wanted: list[int] = []
    could = 0
    for i in range(limit):
        if could >= runs:
            break
        outcome = outcomes.get(i)
        if outcome is False:
            continue
        could += 1
        if outcome is None and i not in running:
            wanted.append(i)
    return wanted


def recorded(outcomes: Mapping[int, bool], runs: int, limit: int) -> list[int] | None:
    """The first ``runs`` successful attempts in attempt order, once they are settled.

    Returns:
        ``None`` while an undecided attempt comes before the ``runs``-th success (go on); else
        the successes' indices, fewer than ``runs`` when all ``limit`` attempts are decided (give up).
    """
    chosen: list[int] = []
    for i in range(limit):
        outcome = outcomes.get(i)
        if outcome is None:
            return None
        if outcome:
            chosen.append(i)
            if len(chosen) == runs:
                break
    return chosen


@dataclass(frozen=True)
class RecordState:
    """Where one variant's recording stands (for a progress display)."""

    variant: str
    target: int
    """Successes wanted."""
    successes: int
    attempts: int
    """Attempts decided (successes and failures), earlier invocations' included."""
    failed: int
    kept: int
    """Attempts an earlier invocation decided (found in the folder)."""


RecordProgress = Callable[[RecordState, str], None]
"""Called at the start and after each attempt with the variant's state and a line about it."""


@dataclass(frozen=True)
class RecordSummary:
    """What one variant's recording left in its folder."""

    variant: str
    successes: int
    attempts: int
    """Attempts up to the last recorded success (successes + failed), or all allowed on giving up."""
    failed: int
    kept: int
    """Of these attempts, how many an earlier invocation decided."""
    seed_start: int
    folder: Path


class _Variant:
    """One variant's recording: its attempts, their outcomes (from the folder and from the pool)."""

    def __init__(
        self, recipe: rc.Recipe, texts: tuple[str, ...], source: str, runs: int, start: int, out: Path
    ) -> None:
        self.name = recipe.name
        self.positions = list(recipe.positions.training)
        if not self.positions:
            raise BlendctlError(f"{recipe.name}: the recipe has no training positions to record at")
        self.texts, self.source = texts, source
        """Attempt i runs the recipe ``texts[i % len(texts)]``."""
        self.runs, self.start, self.limit = runs, start, MAX_ATTEMPTS_FACTOR * runs
        self.folder = inside(out, out / recipe.name, "--out")  # a safe file name: proven here
        self.outcomes: dict[int, bool] = {}
        self.failures: dict[tuple[str, int], dict[str, Any]] = {}
        """The noted failures (``failed.jsonl``) by (position, seed)."""
        self.kept: set[int] = set()
        self.running: set[int] = set()

    def position(self, i: int) -> str:
        return self.positions[i % len(self.positions)]

    def file_name(self, i: int) -> str:
        return f"{self.position(i)}-s{self.start + i}.mcap"

    def load(self) -> None:
        """Read what earlier invocations left: successes, noted failures; drop half-written files."""
        partial = self.folder / PARTIAL_DIR
        for stale in partial.iterdir():  # left by an interrupted record
            stale.unlink()
        self.failures = _read_failures(self.folder / FAILED_LOG)
        for i in range(self.limit):
            if (self.folder / self.file_name(i)).exists():
                self.outcomes[i] = True
            elif (self.position(i), self.start + i) in self.failures:
                self.outcomes[i] = False
        self.kept = set(self.outcomes)

    def wanted(self) -> list[int]:
        return next_attempts(self.outcomes, self.running, self.runs, self.limit)

    def task(self, i: int) -> RunTask:
        self.running.add(i)
        return RunTask(
            self.name,
            self.position(i),
            RECORD_METHOD,
            self.start + i,
            self.texts[i % len(self.texts)],
            self.source,
            None,
        )

    def finish(self, task: RunTask, outcome: RunOutput | BaseException) -> str:
        """Store one finished attempt in the folder; return a line about it.

        Raises:
            KeyboardInterrupt: The worker's run was stopped by Ctrl-C.
            BlendctlError: The run raised (not a failure of the process: nothing is noted).
        """
        i = task.seed - self.start
        self.running.discard(i)
        where = f"{task.position} seed {task.seed}"
        if isinstance(outcome, KeyboardInterrupt):
            raise KeyboardInterrupt
        if isinstance(outcome, BaseException):
            what = (
                str(outcome) if isinstance(outcome, BlendctlError) else f"{type(outcome).__name__}: {outcome}"
            )
            raise BlendctlError(f"{self.name} {where}: the run raised ({what}); run the same command again")
        result = outcome.result
        name = self.file_name(i)
        partial = self.folder / PARTIAL_DIR
        if result["success"]:
            if sum(ok for j, ok in self.outcomes.items() if j < i) >= self.runs:
                return f"{where}: success after the first {self.runs}, not kept"  # see next_attempts
            write_atomic(self.folder / name, outcome.log_bytes, partial)
            self.outcomes[i] = True
            return f"{where}: success"
        write_atomic(self.folder / FAILED_DIR / name, outcome.log_bytes, partial)  # the log first,
        entry = {"seed": task.seed, "position": task.position, "reason": result["reason"]}
        self.failures[(task.position, task.seed)] = {**entry, "detail": result["detail"]}
        notes = "".join(json.dumps(e) + "\n" for e in self.failures.values())
        write_atomic(self.folder / FAILED_LOG, notes.encode("utf-8"), partial)  # then its note
        self.outcomes[i] = False
        return f"{where}: {result['reason']}"

    def state(self) -> RecordState:
        successes = min(self.runs, sum(self.outcomes.values()))
        failed = sum(not ok for ok in self.outcomes.values())
        return RecordState(self.name, self.runs, successes, successes + failed, failed, len(self.kept))

    def summary(self) -> RecordSummary:
        chosen = recorded(self.outcomes, self.runs, self.limit) or []
        attempts = chosen[-1] + 1 if len(chosen) == self.runs else self.limit
        failed = sum(self.outcomes.get(j) is False for j in range(attempts))
        kept = len(self.kept & set(range(attempts)))
        return RecordSummary(self.name, len(chosen), attempts, failed, kept, self.start, self.folder)


def _read_failures(path: Path) -> dict[tuple[str, int], dict[str, Any]]:
    """The noted failures by (position, seed), each once; a line that is no note is passed over.

    The file is always rewritten whole (atomically), so it holds no cut line of its own; an
    older record appended to it and may have left one.
    """
    noted: dict[tuple[str, int], dict[str, Any]] = {}
    if not path.exists():
        return noted
    try:
        text = read_limited(path, MAX_FAILURES_BYTES).decode("utf-8", "replace")
    except OSError as exc:
        raise BlendctlError(f"{path}: cannot read the noted failures ({exc.strerror or exc})") from None
    for line in text.splitlines():
        try:
            entry = parse_json(line)
            noted.setdefault((str(entry["position"]), int(entry["seed"])), entry)
        except (ValueError, KeyError, TypeError):
            continue
    return noted


def _plan(
    variants: Sequence[str], runs: int, out: Path, seed_start: int | None, disturbed: bool = False
) -> list[_Variant]:
    if not 1 <= runs <= MAX_RUNS:
        raise BlendctlError(f"--runs must be 1-{MAX_RUNS}, got {runs}")
    if not variants:
        raise BlendctlError("name at least one variant to record")
    if seed_start is not None:
        check_seed_start(seed_start, runs)
    plans: list[_Variant] = []
    for variant in variants:
        path = rc.resolve_process(variant)
        recipe = rc.load_recipe(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise BlendctlError(f"{path}: cannot read the recipe ({exc.strerror or exc})") from None
        start = seed_block(recipe.name) if seed_start is None else seed_start
        texts: tuple[str, ...] = (text,)
        if disturbed:
            start += DISTURBED_SEED_OFFSET if seed_start is None else 0
            texts = disturbed_recipes(recipe, text, path.name)
        check_seed_start(start, runs)
        plans.append(_Variant(recipe, texts, str(path), runs, start, out))
    names = [p.name for p in plans]
    if len(set(names)) != len(names):
        raise BlendctlError(f"{', '.join(variants)} names a process (recipe name) twice; give each once")
    return plans


def record_variants(
    variants: Sequence[str],
    runs: int,
    out: Path,
    workers: int,
    seed_start: int | None = None,
    progress: RecordProgress | None = None,
    disturbed: bool = False,
) -> list[RecordSummary]:
    """Record ``runs`` successful delayed-oracle runs of each variant under ``out/<name>/``.

    Args:
        variants: Process names (shipped recipes) or recipe files.
        runs: Successes wanted per variant.
        out: Folder of the variants' folders (created).
        workers: Worker processes of the local pool, shared by all variants.
        seed_start: First seed of every variant (``None``: each its own :func:`seed_block`, plus
            :data:`DISTURBED_SEED_OFFSET` when disturbed).
        progress: Called at the start and after each attempt.
        disturbed: Push or bump every attempt (:func:`disturbed_recipes`).

    Raises:
        BlendctlError: A bad variant, seed start or run count, no training positions, another
            record writing a folder, a run that raised, or a variant that gave up (too many failures).
        KeyboardInterrupt: Ctrl-C; finished runs are kept, running ones are stopped.
    """
    if workers < 1:
        raise BlendctlError(f"--workers must be at least 1, got {workers}")
    plans = _plan(variants, runs, out, seed_start, disturbed)
    for p in plans:
        try:
            (p.folder / PARTIAL_DIR).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BlendctlError(f"--out {out}: cannot create {p.folder} ({exc.strerror})") from None
    by_name = {p.name: p for p in plans}
    with contextlib.ExitStack() as locks:
        for p in plans:
            locks.enter_context(folder_lock(p.folder, "blendctl record"))
        for p in plans:
            p.load()
            if progress is not None:
                progress(p.state(), f"seeds from {p.start}, {len(p.kept)} attempts kept")

        def feed() -> list[RunTask]:
            free = workers - sum(len(p.running) for p in plans)
            wanted = [[(p, i) for i in p.wanted()] for p in plans]
            picks = [x for row in itertools.zip_longest(*wanted) for x in row if x is not None]
            return [p.task(i) for p, i in picks[: max(free, 0)]]

        if any(p.wanted() for p in plans):
            with (
                open_backend("local", workers, None) as engine,
                contextlib.closing(engine.stream(feed)) as finished,
            ):
                for task, outcome in finished:
                    p = by_name[task.variant]
                    line = p.finish(task, outcome)
                    if progress is not None:
                        progress(p.state(), line)
        summaries = [p.summary() for p in plans]
    short = [s for s in summaries if s.successes < runs]
    if short:
        raise BlendctlError(
            "\n".join(
                f"{s.variant}: only {s.successes} successful runs in {s.attempts} attempts (seeds "
                f"{s.seed_start}-{s.seed_start + s.attempts - 1}); see {s.folder / FAILED_LOG}"
                for s in short
            )
        )
    return summaries
