"""Training windows for the BiLSTM detectors (Sec. III.A), from labelled run logs.

A labelled run is an MCAP log plus its labels file (``<log>.labels.json``, written by
``blendctl label``). For a model, each of its BO segments gives windows of :data:`WINDOW`
consecutive PQM vectors ending inside the segment; a window is labelled 1 when its last
sample is at or after the segment's *labelled* end, else 0. The labels come from the signals,
never from the simulator's truth (a real robot's logs have none); the logs' ``true_end`` events
are read only to measure the detector afterwards (:mod:`blendctl.memory.train`).

Windows reach back before the segment start (into the previous BO), as the online detector
keeps a continuous PQM history; before the first sample of a run the history is the first
sample repeated.

Which windows teach the event (decided here, counted per kind in every sidecar):

* Only windows the online detector sees: those ending once the BO is current (its blend in
  over, ``Segment.current``). Windows ending during the blend in are left out; they were
  most of the positives of a search done on arrival, and the detector never judges them.
* A segment done on arrival (labelled ``on_arrival``: the tool slid into the mouth or hole
  while contact was made) has no event inside it. What it teaches is the state the loop then
  meets: the tool already in the mouth, below the surface by the drop, held by the walls; its
  windows from ``current`` on are positives, counted apart (``positive_on_arrival``), so that
  the detector ends such a BO at once instead of searching on until the timeout. That state is
  only told apart from a tool pressed on the flat by its depth below the believed goal, which
  the goal's own tolerance blurs (:func:`augment_goal`): a segment whose tip is not deeper than
  twice that tolerance (2 mm here) when the BO becomes current teaches nothing a robot could
  rely on and is left out (counted as ``left_out_on_arrival_shallow``); online such a BO searches
  on until the tool drops the rest of the way.
* Hard negatives, oversampled (``Sampling.n_hard``): windows before the label in which the tool
  is pressed and still (tip speed below :data:`STILL_SPEED_M_S` over the window's last
  :data:`STILL_SPAN_S`, |f_ext| above :data:`PRESSED_N`) -- pressed on the flat beside the
  mouth, bridging it, stuck -- and windows within ``near_s`` before the label -- on the
  chamfer edge, about to drop. These are the windows a detector that learned a place, not an
  event, fires on.
* In a disturbed run (recorded with pushes or fixture shifts, ``blendctl record --disturbed``),
  the windows ending while a disturbance acts or within the model's :func:`aftermath_s` after it
  (the tool thrown off and coming to rest), before the label and not within
  ``near_s`` of it, are hard negatives too (``hard_negative_disturbed``, half of the segment's
  hard negatives): a push is not the event of any detector. A segment disturbed *before* its
  label plus ``near_s`` teaches negatives only (windows ending more than ``near_s`` before the
  label; counted as ``disturbed_negatives_only``): its label is the least sure one, because a
  push can leave the tool where the signals changed for good (pushed off the lead-in, 2.5 s
  before the plug found the socket, in the first labelling of the recorded runs), and a window
  taught "found" there is exactly the fire a push must not cause. Its events are taught by the
  undisturbed runs; a segment disturbed only after its event teaches both, as any other.

Sampling: the budget is a few thousand window passes per model (each costs
:data:`blendctl.memory.train.SECONDS_PER_WINDOW_PASS`), so windows are drawn per segment on a
stride grid with random jitter -- ``n_far`` over the whole
segment, ``n_near`` more within ``near_s`` of the label, where the decision is made, and
``n_hard`` from the hard negatives.

Runs: successful runs at training positions only (never A or B, never an evaluation seed
1-10), at most :data:`MAX_RUNS_PER_MODEL` undisturbed runs per model (paper: "below 40") and as
many disturbed ones beside them, each set spread over processes and positions, and beside those
every disturbed attempt the recorder noted as failed in a BO with a model (its timeout or no
progress: the push knocked the peg out of the hole, threw the plug off the lead-in). Such a run
teaches only that BO, labelled ``no_event``: all its windows are negatives, the tool pressed
where the push left it for seconds, the state a detector that fires on "pressed and still"
meets after a push and no successful run holds. The validation
leaves one training position out at a time
(:mod:`blendctl.memory.train`), so it always splits by run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blendctl.errors import BlendctlError, LogError
from blendctl.files import read_json
from blendctl.memory.label import FAILED_BO_REASONS, NO_EVENT, ON_ARRIVAL, BOLabel, labels_path
from blendctl.memory.label import read_labels as read_label_file
from blendctl.recipe import Recipe
from blendctl.runlog import RunLog, read_run
from blendctl.timeline import BOSpan, bo_timeline, disturbance_spans, find_logs, run_dt_s, run_recipe
from blendctl.vocabulary import (
    EVALUATION_POSITIONS,
    EVALUATION_SEEDS,
    INPUT_SIZE,
    MODEL_NAMES,
    PQM_NAMES,
    WINDOW,
    Outcome,
)

AFTERMATH_S: dict[str, float] = {"find_socket": 1.0}
"""Per model, how long past a disturbance's end its windows count as the disturbance's [s]
(others: :data:`DEFAULT_AFTERMATH_S`): the 0.5 s window plus the time a pushed tool takes to come
to rest where the push threw it. Chosen per model by the leave-one-position-out replay at the
training positions, from 0.2 s (the labeller's settle) and 1.0 s: a search's 450 N/m against a
10-30 N push throws the plug up to 6 cm, and off the USB housing's edge it then drops down its
flank, as deep as a find; with 0.2 s the find-socket detector fired 0.6-0.7 s after a push on 5
of 40 held-out disturbed runs (0 with 1.0 s). With 1.0 s the find-hole detector missed 29 of 40
undisturbed held-out segments (5 with 0.2 s, no early fire either way)."""

FAILED_ATTEMPTS_LEFT_OUT: frozenset[str] = frozenset({"find_hole"})
"""Models that train without the recorder's failed disturbed attempts (:func:`select_runs`), chosen
by the leave-one-position-out replay at the training positions: with its 7 no-event segments the
find-hole detector missed 31 of 40 undisturbed held-out segments at its chosen epoch (4; at epoch
8 it fired early twice and missed 24), without them 5 (no early fire either way). Find socket
(12 segments: 0 early, 6 missed, was 7) and insert (2: 0 early, 6 missed, as before) take them."""

DEFAULT_AFTERMATH_S = 0.2
""":data:`AFTERMATH_S` of the models it does not name [s]."""


def aftermath_s(model: str) -> float:
    """How long past a disturbance's end the windows of ``model`` count as the disturbance's [s]."""
    return AFTERMATH_S.get(model, DEFAULT_AFTERMATH_S)


MAX_RUNS_PER_MODEL = 40
"""Runs per model at most (paper Sec. III.A: "keeping the per-BO count below 40")."""


class TrainingDataError(BlendctlError):
    """Labelled logs cannot give a training set (none found, too few runs, a bad labels file)."""


@dataclass(frozen=True)
class Segment:
    """One labelled BO of a run, as sample indices into the run's PQM array.

    Attributes:
        index: BO index in the recipe.
        kind: BO kind (``screw``, ``find_hole``, ...).
        model: Table II model deciding it.
        start: First sample in which the BO is active.
        end: Last sample in which it is active (inclusive).
        label: First sample at or after the labelled end (windows ending here or later are 1).
        label_s: Labelled end [s].
        true_end_s: The simulator's true end [s] (from the log's ``true_end`` events, else the
            labels file), ``None`` where there is none; for measuring only.
        threshold: Table II delta of this BO (from the log's recipe).
        moving_average: Table II k of this BO (from the log's recipe).
        current: First sample at which the online detector is consulted: the BO is current
            (its blend in is over; the learned policy starts its moving average there).
        on_arrival: The labeller found the BO done on arrival (no event inside the segment).
        no_event: The BO a failed run failed in (labelled ``no_event``): it never met its goal,
            so every window is a negative; ``label`` lies past ``end``.
    """

    index: int
    kind: str
    model: str
    start: int
    end: int
    label: int
    label_s: float
    true_end_s: float | None
    threshold: float
    moving_average: int
    current: int
    on_arrival: bool = False
    no_event: bool = False


def current_from(run: RunLog) -> dict[int, float]:
    """Per BO index, the time from which it is the current BO (the policy's ``bo_started``) [s]:
    the step after its blend in ended (the loop hands it over once that step is logged, so
    ``current_s`` plus the log's ``dt_s``), or its ``bo_start`` (the first BO, a hard switch).
    BOs that never became current are absent.

    Raises:
        LogError: the log has no valid recipe or dt_s (:mod:`blendctl.timeline`).
    """
    return _current_times(bo_timeline(run), run_dt_s(run))


def _current_times(spans: Sequence[BOSpan], dt_s: float) -> dict[int, float]:
    """:func:`current_from` of a run's timeline and time step [s]."""
    return {
        s.index: s.current_s + dt_s if s.blended_in else s.current_s for s in spans if s.current_s is not None
    }


@dataclass(frozen=True)
class LabelledRun:
    """A run's PQMs and its labelled segments.

    Attributes:
        path: The MCAP log.
        process, position, method: From the log's metadata.
        seed: Trial seed (``None`` if the log does not say).
        t_s: (n,) step times [s].
        pqm: (n, 32) float32 PQM vectors.
        segments: The labelled BOs that have a Table II model.
        detector_every_n_steps: The recipe's detector rate [steps].
        label_source: Who labelled it (the labels file's ``labeller``/``method``).
        dt_s: The log's control step [s] (:func:`blendctl.timeline.run_dt_s`).
        goal_uncertainty_m: How far the true goal may lie from the believed one, from the
            log's recipe: (xy radius, +- height) [m] (see :func:`augment_goal`).
        disturbed: Sample ranges ``(first, last)`` of the run's disturbances, each from its
            start to its end (empty: an undisturbed run); a model's windows count as the
            disturbance's until :func:`aftermath_s` later.
        failed: A disturbed run that failed in a BO (its timeout, no progress): that BO's
            ``no_event`` segment is its only one (:func:`unusable_reason` admits no other
            failed run).
    """

    path: Path
    process: str
    position: str
    method: str
    seed: int | None
    t_s: np.ndarray
    pqm: np.ndarray
    segments: tuple[Segment, ...]
    detector_every_n_steps: int
    label_source: str
    dt_s: float
    goal_uncertainty_m: tuple[float, float] = (0.0, 0.0)
    disturbed: tuple[tuple[int, int], ...] = ()
    failed: bool = False
    _padded: list[np.ndarray] = field(default_factory=list, repr=False, compare=False)

    @property
    def name(self) -> str:
        """File name of the log (the run's identity in splits and summaries)."""
        return self.path.name

    @property
    def is_disturbed(self) -> bool:
        """Whether the run was disturbed (a push or a fixture shift acted in it)."""
        return bool(self.disturbed)

    def segments_for(self, model: str) -> list[Segment]:
        """This run's segments decided by ``model``."""
        return [s for s in self.segments if s.model == model]

    def padded(self) -> np.ndarray:
        """PQMs with ``WINDOW - 1`` copies of the first row in front: ``padded[j : j + WINDOW]``
        is the window ending at sample ``j``."""
        if not self._padded:
            head = np.repeat(self.pqm[:1], WINDOW - 1, axis=0)
            self._padded.append(np.concatenate((head, self.pqm), axis=0))
        return self._padded[0]

    def windows(self, ends: np.ndarray) -> np.ndarray:
        """Windows (len(ends), WINDOW, 32) float32 ending at the sample indices ``ends``."""
        p = self.padded()
        idx = np.asarray(ends, dtype=np.int64)[:, None] + np.arange(WINDOW)[None, :]
        return p[idx]


# --- labels files ----------------------------------------------------------------------------


def find_labels(log: Path) -> Path | None:
    """The labels file beside ``log`` (``<log>.labels.json``, see
    :func:`blendctl.memory.label.labels_path`), or ``None``."""
    p = labels_path(log)
    return p if p.is_file() else None


def read_labels(log: Path) -> tuple[str, list[BOLabel]]:
    """``(label source, labelled BOs)`` of ``log`` from its labels file.

    Read with :func:`blendctl.memory.label.read_labels` (format checked, and refused when the
    log changed since it was labelled); the source is the file's ``labeller``.

    Raises:
        LogError: no labels file, an invalid one, or stale labels.
    """
    labels = read_label_file(log)
    try:
        source = str(read_json(labels_path(log)).get("labeller") or "labels")
    except (OSError, ValueError, AttributeError):
        source = "labels"
    return source, list(labels.bos)


# --- loading labelled runs -------------------------------------------------------------------


def _table_ii(recipe: Recipe, index: int, model: str, where: Path) -> tuple[float, int]:
    """(delta, k) of BO ``index``, Table II's threshold and moving average, from the log's recipe."""
    learned = recipe.bos[index].termination.learned if 0 <= index < len(recipe.bos) else None
    if learned is None:
        raise TrainingDataError(
            f"{where}: BO {index} ({model}) has no termination.learned in the log's recipe"
        )
    return learned.threshold, learned.moving_average


def goal_uncertainty(recipe: Recipe) -> tuple[float, float]:
    """(xy radius, +- height) [m] by which the true goal may differ from the believed one in
    the log's recipe: the fixture's offset, and its height plus the TCP length tolerance."""
    rand = recipe.simulation.randomisation
    return rand.fixture_offset_m, rand.fixture_height_m + rand.tool_length_m


def load_run(log: Path, run: RunLog | None = None) -> LabelledRun:
    """Load one labelled run (PQMs, segments with their Table II parameters).

    The BO timeline, the time step and the Table II parameters come from the log
    (:mod:`blendctl.timeline`): its events, ``dt_s`` and recipe.

    Args:
        log: The MCAP log (its labels file lies beside it).
        run: The log already read (else it is read here).

    Raises:
        LogError: the log or its labels file cannot be read, the labels are stale, or the log
            holds no valid recipe.
        TrainingDataError: the labels do not fit the log.
    """
    if run is None:
        run = read_run(log)
    if "pqm" not in run.fields or run.fields["pqm"].shape[1] != INPUT_SIZE:
        raise TrainingDataError(f"{log}: the log has no pqm field of {INPUT_SIZE} values")
    source, entries = read_labels(log)
    t_s = run.t_s
    recipe = run_recipe(run)
    spans = bo_timeline(run)
    dt_s = run_dt_s(run)
    current_s = _current_times(spans, dt_s)
    half_dt = 0.5 * dt_s
    meta = run.metadata
    segments = []
    for e in entries:
        if e.model not in MODEL_NAMES:
            continue
        start = int(np.searchsorted(t_s, e.segment_start_s - half_dt))
        end = int(np.searchsorted(t_s, e.segment_end_s + half_dt)) - 1
        label = int(np.searchsorted(t_s, e.label_s - half_dt))
        if e.method == NO_EVENT:
            label = end + 1  # no window ends at or after the event: there is none
        if not 0 <= start <= end < len(t_s):
            raise TrainingDataError(
                f"{labels_path(log)}: BO {e.index} segment {e.segment_start_s}-{e.segment_end_s} s "
                "lies outside the log"
            )
        delta, k = _table_ii(recipe, e.index, e.model, labels_path(log))
        # the first true end of each BO (later ones may follow in a hold), else the labels file's
        true_end = spans[e.index].true_end_s
        if true_end is None:
            true_end = e.true_end_s
        current = start
        if e.index in current_s:
            current = min(max(start, int(np.searchsorted(t_s, current_s[e.index] - half_dt))), end)
        segments.append(
            Segment(
                e.index,
                e.kind,
                e.model,
                start,
                end,
                label,
                e.label_s,
                true_end,
                delta,
                k,
                current,
                e.method == ON_ARRIVAL,
                e.method == NO_EVENT,
            )
        )
    failed = run.outcome is not None and run.outcome.get("kind") == Outcome.FAILURE
    if failed:  # what a failed attempt adds is its failed BO; the successful runs teach the rest
        segments = [s for s in segments if s.no_event]
    seed_text = meta.get("seed", "")
    n = len(t_s)
    disturbed = tuple(
        (
            int(np.searchsorted(t_s, d.start_s - half_dt)),
            min(n - 1, int(np.searchsorted(t_s, d.end_s - half_dt))),
        )
        for d in disturbance_spans(run)
    )
    return LabelledRun(
        path=log,
        process=meta.get("process", ""),
        position=meta.get("position", ""),
        method=meta.get("method", ""),
        seed=int(seed_text) if seed_text.lstrip("-").isdigit() else None,
        t_s=t_s,
        pqm=np.ascontiguousarray(run.fields["pqm"], dtype=np.float32),
        segments=tuple(segments),
        detector_every_n_steps=recipe.simulation.detector_every_n_steps,
        label_source=source,
        dt_s=dt_s,
        goal_uncertainty_m=goal_uncertainty(recipe),
        disturbed=disturbed,
        failed=failed,
    )


def unusable_reason(run: RunLog) -> str | None:
    """Why a run must not be trained on (outcome, position, seed), or ``None``.

    Successful runs are trained on, and disturbed runs that failed in a BO (its timeout or no
    progress: a push knocked the peg out, threw the plug off the lead-in): their failed BO is a
    segment without an event, which teaches negatives only. An undisturbed failure is left out
    (the undisturbed set is the paper's successful runs), and so is any other failure (a
    premature transition, a fault: where its BO ended is not known to be no event).
    """
    outcome = run.outcome
    kind = outcome.get("kind") if outcome else None
    if kind == Outcome.FAILURE and outcome is not None:
        if not disturbance_spans(run):
            return "an undisturbed failed run"
        if outcome.get("reason") not in FAILED_BO_REASONS:
            return f"a failed run ({outcome.get('reason')}), not failed in a BO"
    elif kind != Outcome.SUCCESS:
        return f"not a successful run ({kind or 'no outcome'})"
    pos = run.metadata.get("position", "")
    if pos in EVALUATION_POSITIONS:
        return f"recorded at evaluation position {pos}"
    seed = run.metadata.get("seed", "")
    if seed.isdigit() and int(seed) in EVALUATION_SEEDS:
        return f"evaluation seed {seed}"
    return None


def load_runs(folder: Path, note: Callable[[str], None] | None = None) -> list[LabelledRun]:
    """Every usable labelled run under ``folder``.

    Logs without a labels file, unsuccessful runs and runs at evaluation positions or seeds are
    skipped, each with a ``note``.

    Raises:
        TrainingDataError: ``folder`` is not a folder, or no usable labelled run is under it.
    """
    say = note or (lambda _msg: None)
    if not folder.is_dir():
        raise TrainingDataError(f"--logs {folder}: not a folder")
    logs = find_logs(folder)
    runs = []
    for log in logs:
        if find_labels(log) is None:
            say(f"{log}: no labels file (run `blendctl label` first), skipped")
            continue
        try:
            run = read_run(log)
            why = unusable_reason(run)
            if why is not None:
                say(f"{log}: {why}, skipped")
                continue
            runs.append(load_run(log, run))
        except (LogError, TrainingDataError) as exc:
            say(f"skipped: {exc}")
    if not runs:
        raise TrainingDataError(
            f"--logs {folder}: no usable labelled run ({len(logs)} MCAP logs found; training needs "
            "successful runs at training positions, each with a <log>.labels.json from `blendctl label`)"
        )
    return runs


# --- selecting, splitting, statistics --------------------------------------------------------


def select_runs(
    runs: Sequence[LabelledRun], model: str, seed: int, max_runs: int = MAX_RUNS_PER_MODEL
) -> list[LabelledRun]:
    """At most ``max_runs`` undisturbed runs with a ``model`` segment and at most ``max_runs``
    disturbed successful ones, each set spread over (process, position) (:func:`_spread`), and
    every disturbed failed run with one (none for :data:`FAILED_ATTEMPTS_LEFT_OUT`); sorted by name.

    The disturbed runs come beside the undisturbed ones, not in their place: the paper's
    count (below 40) is of runs that show the process, and the disturbed runs show what is not
    its event. The failed ones are few (the recorder's failed disturbed attempts) and each holds
    a stretch no successful run has (the tool where a push left it, the BO never done), so all
    are taken.
    """
    clean = [r for r in runs if not r.is_disturbed]
    disturbed = [r for r in runs if r.is_disturbed and not r.failed]
    failed = [r for r in runs if r.is_disturbed and r.failed and r.segments_for(model)]
    if model in FAILED_ATTEMPTS_LEFT_OUT:
        failed = []
    chosen = _spread(clean, model, seed, max_runs) + _spread(disturbed, model, seed, max_runs) + failed
    return sorted(chosen, key=lambda r: r.name)


def _spread(runs: Sequence[LabelledRun], model: str, seed: int, max_runs: int) -> list[LabelledRun]:
    """At most ``max_runs`` runs with a ``model`` segment, spread over (process, position).

    Deterministic for ``seed``: runs are shuffled within each (process, position) group and
    taken round-robin over the groups.
    """
    have = sorted((r for r in runs if r.segments_for(model)), key=lambda r: r.name)
    if len(have) <= max_runs:
        return have
    rng = np.random.default_rng(seed)
    groups: dict[tuple[str, str], list[LabelledRun]] = {}
    for r in have:
        groups.setdefault((r.process, r.position), []).append(r)
    queues = [[g[i] for i in rng.permutation(len(g))] for _, g in sorted(groups.items())]
    chosen: list[LabelledRun] = []
    while len(chosen) < max_runs:
        for q in queues:
            if q and len(chosen) < max_runs:
                chosen.append(q.pop(0))
    return sorted(chosen, key=lambda r: r.name)


# --- windows ---------------------------------------------------------------------------------


_COLUMN = {name: i for i, name in enumerate(PQM_NAMES)}
_VELOCITY = slice(_COLUMN["xd_vx"], _COLUMN["xd_vz"] + 1)
_FORCE = slice(_COLUMN["fext_fx"], _COLUMN["fext_fz"] + 1)
_DIST = slice(_COLUMN["dist_x"], _COLUMN["dist_z"] + 1)
_DIST_Z, _DIST_NORM, _E_PE = _COLUMN["dist_z"], _COLUMN["dist_norm"], _COLUMN["e_pe"]

STILL_SPEED_M_S = 0.002
"""A tool slower than this [m/s] over :data:`STILL_SPAN_S` is still: the searches drive the
reference at 5 mm/s, and a tool pressed on the flat stick-slips behind it at 0.5-2 mm/s (the
early fires of the first leave-one-position-out replay were all such windows)."""

STILL_SPAN_S = 0.1
"""Span at the end of a window over which the tip speed is averaged for stillness [s]."""

PRESSED_N = 0.5
"""|f_ext| above this [N] is pressing (five times the force sensing's noise)."""

WINDOW_KINDS = (
    "positive",
    "positive_on_arrival",
    "negative",
    "hard_negative_still",
    "hard_negative_edge",
    "hard_negative_disturbed",
)
"""What each drawn window is, as counted in the sidecars."""

SHALLOW_ARRIVAL = "left_out_on_arrival_shallow"
NEGATIVES_ONLY = "disturbed_negatives_only"
"""Count key of the disturbed segments that teach negatives only (see the module docstring)."""
"""Count key of the segments done on arrival too shallow to teach (see the module docstring)."""


def teaches(run: LabelledRun, seg: Segment) -> bool:
    """Whether ``seg`` gives training windows: every segment but one done on arrival whose tip,
    when the BO became current, is not deeper below the believed goal than twice the goal's
    height tolerance (``run.goal_uncertainty_m[1]``)."""
    if not seg.on_arrival:
        return True
    depth_m = -float(run.pqm[seg.current, _DIST_Z])  # tip below the believed goal
    return depth_m > 2.0 * run.goal_uncertainty_m[1]


@dataclass(frozen=True)
class Sampling:
    """How many windows each segment gives per draw."""

    n_far: int = 8
    """Windows on a jittered stride grid over the whole segment (once current) [-]."""
    n_near: int = 8
    """Windows on a jittered grid within ``near_s`` of the label [-]."""
    n_hard: int = 8
    """Windows drawn from the segment's hard negatives (see the module docstring) [-]."""
    near_s: float = 0.25
    """Half-width of the dense band around the labelled end [s]."""


def _grid(lo: int, hi: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` integers in [lo, hi], one uniformly inside each of ``n`` equal strata."""
    if n <= 0 or hi < lo:
        return np.zeros(0, dtype=np.int64)
    edges = lo + (hi - lo + 1) * (np.arange(n) + rng.random(n)) / n
    return np.clip(np.floor(edges).astype(np.int64), lo, hi)


def hard_negatives(
    run: LabelledRun, seg: Segment, near_s: float, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Hard-negative window ends of ``seg`` (before its label, once current):
    ``(still, edge)`` -- pressed and still, and within ``near_s`` before the label."""
    lo, hi = seg.current, min(seg.label, seg.end + 1) - 1
    if hi < lo:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    span = max(1, round(STILL_SPAN_S / dt_s))
    speed = np.linalg.norm(run.pqm[:, _VELOCITY].astype(np.float64), axis=1)
    c = np.concatenate(([0.0], np.cumsum(speed)))
    ends = np.arange(lo, hi + 1)
    first = np.maximum(ends - span + 1, 0)
    mean_speed = (c[ends + 1] - c[first]) / (ends + 1 - first)
    pressed = np.linalg.norm(run.pqm[ends, _FORCE].astype(np.float64), axis=1) > PRESSED_N
    edge = ends >= seg.label - round(near_s / dt_s)
    still = (mean_speed < STILL_SPEED_M_S) & pressed & ~edge
    return ends[still], ends[edge]


def disturbed_ends(
    run: LabelledRun, seg: Segment, near_s: float, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(hard, ambiguous)`` window ends of ``seg`` (once current) in its run's disturbance
    ranges: ``hard`` before the label and more than ``near_s`` before it (a push is not the
    event), ``ambiguous`` those of a range the label lies in or within ``near_s`` after (the
    event came with the push: left out)."""
    near = round(near_s / dt_s)
    after = round(aftermath_s(seg.model) / dt_s)
    hard: list[np.ndarray] = []
    ambiguous: list[np.ndarray] = []
    for first, end in run.disturbed:
        last = end + after
        ends = np.arange(max(first, seg.current), min(last, seg.end) + 1)
        if first <= seg.label <= last + near:
            ambiguous.append(ends)
        else:
            hard.append(ends[ends < seg.label - near])
    empty = np.zeros(0, np.int64)
    return (np.concatenate(hard) if hard else empty), (np.concatenate(ambiguous) if ambiguous else empty)


def negatives_only(run: LabelledRun, seg: Segment, near_s: float, dt_s: float) -> bool:
    """Whether ``seg`` teaches negatives only: a disturbance acted in it (once current, up to its
    end) before its label plus ``near_s``, or it is a disturbed run's segment done on arrival (its
    label rests on the previous BO's, which a push may have moved) (the module docstring says why)."""
    if seg.on_arrival and run.disturbed:
        return True
    near = round(near_s / dt_s)
    after = round(aftermath_s(seg.model) / dt_s)
    return any(
        first <= min(seg.end, seg.label + near) and end + after >= seg.current for first, end in run.disturbed
    )


def window_ends(
    run: LabelledRun, seg: Segment, rng: np.random.Generator, sampling: Sampling, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices at which the drawn windows of ``seg`` end (sorted), and each one's
    kind (an index into :data:`WINDOW_KINDS`). Only windows ending once the BO is current;
    in a disturbed run half the hard negatives come from its disturbances, and none ends in a
    disturbance that came with the event (:func:`disturbed_ends`)."""
    near = round(sampling.near_s / dt_s)
    lo = seg.current
    far = _grid(lo, seg.end, sampling.n_far, rng)
    decision = max(seg.label, lo)  # a BO done on arrival is decided as soon as it is current
    close = _grid(max(lo, decision - near), min(seg.end, decision + near), sampling.n_near, rng)
    still, edge = hard_negatives(run, seg, sampling.near_s, dt_s)
    pushed, ambiguous = disturbed_ends(run, seg, sampling.near_s, dt_s) if run.disturbed else (still[:0],) * 2
    pool = np.concatenate((still, edge))
    n_pushed = sampling.n_hard // 2 if len(pushed) else 0
    n_pool = sampling.n_hard - n_pushed
    hard = rng.choice(pool, size=n_pool) if len(pool) and n_pool > 0 else pool[:0]
    hard_pushed = rng.choice(pushed, size=n_pushed) if n_pushed else pushed[:0]
    ends = np.sort(np.concatenate((far, close, hard, hard_pushed)))
    if len(ambiguous):
        ends = ends[~np.isin(ends, ambiguous)]
    if negatives_only(run, seg, sampling.near_s, dt_s):
        ends = ends[ends < seg.label - near]
    kinds = np.where(ends >= seg.label, 1 if seg.on_arrival else 0, 2)
    kinds = np.where(np.isin(ends, still) & (ends < seg.label), 3, kinds)
    kinds = np.where(np.isin(ends, edge) & (ends < seg.label), 4, kinds)
    kinds = np.where(np.isin(ends, pushed) & (ends < seg.label), 5, kinds)
    return ends, kinds


def augment_goal(
    windows: np.ndarray, uncertainty_m: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """The windows (B, T, 32) with the believed goal moved, one constant offset per window,
    uniformly within ``uncertainty_m`` (xy disc radius, +- height) [m]: x~_dist, its norm and
    E_PE (9) change as they would for a goal believed elsewhere; the rest stays (the input
    transform makes the tip pose window-relative anyway).

    Why: the true goal lies up to the fixture's tolerances from the believed one (a true mouth
    up to 1 mm above or below the believed height, once the TCP length error is added), so the
    tip's height *relative to the believed goal* cannot tell a tool pressed on the flat from one
    that dropped into the lead-in -- only the drop itself can. Drawn again for every epoch, the
    offsets teach the model exactly that, and no more: a tool 3 mm deep in a socket is still
    deep after a 1 mm offset.
    """
    xy_radius, height = uncertainty_m
    if len(windows) == 0 or (xy_radius <= 0 and height <= 0):
        return windows
    n = len(windows)
    radius = xy_radius * np.sqrt(rng.random(n))
    angle = rng.uniform(0.0, 2 * np.pi, n)
    shift = np.stack((radius * np.cos(angle), radius * np.sin(angle), rng.uniform(-height, height, n)), 1)
    out = windows.copy()
    dist = out[..., _DIST].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        m_g = np.where(np.abs(dist[..., 2]) > 1e-6, out[..., _E_PE] / dist[..., 2], np.nan)
    m_g = np.nanmedian(m_g, axis=1, keepdims=True)  # tool mass x g of each window [N]
    dist += shift[:, None, :]
    out[..., _DIST] = dist
    out[..., _DIST_NORM] = np.linalg.norm(dist, axis=-1)
    out[..., _E_PE] = np.nan_to_num(m_g) * dist[..., 2]
    return out


def draw_windows(
    runs: Sequence[LabelledRun],
    model: str,
    rng: np.random.Generator,
    sampling: Sampling,
    counts: dict[str, int] | None = None,
    augment: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Windows (B, WINDOW, 32) float32 and labels (B,) float32 of ``model``'s segments.

    A window is 1 when it ends at or after its segment's labelled end, else 0. ``counts``,
    if given, is increased by the drawn windows per :data:`WINDOW_KINDS` entry. ``augment``
    moves each window's believed goal within the run's tolerances (:func:`augment_goal`).
    """
    xs, ys = [], []
    for r in runs:
        for s in r.segments_for(model):
            if not teaches(r, s):
                if counts is not None:
                    counts[SHALLOW_ARRIVAL] = counts.get(SHALLOW_ARRIVAL, 0) + 1
                continue
            ends, kinds = window_ends(r, s, rng, sampling, r.dt_s)
            if counts is not None and r.disturbed and negatives_only(r, s, sampling.near_s, r.dt_s):
                counts[NEGATIVES_ONLY] = counts.get(NEGATIVES_ONLY, 0) + 1
            w = r.windows(ends)
            xs.append(augment_goal(w, r.goal_uncertainty_m, rng) if augment else w)
            ys.append((ends >= s.label).astype(np.float32))
            if counts is not None:
                for i, name in enumerate(WINDOW_KINDS):
                    counts[name] = counts.get(name, 0) + int(np.sum(kinds == i))
    if not xs:
        return np.zeros((0, WINDOW, INPUT_SIZE), np.float32), np.zeros(0, np.float32)
    return np.concatenate(xs), np.concatenate(ys)


def replay_ends(seg: Segment, every_n_steps: int) -> np.ndarray:
    """Samples at which the online detector runs in ``seg``, as
    :class:`~blendctl.switching.learned.LearnedPolicy` calls it: every N-th step from the step
    at which the BO became current (``seg.current``) on, N - 1 steps after it first."""
    return np.arange(seg.current + every_n_steps - 1, seg.end + 1, every_n_steps, dtype=np.int64)


def data_summary(runs: Sequence[LabelledRun]) -> dict[str, Any]:
    """Plain summary of a set of runs for a sidecar: names, processes, positions, seeds, sources."""
    return {
        "n_runs": len(runs),
        "runs": [r.name for r in runs],
        "processes": sorted({r.process for r in runs}),
        "positions": sorted({r.position for r in runs}),
        "seeds": sorted({r.seed for r in runs if r.seed is not None}),
        "methods": sorted({r.method for r in runs}),
        "disturbed": sum(r.is_disturbed for r in runs),
        "failed": sum(r.failed for r in runs),
        "label_source": sorted({r.label_source for r in runs}),
    }
