"""The one reader of a run log's BO timeline: when each BO began, took over, ended and truly ended.

The loop writes the BO sequence as ``/events`` (:class:`~blendctl.vocabulary.EventKind`):

* the first BO, and every BO after a hard switch (the baseline), becomes active and current at
  once with a ``bo_start`` (``index``);
* with blending, the switching decision ``bo_end`` (``index``) of BO i is followed, at the same
  step, by ``blend_start`` (``src`` i, ``dst`` i + 1): BO i + 1 is active from there, and holds
  full weight alone from its ``blend_end`` (which names only the label ``bo``; the blend it
  ends is the last ``blend_start``), (14)-(19). Such a BO has no ``bo_start``;
* ``true_end`` (``index``) is the simulator's ground truth (the referee's view, never the
  robot's); ``process_end`` follows the last BO's ``bo_end``.

:func:`bo_timeline` turns these into one :class:`BOSpan` per BO of the log's recipe, the first
event of each kind counting (with what ended it: the ``bo_end``'s ``cause``), and
:func:`event_rows` names each event's BO and cause for ``inspect``. :func:`run_recipe` and
:func:`run_dt_s` give the recipe and the time step the log was written with, and
:func:`find_logs` is the one rule for finding run logs in a folder. Everything here reads the
loaded :class:`~blendctl.runlog.RunLog` only: no torch, numba or mujoco, so that the labeller,
the training data, the report and the plots can share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from blendctl.errors import LogError, RecipeError
from blendctl.recipe import Recipe, parse_recipe
from blendctl.runlog import RunLog
from blendctl.vocabulary import EventKind

__all__ = [
    "BOSpan",
    "DisturbanceSpan",
    "bo_timeline",
    "disturbance_spans",
    "event_rows",
    "find_logs",
    "process_end_s",
    "run_dt_s",
    "run_recipe",
]


@dataclass(frozen=True)
class BOSpan:
    """One BO of a run, as its events place it in simulated time.

    A time is ``None`` where the log holds no such event (the run ended before it, or, for
    ``true_end_s``, the ground truth never marked it).

    Attributes:
        index: BO index in the recipe's sequence [-].
        label: Its label in the log (``bo_labels`` of the metadata; the recipe's name or kind).
        kind: Its BO kind (``establish_contact``, ...), from the log's recipe.
        start_s: When it became active [s]: its ``bo_start`` (the first BO, or after a hard
            switch), or the ``blend_start`` into it (blending: then it shares the weight).
        current_s: When it holds full weight alone [s]: its ``bo_start`` for the first BO or a
            hard switch, the ``blend_end`` into it after a blend.
        end_s: Its ``bo_end``, the switching policy's decision that it is done [s].
        true_end_s: The first ``true_end`` event of its index, the simulator's truth [s].
        end_cause: What ended it, its ``bo_end``'s ``cause`` (an
            :class:`~blendctl.vocabulary.EndCause` value); ``None`` without one (a log written
            before bo_end named its cause, or no ``bo_end``).
    """

    index: int
    label: str
    kind: str
    start_s: float | None
    current_s: float | None
    end_s: float | None
    true_end_s: float | None
    end_cause: str | None = None

    @property
    def blended_in(self) -> bool:
        """Whether a blend brought it in: it became active before it held full weight alone
        (``current_s`` later than ``start_s``, or ``None`` while the log ends inside the blend)."""
        return self.start_s is not None and self.current_s != self.start_s


def _where(run: RunLog) -> str:
    return str(run.path) if run.path is not None else "<run log>"


def run_recipe(run: RunLog) -> Recipe:
    """The recipe the run executed: the log's ``recipe_yaml`` (overrides applied), parsed.

    Raises:
        LogError: the metadata has no ``recipe_yaml``, or it does not validate with this code
            version (the message's first line names the log and the first problem).
    """
    where = _where(run)
    text = run.metadata.get("recipe_yaml", "")
    if not text.strip():
        raise LogError(f"{where}: no recipe_yaml in the metadata (every blendctl run log stores its recipe)")
    try:
        return parse_recipe(text, f"{where} (recipe_yaml)")
    except RecipeError as exc:
        first = "; ".join(f"{at}: {what}" for at, what in exc.problems[:1])
        raise LogError(
            f"{where}: the log's recipe_yaml does not validate with this code version ({first})\n{exc}"
        ) from None


def run_dt_s(run: RunLog) -> float:
    """The control and physics step the run was logged with [s]: the metadata's ``dt_s``, else
    (a log written without it) its recipe's ``simulation.dt_s``.

    Raises:
        LogError: ``dt_s`` is not a positive finite number, or it is absent and so is a valid
            recipe.
    """
    text = run.metadata.get("dt_s")
    if text is None:
        return float(run_recipe(run).simulation.dt_s)
    try:
        dt_s = float(text)
    except ValueError:
        dt_s = math.nan
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise LogError(f"{_where(run)}: metadata dt_s must be a positive number of seconds, got {text!r}")
    return dt_s


def _time_s(run: RunLog, i: int, ev: dict[str, Any]) -> float:
    """The event's ``t_s`` [s], checked to be a finite number."""
    t = ev.get("t_s")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise LogError(f"{_where(run)}: event {i} ({ev.get('kind')}) has no finite t_s, got {t!r}")
    return float(t)


def _kind(ev: dict[str, Any]) -> EventKind | None:
    """The event's kind, ``None`` for kinds that are not BO events (outcomes, others)."""
    kind = ev.get("kind")
    if not isinstance(kind, str):
        return None
    try:
        return EventKind(kind)
    except ValueError:
        return None


def bo_timeline(run: RunLog) -> list[BOSpan]:
    """One :class:`BOSpan` per BO of the run's recipe, in recipe order, from the log's events.

    The first event of each kind per BO counts (a log holds one of each; later copies are left
    alone). Events naming an index outside the recipe's BOs, or a non-integer one, are ignored.
    Labels are the metadata's ``bo_labels`` when it names one per BO, else the recipe's.

    Raises:
        LogError: no valid recipe in the log (:func:`run_recipe`), or an event without a finite
            ``t_s``.
    """
    bos = run_recipe(run).bos
    n = len(bos)
    labels = run.metadata.get("bo_labels", "").split(",")
    if len(labels) != n:
        labels = [bo.label for bo in bos]
    start: dict[int, float] = {}
    current: dict[int, float] = {}
    end: dict[int, float] = {}
    cause: dict[int, str] = {}
    true_end: dict[int, float] = {}
    blending: int | None = None  # dst of the blend under way: blend_end names no index
    for i, ev in enumerate(run.events):
        kind = _kind(ev)
        if kind is None or kind is EventKind.PROCESS_END:
            continue
        t = _time_s(run, i, ev)
        if kind is EventKind.BLEND_END:
            if blending is not None:
                current.setdefault(blending, t)
                blending = None
            continue
        index = ev.get("dst" if kind is EventKind.BLEND_START else "index")
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
            continue
        if kind is EventKind.BO_START:
            start.setdefault(index, t)
            current.setdefault(index, t)
        elif kind is EventKind.BLEND_START:
            blending = index
            start.setdefault(index, t)
        elif kind is EventKind.BO_END:
            if index not in end and isinstance(ev.get("cause"), str):
                cause[index] = ev["cause"]
            end.setdefault(index, t)
        else:  # EventKind.TRUE_END
            true_end.setdefault(index, t)
    return [
        BOSpan(k, labels[k], bo.kind, start.get(k), current.get(k), end.get(k), true_end.get(k), cause.get(k))
        for k, bo in enumerate(bos)
    ]


def event_rows(run: RunLog) -> list[dict[str, Any]]:
    """Each event of the log as ``{"kind", "t_s", "bo", "cause"}``, for ``blendctl inspect``.

    ``bo`` names the BO the event is about: the one it names (``bo``, ``index``; a blend's
    ``dst``; a recovery's ``from_bo``), else the BO current at that time (``hold`` after
    ``process_end``); ``None`` before the first BO. ``cause`` says why, where the event says:
    a ``bo_end``'s :class:`~blendctl.vocabulary.EndCause`, a ``recovery``'s or an outcome's
    ``reason`` (``bo_timeout``, ``no_progress``, ...), a disturbance's ``what``, a reflex's
    ``axis``. Labels come from the metadata's ``bo_labels`` (no recipe is parsed: an old log
    reads too).
    """
    labels = run.metadata.get("bo_labels", "").split(",")

    def label(index: object) -> str | None:
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(labels):
            return None
        return labels[index] or None

    rows: list[dict[str, Any]] = []
    current: str | None = None
    for ev in run.events:
        kind = ev.get("kind")
        named = ev.get("bo") if isinstance(ev.get("bo"), str) else None
        if kind == EventKind.BLEND_START:
            named = label(ev.get("dst"))
        elif kind == EventKind.RECOVERY:
            named = ev.get("from_bo") if isinstance(ev.get("from_bo"), str) else label(ev.get("src"))
        elif kind in (EventKind.BO_START, EventKind.BO_END, EventKind.TRUE_END, EventKind.REFLEX):
            named = named or label(ev.get("index"))
        else:  # a disturbance's index counts disturbances, not BOs
            named = named if kind == EventKind.BLEND_END else None
        if kind in (EventKind.BO_START, EventKind.BLEND_END) and named is not None:
            current = named
        elif kind == EventKind.PROCESS_END:
            current = "hold"
        why = next((ev[k] for k in ("cause", "reason", "what", "axis") if isinstance(ev.get(k), str)), None)
        why = None if why == kind else why  # a success's reason is "success"
        rows.append({"kind": kind, "t_s": ev.get("t_s"), "bo": named or current, "cause": why})
    return rows


@dataclass(frozen=True)
class DisturbanceSpan:
    """One disturbance of a run (a push or a fixture shift), as its events place it.

    Attributes:
        what: ``push`` or ``fixture_shift``.
        during: Label of the BO it was declared for.
        start_s: Its ``disturbance`` event [s].
        end_s: Its ``disturbance_end`` event [s]; the run's last step where the run ended first.
    """

    what: str
    during: str
    start_s: float
    end_s: float


def disturbance_spans(run: RunLog) -> list[DisturbanceSpan]:
    """The run's disturbances in the order they started, from its ``disturbance`` and
    ``disturbance_end`` events (the experimenter's record of when the cell was disturbed: a
    push or a bump is something the person or rig doing it knows, not a robot's sensing).

    Raises:
        LogError: such an event without a finite ``t_s``.
    """
    starts: dict[int, tuple[str, str, float]] = {}
    ends: dict[int, float] = {}
    for i, ev in enumerate(run.events):
        kind = _kind(ev)
        index = ev.get("index")
        if kind not in (EventKind.DISTURBANCE, EventKind.DISTURBANCE_END) or not isinstance(index, int):
            continue
        t = _time_s(run, i, ev)
        if kind is EventKind.DISTURBANCE:
            starts.setdefault(index, (str(ev.get("what", "")), str(ev.get("during", "")), t))
        else:
            ends.setdefault(index, t)
    last = float(run.t_s[-1]) if run.n_steps else 0.0
    spans = [DisturbanceSpan(w, d, t0, ends.get(k, last)) for k, (w, d, t0) in starts.items()]
    return sorted(spans, key=lambda s: s.start_s)


def process_end_s(run: RunLog) -> float | None:
    """When the last BO ended and the post-roll hold began (the first ``process_end``) [s],
    ``None`` if the run never got there.

    Raises:
        LogError: that event has no finite ``t_s``.
    """
    for i, ev in enumerate(run.events):
        if _kind(ev) is EventKind.PROCESS_END:
            return _time_s(run, i, ev)
    return None


def find_logs(folder: Path) -> list[Path]:
    """Every run log under ``folder``: the ``*.mcap`` files at any depth, sorted by path.

    Hidden entries are left out: a file or folder whose name, below ``folder``, starts with a
    dot. That skips a campaign's or a record's ``.partial/`` (scratch of files being written,
    half a log after a crash) and any hidden file, and nothing a run wrote: a record folder's
    ``failed/`` logs are found (readers that want successes only judge each log's outcome).
    ``folder`` itself may lie below a hidden folder. A symbolic link to a file counts as a file.

    The same rule for ``blendctl label``, the training data and the report, so that they see
    the same logs in a folder.
    """
    root = Path(folder)
    return sorted(
        p
        for p in root.rglob("*.mcap")
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts)
    )
