"""Tune the position-threshold baseline as the paper did: once, at position A (Sec. III.B.4).

Usage: python scripts/tune_baseline.py [VARIANT ...] [--seeds 101-105] [--workers 2] [--write | --check]

Only the tuning seeds are used (default 101-105, disjoint from the evaluation seeds 1-10), only
at position A, and the baseline sees only what it sees when it runs: the robot's own measured
tool-tip position. Per variant:

1. **Teach.** The process runs at A under the oracle on every tuning seed, as an engineer would
   jog it through once per part; at each BO's true end the script reads the tip position the
   robot itself reports (the log's PQMs, never the simulator's truth) along the threshold's axis,
   relative to its origin (the believed position, or the BO's own target).
2. **Candidates.** Per BO with a true end event (every kind but move-to-pose, whose threshold is
   its recipe tolerance), the 0, 25, 50, 75 and 100 % quantiles of the taught values, in 10 um.
3. **Choose, BO by BO in sequence order.** Each candidate runs the process at A on every tuning
   seed with the baseline (hard switch, thresholds chosen so far) up to that BO and the oracle
   after it, the run cut after the next BO. Score: runs in which no BO up to this one failed
   (ended early, timed out, faulted). The best score wins; among ties the middle candidate
   (the most margin on both sides).

The axis, origin and direction of every threshold stay as the recipe has them; only ``value_m``
is tuned. ``--write`` puts the chosen values into the recipes (the YAML text is edited in place,
comments kept); ``--check`` exits 1 if the recipes differ from what the tuning chooses.
The tuning is deterministic: rerunning it reproduces the same thresholds.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from blendctl import recipe as rc
from blendctl.executor import TrialResult, run_trial
from blendctl.recipe import load_recipe, resolve_process
from blendctl.runlog import read_run
from blendctl.sim.truth import GroundTruth
from blendctl.state import F64
from blendctl.switching.base import SwitchingPolicy, SwitchInput, bo_final_target
from blendctl.switching.baseline import AXES, BaselinePolicy
from blendctl.switching.oracle import OraclePolicy
from blendctl.vocabulary import EVALUATION_SEEDS, TRUE_END_FLAG, Method

VARIANTS = ("usb", "peg-lt", "peg-ht", "screw-small", "screw-big")
QUANTILES = (0.0, 0.25, 0.5, 0.75, 1.0)
RESOLUTION_M = 1e-5


class _BaselineUpTo(SwitchingPolicy):
    """The baseline for BOs up to ``last`` (hard switch), the oracle after it."""

    name = Method.BASELINE
    blends = False

    def __init__(self, truth: GroundTruth, last: int) -> None:
        self._baseline, self._oracle = BaselinePolicy(), OraclePolicy(truth)
        self._last, self._index = last, 0

    def bo_started(self, index: int, bo: rc.BO) -> None:
        self._index = index

    def done(self, inp: SwitchInput, start_position: F64) -> bool:
        policy = self._baseline if self._index <= self._last else self._oracle
        return policy.done(inp, start_position)


def _with_values(recipe: rc.Recipe, values: dict[int, float], keep: int | None = None) -> rc.Recipe:
    """The recipe with baseline ``value_m`` replaced per BO index, cut to its first ``keep`` BOs."""
    data = recipe.model_dump(mode="json")
    for index, value in values.items():
        data["bos"][index]["termination"]["baseline"]["value_m"] = value
    if keep is not None:
        data["bos"] = data["bos"][:keep]
    return rc.Recipe.model_validate(data)


def _run(job: tuple[rc.Recipe, str, int, int | None, str]) -> TrialResult:
    """One trial at A: the oracle (``last`` None) or the baseline up to BO ``last``."""
    recipe, text, seed, last, log = job
    factory = None if last is None else (lambda truth: _BaselineUpTo(truth, last))
    return run_trial(
        recipe, text, "A", Method.ORACLE if last is None else Method.BASELINE, seed, Path(log), None, factory
    )


def _taught(recipe: rc.Recipe, result: TrialResult) -> dict[int, float]:
    """Per tuned BO, the measured tip coordinate at its (true) end along its threshold's axis."""
    run = read_run(result.log)
    goal = np.asarray([float(v) for v in run.metadata["goal_position_m"].split(",")])
    ends = {e["index"]: e["t_s"] for e in run.events if e["kind"] == "bo_end"}
    starts = {e["index"]: e["t_s"] for e in run.events if e["kind"] == "bo_start"}
    starts.update({e["dst"]: e["t_s"] for e in run.events if e["kind"] == "blend_start"})
    out = {}
    for index, bo in enumerate(recipe.bos):
        th = bo.termination.baseline
        if th is None or bo.kind not in TRUE_END_FLAG or index not in ends:
            continue
        tip = run.fields["pqm"][int(np.searchsorted(run.t_s, ends[index])), :3].astype(float)
        if th.relative_to == "position":
            origin = goal
        else:  # the BO's own target, from where it started (its start or its blend's start)
            start_tip = run.fields["pqm"][int(np.searchsorted(run.t_s, starts[index])), :3].astype(float)
            origin = bo_final_target(bo, goal, start_tip)
        rel = (tip - origin)[AXES[th.axis]]
        out[index] = float(rel[0]) if len(rel) == 1 else float(np.linalg.norm(rel))
    return out


def _passed(result: TrialResult, last: int, whole: bool) -> bool:
    """No BO up to ``last`` failed: the process succeeded or, when cut short after the BO that
    follows ``last`` (``whole`` False), that BO ended too (a premature end of ``last`` would have
    been caught while it ran)."""
    if whole:
        return result.success
    return result.reason in ("success", "process_not_complete") and len(result.bo_end_times_s) > last


def tune(variant: str, seeds: list[int], pool: ProcessPoolExecutor, tmp: Path) -> dict[int, float]:
    """Thresholds chosen for ``variant`` (BO index -> value_m), with a printed account."""
    path = resolve_process(variant)
    recipe, text = load_recipe(path), path.read_text(encoding="utf-8")
    jobs = [(recipe, text, s, None, str(tmp / f"{variant}-teach-{s}.mcap")) for s in seeds]
    teach = list(pool.map(_run, jobs))
    taught: dict[int, list[float]] = {}
    for result in teach:
        if not result.success:
            print(f"  teach seed {result.seed}: oracle {result.reason} ({result.detail}); skipped")
            continue
        for index, value in _taught(recipe, result).items():
            taught.setdefault(index, []).append(value)
    chosen: dict[int, float] = {}
    for index in sorted(taught):
        bo = recipe.bos[index]
        values = np.asarray(taught[index])
        candidates = sorted(
            {round(float(np.quantile(values, q)) / RESOLUTION_M) * RESOLUTION_M for q in QUANTILES}
        )
        keep = min(index + 2, len(recipe.bos))
        runs = []
        for c, value in enumerate(candidates):
            trial = _with_values(recipe, {**chosen, index: value}, keep)
            runs += [(trial, text, s, index, str(tmp / f"{variant}-{index}-{c}-{s}.mcap")) for s in seeds]
        results = list(pool.map(_run, runs))
        n, whole = len(seeds), keep == len(recipe.bos)
        scores = [
            sum(_passed(r, index, whole) for r in results[c * n : (c + 1) * n])
            for c in range(len(candidates))
        ]
        best = max(scores)
        tied = [c for c, sc in enumerate(scores) if sc == best]
        pick = tied[len(tied) // 2]
        chosen[index] = candidates[pick]
        th = bo.termination.baseline
        assert th is not None
        print(
            f"  BO {index} {bo.label:18s} {th.axis} {th.op} (from {th.relative_to}): taught "
            f"{values.min() * 1e3:+.3f}..{values.max() * 1e3:+.3f} mm; candidates "
            + ", ".join(
                f"{v * 1e3:+.2f} mm {sc}/{len(seeds)}" for v, sc in zip(candidates, scores, strict=True)
            )
            + f" -> {chosen[index] * 1e3:+.2f} mm"
        )
    return chosen


_BASELINE_LINE = re.compile(r"^(\s*baseline:\s*\{.*value_m:\s*)([-+0-9.eE]+)(\s*\}.*)$")


def _recipe_lines(path: Path) -> tuple[list[str], list[int]]:
    """The recipe's lines and the line numbers of its BOs' ``baseline: {...}`` entries, in BO order."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    return lines, [i for i, line in enumerate(lines) if _BASELINE_LINE.match(line)]


def write_values(variant: str, chosen: dict[int, float]) -> None:
    """Put the chosen values into the recipe file (its BO k's baseline is the k-th baseline line)."""
    path = resolve_process(variant)
    recipe = load_recipe(path)
    lines, at = _recipe_lines(path)
    with_baseline = [i for i, bo in enumerate(recipe.bos) if bo.termination.baseline is not None]
    if len(at) != len(with_baseline):
        raise SystemExit(f"{path}: write baselines in flow style, one line each ({len(at)} found)")
    for line_no, index in zip(at, with_baseline, strict=True):
        if index in chosen:
            m = _BASELINE_LINE.match(lines[line_no])
            assert m is not None
            lines[line_no] = f"{m.group(1)}{chosen[index]:.5f}{m.group(3)}\n"
    path.write_text("".join(lines), encoding="utf-8")
    load_recipe(path)  # still valid


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    """Tune, print, and write or check the recipes."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--seeds", default="101-105", help="tuning seeds, e.g. 101-105 (never 1-10)")
    parser.add_argument("--workers", type=int, default=2)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="write the chosen values into the recipes")
    mode.add_argument("--check", action="store_true", help="exit 1 if the recipes differ from the tuning")
    args = parser.parse_args()
    seeds = _seeds(args.seeds)
    if set(seeds) & set(EVALUATION_SEEDS):
        raise SystemExit("tuning seeds must be disjoint from the evaluation seeds 1-10")
    differ: list[str] = []
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.workers) as pool:
        for variant in args.variants:
            print(f"{variant} at A, tuning seeds {seeds[0]}-{seeds[-1]}:")
            chosen = tune(variant, seeds, pool, Path(tmp))
            recipe = load_recipe(resolve_process(variant))
            for index, value in chosen.items():
                th: Any = recipe.bos[index].termination.baseline
                if abs(th.value_m - value) > 0.5 * RESOLUTION_M:
                    differ.append(f"{variant} BO {index}: recipe {th.value_m:.5f}, tuning {value:.5f}")
            if args.write:
                write_values(variant, chosen)
    for line in differ:
        print(("written: " if args.write else "differs: ") + line)
    if args.check and differ:
        sys.exit(1)
    if args.check:
        print("the recipes carry the tuned thresholds")


if __name__ == "__main__":
    main()
