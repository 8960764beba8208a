"""Per-run plots: the paper's Fig. 4 / Fig. 5 view of one run log, as one PNG.

Stacked panels on a shared time axis [s]:

a) the blend weights w_BO of every BO, (16)-(19) (Fig. 4a);
b) the tool's kinetic energy E_KE, (8) (Fig. 4b);
c) its potential energy E_PE relative to the execution position, (9) (Fig. 4c);
d) the energy tank E_tank of (25), with the zero line and its minimum (Fig. 5);
e) only for runs with a detector: its raw output y_hat, the moving average of Table II and the
   BO's threshold delta, (10)-(13).

Every panel carries the same marks, from the log's BO timeline (:mod:`blendctl.timeline`): BO
boundaries (``bo_start``, ``blend_start``, ``blend_end``) as thin grey lines with the blends
shaded, each BO's switching decision (``bo_end``, labelled by its ``cause``: a detector fire, a
pose reached, a position threshold, the oracle's true end, ...) and the ground-truth BO ends
(``true_end``), and the post-roll hold shaded after ``process_end``.

Lines are min/max decimated to at most ``max_points`` points: every bucket of samples keeps
its smallest and largest value (and a NaN if it holds one), so spikes (a contact onset in E_KE,
the tank's dip) and gaps survive. It draws on a bare :class:`~matplotlib.figure.Figure` (Agg
canvas), never through pyplot's global state.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from blendctl.errors import BlendctlError, LogError
from blendctl.recipe import Recipe
from blendctl.runlog import RunLog, read_run
from blendctl.timeline import BOSpan, bo_timeline, process_end_s, run_recipe
from blendctl.vocabulary import END_CAUSE_WORDS, PQM_NAMES, EndCause, EventKind, Outcome

WIDTH_IN = 11.0
"""Figure width [in]."""
PANEL_HEIGHT_IN = 1.9
"""Height of one panel [in]."""
TITLE_HEIGHT_IN = 0.9
"""Height reserved for the title and the time axis label [in]."""
DPI = 110
"""Resolution of the PNG [dots per inch]; the image is ``figure_size_px(n_panels)``."""

_REQUIRED_FIELDS = ("pqm", "weights", "tank")
_E_KE = PQM_NAMES.index("e_ke")
_E_PE = PQM_NAMES.index("e_pe")
# Marks lie under the data lines (zorder 2); a true end is drawn over a switch at the same time.
_BOUNDARY: dict[str, Any] = {"color": "0.55", "lw": 0.7, "ls": "-", "zorder": 1.2}
_SWITCH: dict[str, Any] = {"color": "tab:red", "lw": 1.3, "ls": "-", "zorder": 1.4}
_SWITCH_LS: dict[str | None, Any] = {
    EndCause.DETECTOR: "-",
    EndCause.THRESHOLD: "-",
    EndCause.TRUE_END: "-",
    EndCause.POSE_REACHED: (0, (6, 2)),
    EndCause.RISEN_ABOVE: (0, (1, 1.5)),
    EndCause.SETTLED: (0, (4, 1, 1, 1)),
}
"""Line style of a BO end by its cause: solid for the switching method's own decision, dashed
or dotted for a recipe condition; an unknown or unlogged cause is drawn solid."""
_TRUE_END: dict[str, Any] = {"color": "black", "lw": 1.1, "ls": (0, (3, 2)), "zorder": 1.6}
_RECOVERY: dict[str, Any] = {"color": "tab:green", "lw": 2.0, "ls": "-", "zorder": 1.7}
_DISTURBANCE: dict[str, Any] = {"color": "tab:purple", "lw": 1.4, "ls": "-.", "zorder": 1.7}
_REFLEX: dict[str, Any] = {"color": "tab:red", "lw": 2.0, "ls": ":", "zorder": 1.7}
_BLEND_SHADE: dict[str, Any] = {"color": "tab:blue", "alpha": 0.10, "lw": 0, "zorder": 0.5}
_HOLD_SHADE: dict[str, Any] = {"color": "0.5", "alpha": 0.12, "lw": 0, "zorder": 0.5}
_Line = Callable[..., None]
"""Draws one decimated line on an axes: ``line(ax, y, **style)``."""
_BO_COLORS = ("C0", "C1", "C2", "C4", "C5", "C6", "C8", "C9", "C7")  # tab10 without red: red marks a switch


def figure_size_px(n_panels: int) -> tuple[int, int]:
    """(width, height) in pixels of a plot with ``n_panels`` stacked panels."""
    return round(WIDTH_IN * DPI), round((TITLE_HEIGHT_IN + PANEL_HEIGHT_IN * n_panels) * DPI)


def decimate(t: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation of one line to at most ``max_points`` points, in time order.

    The samples are cut into ``max_points // 3`` equal buckets; each keeps its smallest and
    largest value and, if it holds NaN samples, its first NaN, so that a gap in the line (no
    detector output between two BOs) stays a gap instead of becoming a slope.

    Args:
        t: (N,) sample times [s].
        y: (N,) values.
        max_points: Upper bound on the points returned (>= 3).
    """
    if max_points < 3:
        raise ValueError(f"max_points must be at least 3, got {max_points}")
    n = y.shape[0]
    if n <= max_points:
        return t, y
    size = math.ceil(n / (max_points // 3))
    n_buckets = math.ceil(n / size)
    idx = np.minimum(np.arange(n_buckets * size), n - 1).reshape(n_buckets, size)
    nan = np.isnan(y)
    base = idx[:, 0]
    lo = base + np.where(nan, np.inf, y)[idx].argmin(axis=1)
    hi = base + np.where(nan, -np.inf, y)[idx].argmax(axis=1)
    first_nan = base + nan[idx].argmax(axis=1)
    keep = np.unique(np.concatenate((lo, hi, first_nan[nan[first_nan]])))
    return t[keep], y[keep]


def run_title(run: RunLog) -> str:
    """Title of a run's plot: process, position, method, seed, outcome and reason (or truncation)."""
    m = run.metadata
    head = (
        f"{m.get('process', '?')} at {m.get('position', '?')}, {m.get('method', '?')} switching, "
        f"seed {m.get('seed', '?')}"
    )
    out = run.outcome
    if out is None:
        verdict = "no outcome event"
        if run.truncated:
            upto = float(run.t_s[-1]) if run.n_steps else 0.0
            verdict = f"TRUNCATED log (killed run): no outcome, steps up to {upto:.2f} s readable"
    else:
        reason = str(out.get("reason", ""))
        verdict = out["kind"] if reason in ("", out["kind"]) else f"{out['kind']}: {reason}"
        if out["kind"] != Outcome.SUCCESS and out.get("detail"):
            verdict += f" ({out['detail']})"
        if run.truncated:
            verdict += " [TRUNCATED log]"
    return textwrap.fill(f"{head} - {verdict}", width=130)


def plot_run(log: RunLog | Path | str, out_png: Path, *, max_points: int = 4000) -> Path:
    """Draw one run's Fig. 4 / Fig. 5 view (weights, E_KE, E_PE, tank, detector) as a PNG.

    Args:
        log: A loaded run log, or the path of its MCAP file; a file is read with
            ``allow_truncated=True`` so that a killed run still plots (the title says so).
        out_png: PNG to write (always PNG, whatever the suffix); its parent folder is created.
        max_points: At most this many points per line (min/max decimation, see
            :func:`decimate`); >= 100.

    Returns:
        ``out_png``.

    Raises:
        LogError: The file is not a readable run log, has no steps, lacks the ``pqm``,
            ``weights`` or ``tank`` fields (or has them in the wrong width), or holds no recipe
            that validates (:func:`blendctl.timeline.run_recipe`).
        BlendctlError: ``max_points`` is below 100, or the PNG cannot be written.
    """
    if max_points < 100:
        raise BlendctlError(f"max_points must be at least 100, got {max_points}")
    run = log if isinstance(log, RunLog) else read_run(Path(log), allow_truncated=True)
    _check(run)
    recipe = run_recipe(run)
    timeline = bo_timeline(run)
    out_png = Path(out_png)
    t = run.t_s
    n_bos = run.fields["weights"].shape[1]
    labels = [s.label for s in timeline]
    if len(labels) != n_bos or not all(labels):
        labels = [f"BO {i}" for i in range(n_bos)]
    detector = run.fields.get("detector")
    has_detector = detector is not None and detector.shape[1] >= 1 and bool(np.isfinite(detector).any())
    n_panels = 5 if has_detector else 4

    fig = Figure(
        figsize=(WIDTH_IN, TITLE_HEIGHT_IN + PANEL_HEIGHT_IN * n_panels), dpi=DPI, layout="constrained"
    )
    axes: list[Axes] = list(fig.subplots(n_panels, 1, sharex=True, squeeze=False)[:, 0])
    fig.suptitle(run_title(run), fontsize=11)

    def line(ax: Axes, y: np.ndarray, **style: Any) -> None:
        ax.plot(*decimate(t, np.asarray(y, dtype=float), max_points), **style)

    # a) blend weights w_BO, (16)-(19)
    ax = axes[0]
    for i in range(n_bos):
        color = _BO_COLORS[i % len(_BO_COLORS)]
        line(ax, run.fields["weights"][:, i], lw=1.6, color=color, label=labels[i].replace("_", " "))
    ax.set_ylim(-0.05, 1.1)
    ax.set_ylabel("$w_{BO}$ [-]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="BO", title_fontsize=8)
    # b), c) the tool's energies (8), (9), columns of the PQM vector s_t of (7)
    line(axes[1], run.fields["pqm"][:, _E_KE], lw=1.0, color="tab:orange")
    axes[1].set_ylabel("$E_{KE}$ [J]")
    line(axes[2], run.fields["pqm"][:, _E_PE], lw=1.0, color="tab:green")
    axes[2].set_ylabel("$E_{PE}$ [J]")
    # d) the energy tank (25), Fig. 5
    _tank_panel(axes[3], t, run.fields["tank"][:, 0], line)
    # e) the detector (10)-(13), learned switching only
    if detector is not None and has_detector:
        _detector_panel(axes[4], run, recipe, detector, line)

    marks = _mark_events(axes, run, timeline)
    if marks:
        axes[1].legend(
            handles=marks,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            fontsize=8,
            title="marks",
            title_fontsize=8,
        )
    panel_titles = (
        "a) blend weights, (16)-(19) (Fig. 4a)",
        "b) kinetic energy of the tool, (8) (Fig. 4b)",
        "c) potential energy of the tool above the execution position, (9) (Fig. 4c)",
        "d) energy tank, (25) (Fig. 5)",
        "e) switching detector, (10)-(13): BiLSTM output, moving average, threshold (Table II)",
    )
    for ax, name in zip(axes, panel_titles, strict=False):
        ax.set_title(name, loc="left", fontsize=8.5, pad=3)
        ax.grid(True, alpha=0.25, lw=0.5)
        ax.margins(x=0.0)
    axes[-1].set_xlabel("time [s]")
    if t[-1] > t[0]:
        axes[-1].set_xlim(float(t[0]), float(t[-1]))

    try:
        out_png.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out_png, format="png")
    except OSError as e:
        raise BlendctlError(f"{out_png}: cannot write the plot ({e.strerror or e})") from None
    return out_png


def _check(run: RunLog) -> None:
    """Raise :class:`LogError` if ``run`` lacks what the plot needs."""
    where = str(run.path) if run.path is not None else "run log"
    missing = [name for name in _REQUIRED_FIELDS if name not in run.fields]
    if missing:
        raise LogError(f"{where}: not a blendctl trial log, it lacks the step field(s) {', '.join(missing)}")
    if run.n_steps == 0:
        raise LogError(f"{where}: no step records to plot" + (" (truncated log)" if run.truncated else ""))
    if run.fields["pqm"].shape[1] != len(PQM_NAMES):
        raise LogError(f"{where}: pqm has {run.fields['pqm'].shape[1]} columns, expected {len(PQM_NAMES)}")
    if run.fields["tank"].shape[1] < 1 or run.fields["weights"].shape[1] < 1:
        raise LogError(f"{where}: empty tank or weights field")


def _detector_panel(ax: Axes, run: RunLog, recipe: Recipe, detector: np.ndarray, line: _Line) -> None:
    """Raw y_hat, its moving average and the current BO's threshold delta, (10)-(13), Table II."""
    line(ax, detector[:, 0], lw=2.4, color="0.65", label=r"raw $\hat y$")
    if detector.shape[1] >= 2:
        line(ax, detector[:, 1], lw=1.2, color="tab:purple", label="moving average")
    threshold = _threshold_per_step(run, recipe, run.fields["weights"].shape[1])
    if threshold is not None:
        line(ax, threshold, lw=1.0, color="tab:red", ls="--", label=r"threshold $\delta$")
    ax.set_ylim(-0.05, 1.1)
    ax.set_ylabel("detector [-]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)


def _tank_panel(ax: Axes, t: np.ndarray, energy_j: np.ndarray, line: _Line) -> None:
    """E_tank of (25) with the zero line and the minimum annotated (Fig. 5)."""
    line(ax, energy_j, lw=1.2, color="tab:blue")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_ylabel("$E_{tank}$ [J]")
    finite = np.isfinite(energy_j)
    if not finite.any():
        return
    i = int(np.flatnonzero(finite)[np.argmin(energy_j[finite])])
    e_min, e_max = float(energy_j[i]), float(np.max(energy_j[finite]))
    span = max(e_max - min(e_min, 0.0), 1e-3)
    ax.set_ylim(min(e_min, 0.0) - 0.08 * span, e_max + 0.25 * span)
    right_half = t[-1] > t[0] and (t[i] - t[0]) > 0.6 * (t[-1] - t[0])
    ax.annotate(
        f"min {e_min:.3f} J at {t[i]:.2f} s",
        xy=(float(t[i]), e_min),
        xytext=(-12 if right_half else 12, -4),
        textcoords="offset points",
        ha="right" if right_half else "left",
        va="top",
        fontsize=8,
        arrowprops={"arrowstyle": "-", "color": "0.3", "lw": 0.6},
    )
    ax.plot([t[i]], [e_min], "o", ms=4, color="tab:blue")


def _threshold_per_step(run: RunLog, recipe: Recipe, n_bos: int) -> np.ndarray | None:
    """The current BO's detector threshold delta (Table II) per step, NaN where it has none.

    Read from the log's recipe; ``None`` if the log has no ``active_bo`` field or the recipe
    does not fit the log.
    """
    if "active_bo" not in run.fields or len(recipe.bos) != n_bos:
        return None
    by_bo = [bo.termination.learned.threshold if bo.termination.learned else math.nan for bo in recipe.bos]
    table = np.array([*by_bo, math.nan])  # index n_bos: the post-roll hold
    active = run.fields["active_bo"][:, 0]
    idx = np.where(np.isfinite(active), active, n_bos).astype(int).clip(0, n_bos)
    return table[idx]


def end_label(cause: str | None) -> str:
    """The legend entry of a BO end (``bo_end``) by its ``cause``: ``BO end: detector fire``, ...;
    a log written before bo_end named its cause says so."""
    try:
        return f"BO end: {END_CAUSE_WORDS[EndCause(cause or '')]}"
    except ValueError:
        return "BO end (cause not logged)" if cause is None else f"BO end: {cause}"


def _mark_events(axes: Sequence[Axes], run: RunLog, timeline: Sequence[BOSpan]) -> list[Line2D | Patch]:
    """Draw the BO timeline's marks on every panel; return legend handles for the kinds present."""
    t_end = float(run.t_s[-1])
    spans: list[tuple[float, float, dict[str, Any]]] = []
    lines: list[tuple[float, dict[str, Any]]] = []
    seen: set[str] = set()
    causes: dict[str | None, dict[str, Any]] = {}  # the BO ends' causes, in order of appearance
    for bo in timeline:
        if bo.start_s is None:
            continue
        lines.append((bo.start_s, _BOUNDARY))  # its bo_start, or the blend_start into it
        if bo.blended_in:
            seen.add(EventKind.BLEND_START)
            end_s = t_end if bo.current_s is None else bo.current_s  # the log may end inside a blend
            if bo.current_s is not None:
                lines.append((bo.current_s, _BOUNDARY))
            spans.append((bo.start_s, end_s, _BLEND_SHADE))
        else:
            seen.add(EventKind.BO_START)
        if bo.end_s is not None:
            style = _SWITCH | {"ls": _SWITCH_LS.get(bo.end_cause, "-")}
            causes.setdefault(bo.end_cause, style)
            lines.append((bo.end_s, style))
    for bo in timeline:  # the truth may come late (after the switch): marked wherever it lies
        if bo.true_end_s is not None:
            seen.add(EventKind.TRUE_END)
            lines.append((bo.true_end_s, _TRUE_END))
    hold_s = process_end_s(run)
    if hold_s is not None:
        seen.add(EventKind.PROCESS_END)
        spans.append((hold_s, t_end, _HOLD_SHADE))
    for ev in run.events:  # recoveries, disturbances and reflexes: straight from their events
        if ev.get("kind") == EventKind.RECOVERY:
            seen.add(EventKind.RECOVERY)
            lines.append((float(ev["t_s"]), _RECOVERY))
        elif ev.get("kind") == EventKind.DISTURBANCE:
            seen.add(EventKind.DISTURBANCE)
            lines.append((float(ev["t_s"]), _DISTURBANCE))
        elif ev.get("kind") == EventKind.REFLEX:
            seen.add(EventKind.REFLEX)
            lines.append((float(ev["t_s"]), _REFLEX))
    lines.sort(key=lambda mark: mark[0])  # in time order, as the events were logged
    for ax in axes:
        for a, b, style in spans:
            ax.axvspan(a, b, **style)
        for ts, style in lines:
            ax.axvline(ts, **style)
    boundary = " / ".join(
        name
        for name, kind in (("BO start", EventKind.BO_START), ("blend start, end", EventKind.BLEND_START))
        if kind in seen
    )
    handles: list[Line2D | Patch] = []
    if boundary:
        handles.append(Line2D([], [], **_BOUNDARY, label=boundary))
    if EventKind.BLEND_START in seen:
        handles.append(Patch(**_BLEND_SHADE, label="blend"))
    for cause, style in causes.items():
        handles.append(Line2D([], [], **style, label=end_label(cause)))
    if EventKind.TRUE_END in seen:
        handles.append(Line2D([], [], **_TRUE_END, label="true BO end"))
    if EventKind.PROCESS_END in seen:
        handles.append(Patch(**_HOLD_SHADE, label="post-roll hold"))
    if EventKind.RECOVERY in seen:
        handles.append(Line2D([], [], **_RECOVERY, label="recovery (back to an earlier BO)"))
    if EventKind.DISTURBANCE in seen:
        handles.append(Line2D([], [], **_DISTURBANCE, label="disturbance (shift, push)"))
    if EventKind.REFLEX in seen:
        handles.append(Line2D([], [], **_REFLEX, label="reflex (the robot stops and holds)"))
    return handles
