"""The report's PNG plots, drawn from a :class:`~blendctl.experiments.report_tables.Report`'s rows.

* ``success.png``: success rate per variant with Wilson 95 % intervals, one panel per position,
  one bar per method (Fig. 6 compares the methods, Fig. 7 the positions).
* ``completion.png``: completion time mean +/- std per process and method beside the paper's
  Table III.
* ``tank_min.png``: each run's tank minimum (Fig. 5; the tank starts at 1 J, (25)).
* ``switching.png``: each switch's time against the BO's true end, per BO kind and method.
* ``examples/*.png``: Fig. 4 / Fig. 5 of one run per variant (:func:`~blendctl.experiments.plot.plot_run`).

matplotlib (Agg, no display) is imported only here and in :mod:`blendctl.experiments.plot`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from blendctl.experiments.report_tables import Report
from blendctl.vocabulary import BO_KINDS, Method, Outcome

METHOD_COLOURS: dict[str, str] = {
    Method.LEARNED: "tab:blue",
    Method.BASELINE: "tab:orange",
    Method.ORACLE: "tab:green",
}
"""Each campaign method's colour in every plot (others: gray)."""
DPI = 120
"""Resolution of the PNGs [dots per inch]."""

R = TypeVar("R")  # a report row type


def _colour(method: str) -> str:
    return METHOD_COLOURS.get(method, "tab:gray")


def _figure(width_in: float, height_in: float, ncols: int = 1) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, axes


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path)
    return path


def plot_success(rep: Report, path: Path) -> Path:
    """Success rate per variant and method with Wilson 95 % intervals; a panel per position."""
    positions = list(dict.fromkeys(r.position for r in rep.success))
    variants = list(dict.fromkeys(r.variant for r in rep.success))
    methods = list(dict.fromkeys(r.method for r in rep.success))
    fig, axes = _figure(max(5.0, 3.2 * len(positions)) + 1.5, 3.8, len(positions))
    width = 0.8 / max(1, len(methods))
    for ax, pos in zip(axes, positions, strict=True):
        for j, m in enumerate(methods):
            rows = {r.variant: r for r in rep.success if r.position == pos and r.method == m}
            xs = [i + (j - (len(methods) - 1) / 2) * width for i, v in enumerate(variants) if v in rows]
            rs = [rows[v] for v in variants if v in rows]
            rates = [r.rate for r in rs]
            err = [[r.rate - r.ci_low for r in rs], [r.ci_high - r.rate for r in rs]]
            ax.bar(xs, rates, width, color=_colour(m), label=m, yerr=err, capsize=3, ecolor="black")
            for x, r in zip(xs, rs, strict=True):
                ax.text(x, 0.02, f"{r.successes}/{r.n}", ha="center", va="bottom", fontsize=7, rotation=90)
        ax.set_title(f"position {pos}")
        ax.set_xticks(range(len(variants)), variants, rotation=20)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate")
        ax.grid(axis="y", alpha=0.3)
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="method")
    fig.suptitle("Success rate, Wilson 95 % intervals (cf. paper Fig. 6, Fig. 7)")
    return _save(fig, path)


def plot_completion(rep: Report, path: Path) -> Path:
    """Completion time mean +/- std per process and method, the paper's Table III beside it."""
    rows = [r for r in rep.completion if r.grouping.startswith("process")]
    fig, axes = _figure(7.0, 3.8)
    ax = axes[0]
    labels = [f"{r.process}\n{r.method}" for r in rows]
    xs = list(range(len(rows)))
    ours = [r.mean_s or 0.0 for r in rows]
    ours_err = [r.std_s or 0.0 for r in rows]
    ax.bar(
        [x - 0.2 for x in xs],
        ours,
        0.4,
        yerr=ours_err,
        capsize=3,
        color=[_colour(r.method) for r in rows],
        label="this simulation (successful runs)",
    )
    paper = [r.paper_mean_s for r in rows]
    if any(p is not None for p in paper):
        ax.bar(
            [x + 0.2 for x, p in zip(xs, paper, strict=True) if p is not None],
            [p for p in paper if p is not None],
            0.4,
            yerr=[r.paper_std_s for r in rows if r.paper_mean_s is not None],
            capsize=3,
            color="white",
            edgecolor="black",
            hatch="//",
            label="paper, Table III",
        )
    for x, r in zip(xs, rows, strict=True):
        ax.text(x - 0.2, 0.5, f"n={r.n_success}", ha="center", fontsize=7, rotation=90, va="bottom")
    ax.set_xticks(xs, labels, fontsize=8)
    ax.set_ylabel("completion time [s]")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Completion time, mean +/- std (cf. paper Table III)")
    return _save(fig, path)


def _groups(
    rows: Sequence[R],
    key: Callable[[R], tuple[str, str]],
    value: Callable[[R], float | None],
    keys: list[tuple[str, str]],
) -> list[tuple[str, str, list[float]]]:
    """(label, method, the non-missing values of the rows whose ``key`` is theirs) for each key."""
    groups = []
    for k, m in keys:
        values = [value(r) for r in rows if key(r) == (k, m)]
        groups.append((k, m, [v for v in values if v is not None]))
    return groups


def _strip(ax: Any, groups: list[tuple[str, str, list[float]]]) -> None:
    """One column of points per (label, method) group, jittered deterministically."""
    for i, (_label, method, values) in enumerate(groups):
        n = len(values)
        xs = [i + (0.3 * ((k * 0.618) % 1.0) - 0.15) for k in range(n)]
        ax.scatter(xs, values, s=12, color=_colour(method), alpha=0.8, edgecolors="none")
    ax.set_xticks(range(len(groups)), [f"{g[0]}\n{g[1]}" for g in groups], fontsize=7, rotation=30)


def plot_tank(rep: Report, path: Path) -> Path:
    """Every run's tank minimum per variant and method (Fig. 5's question: does it stay above 0?)."""
    keys = list(dict.fromkeys((r.variant, r.method) for r in rep.runs))
    groups = _groups(rep.runs, lambda r: (r.variant, r.method), lambda r: r.tank_min_j, keys)
    fig, axes = _figure(max(6.0, 0.6 * len(groups) + 2), 3.8)
    ax = axes[0]
    _strip(ax, groups)
    ax.axhline(0.0, color="red", lw=1, label="empty (valve closes)")
    ax.axhline(1.0, color="gray", lw=0.8, ls="--", label="E_tank(0) = 1 J")
    ax.set_ylabel("tank minimum of the run [J]")
    ax.set_ylim(min(-0.05, *(min(g[2], default=0.0) for g in groups)), 1.1)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Energy tank minimum per run (cf. paper Fig. 5)")
    return _save(fig, path)


def plot_switching(rep: Report, path: Path) -> Path:
    """Switch minus true end of every BO with a true end, per BO kind and method (symlog ms)."""
    methods = list(dict.fromkeys(r.method for r in rep.speed or rep.switches))
    judged = [r for r in rep.switches if r.has_truth]  # move-to-pose has no true end to compare
    keys = sorted(
        dict.fromkeys((r.bo_kind, r.method) for r in judged),
        key=lambda k: (
            BO_KINDS.index(k[0]) if k[0] in BO_KINDS else 99,
            methods.index(k[1]) if k[1] in methods else 99,
        ),
    )
    groups = _groups(judged, lambda r: (r.bo_kind, r.method), lambda r: r.delay_ms, keys)
    fig, axes = _figure(max(6.0, 0.6 * len(groups) + 2), 4.0)
    ax = axes[0]
    _strip(ax, groups)
    for i, (k, m, _v) in enumerate(groups):
        n_none = sum(1 for r in rep.switches if (r.bo_kind, r.method) == (k, m) and r.delay_ms is None)
        if n_none:
            ax.annotate(
                f"{n_none} premature\n(no true end)",
                (i, 0),
                fontsize=6,
                ha="center",
                va="top",
                xytext=(0, -12),
                textcoords="offset points",
                color="red",
            )
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_ylabel("switch - true end [ms] (> 0 late)")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("When each BO switched against its true end (learned: the detector's fire)")
    return _save(fig, path)


def plot_examples(rep: Report, out: Path) -> list[Path]:
    """Fig. 4 / Fig. 5 of one run per variant: its first successful learned run (else its first run)."""
    from blendctl.experiments.plot import plot_run

    paths = []
    for variant in dict.fromkeys(r.variant for r in rep.runs):
        runs = [r for r in rep.runs if r.variant == variant]
        pick = next((r for r in runs if r.method == Method.LEARNED and r.outcome == Outcome.SUCCESS), runs[0])
        log = Path(rep.folder) / pick.log
        name = f"{variant}-{pick.position}-{pick.method}-s{pick.seed}.png"
        paths.append(plot_run(log, out / "examples" / name))
    return paths


def plot_report(rep: Report, out: Path) -> list[Path]:
    """Write every plot of the report into ``out`` (one example run per variant in ``examples/``)."""
    paths = [plot_success(rep, out / "success.png")]
    if rep.completion:
        paths.append(plot_completion(rep, out / "completion.png"))
    if rep.runs:
        paths.append(plot_tank(rep, out / "tank_min.png"))
    if rep.switches:
        paths.append(plot_switching(rep, out / "switching.png"))
    return paths + plot_examples(rep, out)
