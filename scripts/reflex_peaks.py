"""The peaks of the sensed f_ext per axis, raw and through the reflex's filter, per log.

Usage: python scripts/reflex_peaks.py LOG_OR_FOLDER ... [--filter-s 0.01]

How the reflex's default thresholds were chosen (docs/disturbances.md, "The reflex"): run every
process at the training positions (never at A or B), e.g.
``blendctl run screw-small --pos T1 --switch oracle --seed 1000``, and read here, per log, the
largest |f_ext| on each axis after the tare window (the estimate the controller sees, the log's
``wrench_ext_est``), raw and through :class:`~blendctl.control.reflex.CollisionReflex`'s low-pass,
and the BO during which the filtered z peak fell.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from blendctl.control.reflex import lowpass, lowpass_gain
from blendctl.errors import LogError
from blendctl.recipe import parse_recipe
from blendctl.runlog import read_run
from blendctl.timeline import find_logs


def _logs(paths: list[str]) -> list[Path]:
    """The logs named, a folder standing for every run log below it (:func:`find_logs`)."""
    return [log for p in map(Path, paths) for log in (find_logs(p) if p.is_dir() else [p])]


def main() -> None:
    """Print one line per log."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("logs", nargs="+")
    parser.add_argument("--filter-s", type=float, default=0.01, help="T_f of the low-pass [s]")
    args = parser.parse_args()
    for path in _logs(args.logs):
        try:
            run = read_run(path)
        except LogError as exc:
            print(f"{path}: skipped ({exc})")
            continue
        meta = run.metadata
        sim = parse_recipe(meta["recipe_yaml"], str(path)).simulation
        t, raw = run.t_s, np.asarray(run.fields["wrench_ext_est"], dtype=float)
        gain, y = lowpass_gain(float(meta["dt_s"]), args.filter_s), np.zeros(6)
        filtered = np.empty_like(raw)
        for k, sample in enumerate(raw):
            lowpass(y, sample, gain)
            filtered[k] = y
        after = t >= sim.tare_window_s[1]  # the tare is subtracted from here on
        labels = [*meta["bo_labels"].split(","), "hold"]
        active = np.asarray(run.fields["active_bo"], dtype=float).ravel()[after].astype(int)
        k_z = int(np.argmax(np.abs(filtered[after, 2])))
        peak_raw, peak_f = np.abs(raw[after]).max(axis=0), np.abs(filtered[after]).max(axis=0)
        outcome = run.outcome["reason"] if run.outcome else "?"
        print(
            f"{meta['process']:12s} {meta['position']:3s} {outcome:22s} "
            f"raw F {np.round(peak_raw[:3], 1).tolist()} M {np.round(peak_raw[3:], 2).tolist()} | "
            f"filtered F {np.round(peak_f[:3], 1).tolist()} M {np.round(peak_f[3:], 2).tolist()} "
            f"(z peak in {labels[min(active[k_z], len(labels) - 1)]})"
        )


if __name__ == "__main__":
    main()
