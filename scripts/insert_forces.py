"""How the clearance shows in insertion: duration and contact forces of the insert BO, per log.

Usage: python scripts/insert_forces.py LOG_OR_FOLDER ... (MCAP run logs of peg-lt / peg-ht)

Per process (from the logs' metadata), over the runs whose insert BO ended: the insert BO's
duration (its start or blend start to its end), the largest lateral contact force on the peg
(the simulator's true wrench, xy), the largest axial one, and the RMS of the lateral force
while inserting; plus success counts. The forces are the truth the controller never sees,
read from the logs only.
"""

from __future__ import annotations

import argparse
import statistics
from collections import defaultdict
from pathlib import Path

import numpy as np

from blendctl.errors import LogError
from blendctl.runlog import read_run
from blendctl.timeline import find_logs


def _logs(paths: list[str]) -> list[Path]:
    """The logs named, a folder standing for every run log below it (:func:`find_logs`)."""
    return [log for p in map(Path, paths) for log in (find_logs(p) if p.is_dir() else [p])]


def main() -> None:
    """Print one line per process and position."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("logs", nargs="+")
    args = parser.parse_args()
    rows: dict[tuple[str, str, str], list[tuple[float, float, float, float]]] = defaultdict(list)
    outcomes: dict[tuple[str, str, str], list[bool]] = defaultdict(list)
    for path in _logs(args.logs):
        try:
            run = read_run(path)
        except LogError as exc:
            print(f"skipped {path}: {exc}")
            continue
        meta = run.metadata
        key = (meta["process"], meta["position"], meta["method"])
        labels = meta["bo_labels"].split(",")
        if "insert" not in labels:
            continue
        outcomes[key].append(run.outcome is not None and run.outcome["kind"] == "success")
        k = labels.index("insert")
        begin = [
            e["t_s"]
            for e in run.events
            if e.get("dst") == k or (e["kind"] == "bo_start" and e.get("index") == k)
        ]
        end = [e["t_s"] for e in run.events if e["kind"] == "bo_end" and e.get("index") == k]
        if not begin or not end:
            continue
        sel = (run.t_s >= min(begin)) & (run.t_s <= end[0])
        wrench = run.fields["wrench_true"][sel].astype(float)
        lateral = np.hypot(wrench[:, 0], wrench[:, 1])
        rows[key].append(
            (
                end[0] - min(begin),
                float(lateral.max()),
                float(np.abs(wrench[:, 2]).max()),
                float(np.sqrt((lateral**2).mean())),
            )
        )
    print(
        f"{'process':8s} {'pos':3s} {'method':8s} {'ok':>6s} {'insert s':>14s} "
        f"{'lat max N':>12s} {'ax max N':>12s} {'lat rms N':>10s}"
    )
    for key in sorted(outcomes):
        ok = outcomes[key]
        r = rows.get(key, [])
        if not r:
            print(f"{key[0]:8s} {key[1]:3s} {key[2]:8s} {sum(ok):2d}/{len(ok):<3d} (no insert ended)")
            continue
        d, lat, ax, rms = (np.array(c) for c in zip(*r, strict=True))
        print(
            f"{key[0]:8s} {key[1]:3s} {key[2]:8s} {sum(ok):2d}/{len(ok):<3d} "
            f"{d.mean():6.2f} ± {d.std():4.2f} {statistics.median(lat):6.2f} ({lat.max():4.1f}) "
            f"{statistics.median(ax):6.2f} ({ax.max():4.1f}) {statistics.median(rms):10.3f}"
        )


if __name__ == "__main__":
    main()
