"""BO ends found from the signals alone (paper Sec. III.A), for training the detectors.

"When labeling the data, we look for sudden changes in force, potential energy, or kinetic
energy to determine when BOs end." This module does that with a change-point library
(ruptures' :class:`~ruptures.KernelCPD` with a linear kernel: one change in the mean of the
standardised channels, the least-squares break), on the PQMs s_t of the log only -- the
``pqm`` field, what a real robot has -- so it labels logs where no ground truth exists. The
simulator's ``true_end`` events, where a log has them, are read afterwards and only to say how
far each label lies from them; they never reach the labeller, nor does ``wrench_true``.

Where to look. A BO's *segment* runs from when it became active (its ``bo_start``, or the
``blend_start`` whose ``dst`` it is) to its ``bo_end``, as :func:`blendctl.timeline.bo_timeline`
reads them from the log. Recorded with the delayed oracle, the true end lies inside, followed
by 0.1-0.6 s of the same BO still running with its goal met.
While the BO blends in (0.5 s, until ``blend_end``) the previous BO's motion dies away, which
is the largest change in most segments, so the search starts :data:`SETTLE_S` after the blend
ends (the BO alone at full weight); a BO active without a blend is searched from its start.

Channels per BO kind (:data:`CHANNELS`; PQM names of :data:`blendctl.vocabulary.PQM_NAMES`),
and what changes physically at that BO's end:

* ``establish_contact``: ``fext_fz`` -- the tool lands: the estimated force along z jumps
  from zero and keeps building as the reference descends on; ``e_pe_dot`` -- the descent stops,
  E_PE stops changing (the paper's "force spike along z with a stop in changes in E_KE and
  E_PE"). E_KE is left out: at the 5 mm/s approach it is about 1e-5 J, still drifting from the
  blend, and where the tip lands in the mouth it flares again when the tip slides in; on the
  recorded runs it moved the break away from the landing.
* ``find_socket``: ``e_pe`` -- the plug tip drops into the lead-in, E_PE falls by m g times the
  drop; ``e_pe_dot`` -- the plug starts to slide down into the receptacle.
* ``find_hole``: ``e_pe`` -- the peg tip drops into the chamfer. E_KE, E_PE_dot and the xy
  motion flare while the tip slides down the chamfer, but they mark the start of the slide,
  about 0.1 s before the tip is in the mouth; the mean of E_PE changes where the tip is about
  halfway down.
* ``insert`` and ``plug``: ``fext_fz`` -- bottoming out, the floor takes the push (a step of
  10-30 N); ``e_pe_dot`` -- the descent stops; ``e_ke`` -- the wiggling push's motion stops.
* ``screw``: ``fext_mz`` -- the screw seats, the driver's clutch torque reaches the tool about
  the screw axis (the paper's "spike in the rotational forces"); ``e_pe_dot`` -- the screw no
  longer advances, the tool stops descending; ``e_ke`` -- "the kinetic energy drops because the
  screw is no longer being driven".

Goal met on arrival. A search BO (``find_socket``, ``find_hole``) right after
``establish_contact`` may find its goal met the instant it becomes active: the tool landed on
the lead-in or chamfer and slid into the mouth while contact was held. Its segment then holds
no drop at all, and the change point would land on whatever else moves. So before searching,
the tip height when the BO became active is compared with the height where the tool touched
down (at the ``establish_contact`` label): a tip already more than :data:`ARRIVAL_DROP_M`
below it is in the mouth, and the label is the segment's start (method ``on_arrival``). On the
recorded runs this was so for 9 of 16 socket and 10 of 32 hole searches; a tip resting on the
surface sits within 0.02 mm of its touch-down height, and the shallowest arrival in the mouth was
0.17 mm below it.

Speed. KernelCPD's exact dynamic programme is quadratic in the samples (about 0.7 s for 8 s
at 1 kHz), so segments longer than :data:`DECIMATE_ABOVE` samples are searched on block means
of :data:`DECIMATION` samples and the break is then refined at full rate: the least-squares
cost (ruptures' ``CostL2``, the linear kernel's cost) of every full-rate break within two
blocks of the coarse one, over the whole window.

Accuracy on 64 delayed-oracle runs at training positions (usb 16, peg-lt 16, peg-ht 16, screw-small
8, screw-big 8; seeds 1000-1015), |label - true end|: establish_contact 64 BOs, median 0 ms, all
within 1 ms; find_socket 16, median 1 ms, p95 42 ms, 69 % within 20 ms, 94 % within 50 ms;
find_hole 32, median 20 ms, p95 70 ms, 50 % / 91 %, never more than 1 ms early (the mean of E_PE
changes partway down the chamfer, after the simulator's 0.1 mm drop; against the 0.3 mm drop
flagged before, one label lay 0.85 s early where the peg dropped 0.15 mm and then crept the rest of
the way); insert 32, 15 ms (all 14-17 ms late: the simulator flags ``inserted`` 0.25 mm above the
floor, the signals change where the peg bottoms out); plug 16, 27 ms (15-28 ms late, likewise:
``plugged`` is flagged at 11.5 of 12 mm); screw 16, 9 ms (the clutch torque and the stop of the
descent seen about 9 ms after ``seated``). The pegs' 32 runs were recorded again with the 0.1 mm
flag (``blendctl record peg-lt peg-ht --runs 16 --seed-start 1000``), the other kinds are as first
measured. :func:`label_run` takes about 40 ms per log.

Disturbed runs. A run recorded with disturbances (``blendctl record --disturbed``: a push on
the tool or a bump of the fixture during a BO) holds, beside the event, the disturbance's own
change: a push is a step in f_ext and a jolt of E_KE, often larger than the event. Its
``disturbance`` and ``disturbance_end`` events say when it acted -- the experimenter knows when
they pushed, so the labeller may too; it never reads what the simulator made of it. The samples
from a disturbance's start to :data:`DISTURBANCE_SETTLE_S` after its end are left out of the
change-point search (the rest is searched as one signal), so the break is the BO's event, not
the push; an event inside that stretch is labelled where it ends.

Out of reach. A search's event is the tool dropping into the mouth, and the mouth lies within
the search's reach of the believed goal: the spiral's ``max_radius_m`` plus the fixture's offset
tolerance (``simulation.randomisation.fixture_offset_m``). A drop farther out is no find -- a
plug pushed 26 mm off the socket drops 6 mm down the housing's flank, as deep as a find -- so the
samples where the tip is farther than that from the believed goal in xy (the PQMs' x~_dist, what
the robot knows) are left out of a search BO's change-point search too.

Failed runs. A run that failed in a BO with a model -- its timeout or no progress (a recorded
attempt whose push knocked the peg out of the hole, or threw the plug off the socket's lead-in)
-- holds that BO's segment with no event in it: the delayed oracle never switched, the BO never
met its goal. It is labelled ``no_event`` at the segment's end: the run's end, or the moment the
tip first left the process's reach of the believed goal (the last search's, as below), since past
it the tool is where no goal can be -- a peg pushed off the block drops to the table, 22 mm below
the believed surface and 30 mm aside, as deep as an insertion; the segment is dropped if that came
before the BO was current. The training takes its windows as negatives only
(:mod:`blendctl.memory.dataset`). The BOs before it are labelled as in any run.

Labels are stored beside the log as ``<log>.labels.json`` (:func:`write_labels`, atomic);
the log itself is never rewritten.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from blendctl.errors import LogError
from blendctl.files import MAX_JSON_BYTES, parse_json, read_limited, write_atomic
from blendctl.recipe import Recipe
from blendctl.runlog import RunLog
from blendctl.timeline import BOSpan, bo_timeline, disturbance_spans, run_dt_s, run_recipe
from blendctl.vocabulary import MODEL_FOR_KIND, PQM_NAMES, EventKind

__all__ = [
    "CHANNELS",
    "BOLabel",
    "ErrorStats",
    "RunLabels",
    "error_stats",
    "label_run",
    "labels_path",
    "read_labels",
    "write_labels",
]

CHANNELS: dict[str, tuple[str, ...]] = {
    "establish_contact": ("fext_fz", "e_pe_dot"),
    "find_socket": ("e_pe", "e_pe_dot"),
    "find_hole": ("e_pe",),
    "insert": ("fext_fz", "e_pe_dot", "e_ke"),
    "plug": ("fext_fz", "e_pe_dot", "e_ke"),
    "screw": ("fext_mz", "e_pe_dot", "e_ke"),
}
"""PQM channels the change point is searched on, per BO kind (the module docstring says why)."""

SETTLE_S = 0.15
"""The search starts this long after the BO reached full weight (its blend end) [s]."""

MIN_SIZE_S = 0.05
"""Shortest stretch on either side of a break [s]."""

ARRIVAL_KINDS = frozenset({"find_socket", "find_hole"})
"""Search BOs whose goal can be met on arrival (the tip slid into the mouth while landing)."""

ON_ARRIVAL = "on_arrival"
"""Label method of a BO whose goal was met when it became active (no event in its segment)."""

NO_EVENT = "no_event"
"""Label method of the BO a failed run failed in (its timeout or no progress): it never met its
goal, so its segment, from when it became active to the run's end, holds no event; its label is
the segment's end."""

FAILED_BO_REASONS = frozenset({"bo_timeout", "no_progress"})
"""Outcome reasons that say the current BO never met its goal (its segment labelled
:data:`NO_EVENT`); any other failure (a premature transition, a fault) labels no such segment."""

ARRIVAL_DROP_M = 1e-4
"""A search BO starting with its tip this far below the touch-down height has met its goal [m]."""

HEIGHT_WINDOW_S = 0.02
"""Tip heights are medians over this long from the instant they describe [s]."""

DECIMATION = 10
"""Block length of the coarse search on long segments [samples]."""

DECIMATE_ABOVE = 2000
"""Windows longer than this are searched coarse first, then refined at full rate [samples]."""

DISTURBANCE_SETTLE_S = 0.2
"""A disturbance's samples are left out of the search until this long after it ended [s]: the
tool, pushed aside at up to 0.3 m/s against the BOs' 300-700 N/m, comes back to rest in about
0.1 s (critically damped at the arm's 2-4 kg effective mass: a time constant of 0.05-0.1 s);
twice that is the margin."""

LABELS_FORMAT = "blendctl-labels/1"
"""``format`` of a labels file."""

LABELLER = "ruptures KernelCPD(kernel='linear'), one break per BO segment on the PQMs"
"""``labeller`` of a labels file (who labelled it, for the training data summary)."""

_PQM_INDEX = {name: i for i, name in enumerate(PQM_NAMES)}
_HEIGHT = _PQM_INDEX["x_pz"]


@dataclass(frozen=True)
class BOLabel:
    """The labelled end of one BO of a run.

    Attributes:
        index: BO index in the recipe's sequence.
        kind: BO kind (``establish_contact``, ...).
        model: Its Table II model (``screw_driving`` for ``screw``).
        segment_start_s: When the BO became active (bo_start or its blend_start) [s].
        segment_end_s: Its bo_end [s].
        search_start_s: Where the change-point search began [s].
        label_s: The labelled end [s].
        method: ``change_point``, ``on_arrival`` (goal met when the BO became active),
            ``short_segment`` (too short to search: labelled at its start) or ``no_event`` (the
            BO a failed run failed in: no event, labelled at the segment's end, the run's end).
        channels: PQM channels searched.
        true_end_s: The log's ``true_end`` event for this BO, if any (for measuring only) [s].
    """

    index: int
    kind: str
    model: str
    segment_start_s: float
    segment_end_s: float
    search_start_s: float
    label_s: float
    method: str
    channels: tuple[str, ...]
    true_end_s: float | None = None

    @property
    def error_s(self) -> float | None:
        """Label minus true end (positive: the label is late) [s], ``None`` without a true end."""
        return None if self.true_end_s is None else self.label_s - self.true_end_s


@dataclass(frozen=True)
class RunLabels:
    """The labelled BO ends of one run log.

    Attributes:
        log: File name of the log the labels belong to.
        process: The log's process (metadata).
        position: Its execution position.
        seed: Its seed (metadata text).
        bos: One :class:`BOLabel` per labelled BO, in BO order.
    """

    log: str
    process: str
    position: str
    seed: str
    bos: tuple[BOLabel, ...]

    def to_json(self, log_sha256: str = "") -> dict[str, Any]:
        """Plain JSON data of the labels file (``bos`` as read by :mod:`blendctl.memory.dataset`).

        Args:
            log_sha256: SHA-256 of the labelled log, so a reader can tell stale labels.
        """
        bos = []
        for b in self.bos:
            entry = asdict(b)
            entry["channels"] = list(b.channels)
            err = b.error_s
            entry["error_ms"] = None if err is None else round(err * 1e3, 3)
            bos.append(entry)
        return {
            "format": LABELS_FORMAT,
            "labeller": LABELLER,
            "log": self.log,
            "log_sha256": log_sha256,
            "process": self.process,
            "position": self.position,
            "seed": self.seed,
            "settings": {
                "channels": {k: list(v) for k, v in CHANNELS.items()},
                "settle_s": SETTLE_S,
                "min_size_s": MIN_SIZE_S,
                "arrival_drop_m": ARRIVAL_DROP_M,
                "decimation": DECIMATION,
                "decimate_above": DECIMATE_ABOVE,
                "disturbance_settle_s": DISTURBANCE_SETTLE_S,
                "search_reach": "max_radius_m + fixture_offset_m",
                "ruptures": getattr(_ruptures(), "__version__", "unknown"),
            },
            "bos": bos,
        }

    @staticmethod
    def from_json(data: Any, where: str) -> RunLabels:
        """Parse :meth:`to_json` data; raise :class:`LogError` naming ``where`` and the field."""
        if not isinstance(data, dict) or data.get("format") != LABELS_FORMAT:
            raise LogError(f"{where}: not a blendctl labels file (format {LABELS_FORMAT!r} expected)")
        raw = data.get("bos")
        if not isinstance(raw, list):
            raise LogError(f"{where}: 'bos' must be a list of labelled BOs")
        bos = []
        for i, e in enumerate(raw):
            at = f"{where}: bos[{i}]"
            if not isinstance(e, dict):
                raise LogError(f"{at}: expected an object")
            try:
                true_end = e.get("true_end_s")
                bos.append(
                    BOLabel(
                        index=_int(e["index"], f"{at}.index"),
                        kind=_str(e["kind"], f"{at}.kind"),
                        model=_str(e["model"], f"{at}.model"),
                        segment_start_s=_num(e["segment_start_s"], f"{at}.segment_start_s"),
                        segment_end_s=_num(e["segment_end_s"], f"{at}.segment_end_s"),
                        search_start_s=_num(e["search_start_s"], f"{at}.search_start_s"),
                        label_s=_num(e["label_s"], f"{at}.label_s"),
                        method=_str(e["method"], f"{at}.method"),
                        channels=tuple(_str(c, f"{at}.channels") for c in e["channels"]),
                        true_end_s=None if true_end is None else _num(true_end, f"{at}.true_end_s"),
                    )
                )
            except KeyError as exc:
                raise LogError(f"{at}: missing {exc.args[0]!r}") from None
            except TypeError:
                raise LogError(f"{at}.channels: expected a list of channel names") from None
        return RunLabels(
            log=_str(data.get("log", ""), f"{where}: log"),
            process=_str(data.get("process", ""), f"{where}: process"),
            position=_str(data.get("position", ""), f"{where}: position"),
            seed=_str(data.get("seed", ""), f"{where}: seed"),
            bos=tuple(bos),
        )


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise LogError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _int(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise LogError(f"{where}: expected an integer, got {v!r}")
    return v


def _str(v: Any, where: str) -> str:
    if not isinstance(v, str):
        raise LogError(f"{where}: expected a string, got {v!r}")
    return v


# --- the run's BOs and their segments, from the timeline (never the truth) -------------------


@dataclass(frozen=True)
class _Segment:
    index: int
    kind: str
    start_s: float  # became active
    full_s: float  # reached full weight (blend end), or its start without a blend
    end_s: float  # bo_end, or the run's end for the BO a failed run failed in
    failed: bool = False  # the BO a failed run failed in: no event (NO_EVENT)


def _segments(spans: Sequence[BOSpan], failed_at_s: float | None = None) -> list[_Segment]:
    """Segments of the BOs with a Table II model that became active and ended, and with
    ``failed_at_s`` (the end of a run that failed in its current BO: a timeout, no progress) the
    segment of that BO, active then and never ended, up to the run's end."""
    segs = []
    for s in spans:
        if s.kind not in CHANNELS or s.start_s is None:
            continue
        end_s = s.end_s
        if end_s is None and failed_at_s is not None and s.current_s is not None:
            end_s = failed_at_s
        if end_s is not None and end_s > s.start_s:
            full_s = s.current_s if s.current_s is not None else s.start_s
            segs.append(_Segment(s.index, s.kind, s.start_s, full_s, end_s, s.end_s is None))
    return segs


def failed_at_s(run: RunLog) -> float | None:
    """When ``run`` ended by a failure of its current BO (:data:`FAILED_BO_REASONS`) [s], else None."""
    outcome = run.outcome
    if outcome is None or outcome.get("kind") != "failure" or outcome.get("reason") not in FAILED_BO_REASONS:
        return None
    t = outcome.get("t_s")
    return float(t) if isinstance(t, int | float) else float(run.t_s[-1])


# --- the change point ------------------------------------------------------------------------


def _ruptures() -> ModuleType:
    """The change-point library, imported on first use: it takes seconds to load (scipy), and
    the readers of labels files (:mod:`blendctl.memory.dataset`) never search a change point."""
    import ruptures

    return ruptures


def _standardised(x: np.ndarray) -> np.ndarray:
    """Each column to zero mean and unit variance within the window (constant columns to 0)."""
    x = x - x.mean(axis=0)
    sd = x.std(axis=0)
    return x / np.where(sd > 0.0, sd, 1.0)


def change_point(signal: np.ndarray, min_size: int) -> int:
    """The least-squares break of a (n, k) signal: one change in the mean of its standardised columns.

    Args:
        signal: (n, k) samples of k channels, n >= 2 * min_size.
        min_size: Fewest samples on either side of the break.

    Returns:
        Index of the first sample after the break, in ``[min_size, n - min_size]``.
    """
    rpt = _ruptures()
    x = _standardised(np.asarray(signal, dtype=np.float64))
    n = len(x)
    if n <= DECIMATE_ABOVE:
        return int(rpt.KernelCPD(kernel="linear", min_size=min_size).fit(x).predict(n_bkps=1)[0])
    # coarse: block means (not every 10th sample: the mean keeps the noise down)
    n_blocks = n // DECIMATION
    blocks = x[: n_blocks * DECIMATION].reshape(n_blocks, DECIMATION, -1).mean(axis=1)
    coarse_min = max(1, min_size // DECIMATION)
    coarse = rpt.KernelCPD(kernel="linear", min_size=coarse_min).fit(blocks).predict(n_bkps=1)[0]
    # refine at full rate: the linear kernel's cost (CostL2) of every break near the coarse one
    cost = rpt.costs.CostL2().fit(x)
    centre = coarse * DECIMATION
    lo = max(min_size, centre - 2 * DECIMATION)
    hi = min(n - min_size, centre + 2 * DECIMATION)
    candidates = range(lo, hi + 1)
    costs = [cost.error(0, b) + cost.error(b, n) for b in candidates]
    return int(candidates[int(np.argmin(costs))])


def _height(run: RunLog, t_s: float, dt_s: float) -> float:
    """Median tip height over :data:`HEIGHT_WINDOW_S` from ``t_s`` [m]."""
    i0 = int(np.searchsorted(run.t_s, t_s - 0.5 * dt_s))
    i1 = max(i0 + 1, int(np.searchsorted(run.t_s, t_s + HEIGHT_WINDOW_S - 0.5 * dt_s)))
    return float(np.median(run.fields["pqm"][i0:i1, _HEIGHT]))


def undisturbed(t_s: np.ndarray, i0: int, i1: int, spans: Sequence[tuple[float, float]]) -> np.ndarray:
    """Sample indices in ``[i0, i1)`` outside every disturbance ``(start, end)`` stretch [s],
    each extended by :data:`DISTURBANCE_SETTLE_S` after its end."""
    idx = np.arange(i0, i1)
    keep = np.ones(len(idx), dtype=bool)
    for start_s, end_s in spans:
        keep &= ~((t_s[idx] >= start_s) & (t_s[idx] < end_s + DISTURBANCE_SETTLE_S))
    return idx[keep]


def search_reach_m(recipe: Recipe, index: int) -> float | None:
    """How far from the believed goal in xy a search BO's event can lie [m] (the module
    docstring's "out of reach"), ``None`` for a BO that is no spiral search."""
    bo = recipe.bos[index]
    radius = getattr(bo, "max_radius_m", None)
    if bo.kind not in ARRIVAL_KINDS or radius is None:
        return None
    return float(radius) + recipe.simulation.randomisation.fixture_offset_m


def process_reach_m(recipe: Recipe, index: int) -> float | None:
    """The reach of the last spiral search at or before BO ``index`` [m] (:func:`search_reach_m`):
    where in xy the process's goal can lie; ``None`` before any search."""
    for i in range(index, -1, -1):
        reach = search_reach_m(recipe, i)
        if reach is not None:
            return reach
    return None


def _within_reach(run: RunLog, seg: _Segment, reach_m: float | None, dt_s: float) -> _Segment | None:
    """A failed BO's segment up to where the tip first left the process's reach of the believed
    goal (``None`` if it left before the BO was current): past it the tool is where no goal can
    be, off the part (a peg pushed off the block drops to the table, as deep as a find)."""
    if reach_m is None:
        return seg
    t = run.t_s
    i0 = int(np.searchsorted(t, seg.start_s - 0.5 * dt_s))
    i1 = int(np.searchsorted(t, seg.end_s - 0.5 * dt_s))
    pqm = run.fields["pqm"][i0 : i1 + 1]
    off = np.hypot(pqm[:, _PQM_INDEX["dist_x"]], pqm[:, _PQM_INDEX["dist_y"]]) > reach_m
    if not off.any():
        return seg
    end_s = float(t[i0 + int(np.argmax(off))]) - dt_s
    return replace(seg, end_s=end_s) if end_s > seg.full_s else None


def _label_segment(
    run: RunLog,
    seg: _Segment,
    previous: BOLabel | None,
    dt_s: float,
    disturbed: Sequence[tuple[float, float]] = (),
    reach_m: float | None = None,
) -> tuple[float, float, str]:
    """(label, search start, method) of one segment; ``disturbed``: the run's disturbance
    stretches [s], left out of the search, as the samples farther than ``reach_m`` from the
    believed goal in xy are."""
    if seg.failed:
        return seg.end_s, seg.end_s, NO_EVENT
    if seg.kind in ARRIVAL_KINDS and previous is not None and previous.kind == "establish_contact":
        touch_down = _height(run, previous.label_s, dt_s)
        if _height(run, seg.start_s, dt_s) < touch_down - ARRIVAL_DROP_M:
            return seg.start_s, seg.start_s, ON_ARRIVAL
    t = run.t_s
    min_size = max(2, round(MIN_SIZE_S / dt_s))
    i_end = int(np.searchsorted(t, seg.end_s - 0.5 * dt_s))
    search = seg.full_s + SETTLE_S if seg.full_s > seg.start_s else seg.start_s
    i0 = int(np.searchsorted(t, search - 0.5 * dt_s))
    if i_end - i0 < 2 * min_size:  # the BO ended soon after its blend: search it whole
        i0 = int(np.searchsorted(t, seg.start_s - 0.5 * dt_s))
    if i_end - i0 < 2 * min_size:
        return seg.start_s, seg.start_s, "short_segment"
    cols = [_PQM_INDEX[c] for c in CHANNELS[seg.kind]]
    kept = undisturbed(t, i0, i_end, disturbed)
    if reach_m is not None:
        pqm = run.fields["pqm"]
        off = np.hypot(pqm[kept, _PQM_INDEX["dist_x"]], pqm[kept, _PQM_INDEX["dist_y"]])
        kept = kept[off <= reach_m]
    if len(kept) < 2 * min_size:  # disturbed or out of reach nearly throughout: search it whole
        kept = np.arange(i0, i_end)
    b = change_point(run.fields["pqm"][kept][:, cols], min_size)
    return float(t[kept[b]]), float(t[i0]), "change_point"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def label_run(run: RunLog) -> RunLabels:
    """Label the end of every BO of ``run`` that has a Table II model, from its PQMs alone.

    A pure function of the loaded log: its BO events say where each segment lies, its ``pqm``
    field where the BO ended; ``true_end`` events are attached afterwards for measuring only.

    Raises:
        LogError: the log is truncated, has no ``pqm`` field of the 32 PQMs, no BO events, or no
            BO with a Table II model that became active and ended.
    """
    where = str(run.path) if run.path is not None else "<run log>"
    if run.truncated:
        raise LogError(f"{where}: truncated log (the run never closed it); only closed logs are labelled")
    pqm = run.fields.get("pqm")
    if pqm is None or pqm.ndim != 2 or pqm.shape[1] != len(PQM_NAMES):
        raise LogError(f"{where}: no 'pqm' field of the {len(PQM_NAMES)} PQMs to label from")
    if run.n_steps < 2:
        raise LogError(f"{where}: {run.n_steps} steps, too few to label")
    bo_kinds = (EventKind.BO_START, EventKind.BLEND_START, EventKind.BO_END)
    if not any(ev.get("kind") in bo_kinds for ev in run.events):
        raise LogError(f"{where}: no BO events ({', '.join(bo_kinds)}): nothing to label")
    spans = bo_timeline(run)
    segs = _segments(spans, failed_at_s(run))
    if not segs:
        with_model = ", ".join(sorted(CHANNELS))
        raise LogError(f"{where}: no BO with a Table II model ({with_model}) both became active and ended")
    dt_s = run_dt_s(run)
    disturbed = [(d.start_s, d.end_s) for d in disturbance_spans(run)]
    recipe = run_recipe(run)
    labels: dict[int, BOLabel] = {}
    for seg in segs:
        if seg.failed:
            within = _within_reach(run, seg, process_reach_m(recipe, seg.index), dt_s)
            if within is None:
                continue
            seg = within
        reach = search_reach_m(recipe, seg.index)
        label_s, search_s, method = _label_segment(
            run, seg, labels.get(seg.index - 1), dt_s, disturbed, reach
        )
        model = MODEL_FOR_KIND[seg.kind] or seg.kind  # CHANNELS holds only kinds with a model
        labels[seg.index] = BOLabel(
            seg.index, seg.kind, model, seg.start_s, seg.end_s, search_s, label_s, method, CHANNELS[seg.kind]
        )
    # measuring only: the true ends are attached after every label is fixed
    bos = tuple(replace(b, true_end_s=spans[b.index].true_end_s) for b in labels.values())
    meta: Mapping[str, str] = run.metadata
    return RunLabels(
        log=run.path.name if run.path is not None else "",
        process=meta.get("process", ""),
        position=meta.get("position", ""),
        seed=meta.get("seed", ""),
        bos=bos,
    )


# --- the labels file -------------------------------------------------------------------------


def labels_path(log_path: str | Path) -> Path:
    """Where the labels of ``log_path`` lie: ``<log>.labels.json`` beside it."""
    p = Path(log_path)
    return p.parent / f"{p.name}.labels.json"


def write_labels(log_path: str | Path, labels: RunLabels) -> Path:
    """Write ``labels`` beside the log as ``<log>.labels.json``, atomically; return that path.

    The text goes to a temporary file in the same folder, which then replaces the labels file
    in one ``os.replace``: a reader sees the old file or the new one, never half of one. The
    log is only read, for its SHA-256 (stored, so :func:`read_labels` can tell stale labels).

    Raises:
        OSError: the folder is not writable.
    """
    target = labels_path(log_path)
    log = Path(log_path)
    text = json.dumps(labels.to_json(_sha256(log) if log.is_file() else ""), indent=1) + "\n"
    write_atomic(target, text)
    return target


def read_labels(log_path: str | Path) -> RunLabels:
    """Read the labels stored beside ``log_path`` (see :func:`labels_path`).

    Raises:
        LogError: there is no labels file, it is not a valid one, or the log beside it has
            changed since it was labelled (its SHA-256 differs).
    """
    log = Path(log_path)
    path = labels_path(log)
    try:
        raw = read_limited(path, MAX_JSON_BYTES)
    except FileNotFoundError:
        raise LogError(f"{path}: no labels file for {log} (run `blendctl label {log}`)") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read the labels file ({exc.strerror or exc})") from None
    try:
        data = parse_json(raw)
    except ValueError as exc:
        raise LogError(f"{path}: not JSON ({exc})") from None
    labels = RunLabels.from_json(data, str(path))
    sha = data.get("log_sha256")
    if isinstance(sha, str) and sha and log.is_file() and _sha256(log) != sha:
        raise LogError(f"{path}: stale labels: {log} changed since it was labelled; label it again")
    return labels


# --- how far the labels are from the truth ---------------------------------------------------


@dataclass(frozen=True)
class ErrorStats:
    """Distribution of |label - true end| over the labelled BOs of one kind (or ``all``).

    Attributes:
        kind: BO kind, or ``all``.
        n: BOs with a true end.
        median_ms: Median |error| [ms].
        p95_ms: 95th percentile of |error| [ms].
        within_20ms: Share with |error| <= 20 ms.
        within_50ms: Share with |error| <= 50 ms.
    """

    kind: str
    n: int
    median_ms: float
    p95_ms: float
    within_20ms: float
    within_50ms: float


def _stats(kind: str, errors_ms: Sequence[float]) -> ErrorStats:
    a = np.abs(np.asarray(errors_ms, dtype=float))
    return ErrorStats(
        kind,
        int(a.size),
        float(np.median(a)),
        float(np.percentile(a, 95)),
        float(np.mean(a <= 20.0)),
        float(np.mean(a <= 50.0)),
    )


def error_stats(runs: Iterable[RunLabels]) -> list[ErrorStats]:
    """Per BO kind (in :data:`CHANNELS` order) and over ``all``: how far labels lie from true ends.

    BOs without a true end are left out; kinds without any are not listed (an empty list when
    no log holds a true end).
    """
    per_kind: dict[str, list[float]] = {}
    for run in runs:
        for b in run.bos:
            err = b.error_s
            if err is not None:
                per_kind.setdefault(b.kind, []).append(err * 1e3)
    order = [k for k in CHANNELS if k in per_kind] + sorted(set(per_kind) - set(CHANNELS))
    out = [_stats(k, per_kind[k]) for k in order]
    if out:
        out.append(_stats("all", [e for k in order for e in per_kind[k]]))
    return out
