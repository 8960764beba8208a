"""Loop benchmark: closed-loop step time vs. the bare MuJoCo step of the same scene.

Usage: python scripts/bench_loop.py [PROCESS ...] [--pos A] [--seed 1] [--method oracle] [--repeat 3]
       [--detector-hz 25 50 100] [--scenario NAME ...]

For each process it runs full trials with MCAP logging on (to a temporary folder) and, in the
same run, times the physics alone. Columns:

* ``loop``: wall time per control step of the closed loop (sensing, pinocchio, PQMs,
  switching, UFIC, blending, tank, MCAP logging and the physics step; scene building and log
  closing excluded), median over the repeats;
* ``physics``: wall time of ``mj_step`` itself inside that loop (contacts included), from one
  extra instrumented trial;
* ``bare``: ``mj_step`` on the same compiled scene with the robot held in free space;
* ``ratio``: loop / bare, and the real-time factor RTF = simulated time / loop wall time
  (median; ``best`` is the fastest repeat; ``trial`` the RTF of the whole trial including
  scene building and log closing).

With ``--method learned`` it also times one detector call (a 500 x 32 window, median of 200
calls) and, with ``--detector-hz``, repeats every process at each detector rate (the recipe's
``detector_every_n_steps`` set to 1000 / Hz); ``Hz`` is then the first column.

With ``--scenario NAME`` (repeatable) every process runs in each named disturbance scenario of
``docs/results/scenario-*`` (:mod:`blendctl.experiments.scenarios`: recovery on, and the
scenario's fixture shift or push), one row each; ``recovery-on`` is the undisturbed one. The
repeats of one process's variants (scenarios, detector rates) run interleaved, so that the
machine's drift falls on all of them alike.

With ``--views`` it also runs, interleaved, trials with and without the Foxglove topics
(:mod:`blendctl.foxglove`) and prints what they cost: loop time per step and log size per
simulated second, each without, with, and the change.

With ``--latency`` it runs one more instrumented trial per process and prints the distribution
of the controller's own compute per step (from the end of one ``mj_step`` to the start of the
next, minus any wait for the detector's answer): p50, p99, p99.9 and max [us]; the detector's
latency from window to answer and the loop's waits for it, apart; and the garbage collections
that ran in the loop (count, longest). The step's compute is split into the controller proper,
the simulation side (ground truth, referee, disturbances: what a real robot does not run) and
logging (MCAP writer, Foxglove topics: what a real cell hands to a logger thread), each with its
distribution, and the slowest steps are named with the part that made them slow. Each step's
wall time is also set against the loop thread's CPU time over it (``time.thread_time``): the
difference is time the thread was off the CPU (preempted by another process, a kernel thread
or the host, or waiting for Python's GIL), reported apart (``on_cpu_us``, ``off_cpu_us``) and
named in a slow step that spent a quarter or more of its time so.

``--floor`` adds the floor: ``mj_step`` plus pinocchio's terms of (1) on the same scene, per
step. ``--json FILE`` writes every number printed; ``--table BEFORE.json AFTER.json`` prints a
before/after speed table (docs/benchmarks.md) from two such files.

Ratios measured in one run are what to compare: the machine is shared and absolute times
drift by tens of percent between runs.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import blendctl.executor as executor
from blendctl.errors import BlendctlError
from blendctl.executor import TrialResult, TrialSetup, build_trial_world, run_trial
from blendctl.experiments import scenarios
from blendctl.recipe import Recipe, apply_overrides, load_recipe, resolve_process
from blendctl.vocabulary import Method


def bare_step_us(recipe: Recipe, position: str, seed: int, n_steps: int = 5000) -> float:
    """Mean wall time of ``mj_step`` [us] on the trial's scene, the robot held by gravity compensation."""
    setup = TrialSetup.draw(recipe, seed)
    _, _, world = build_trial_world(recipe, position, setup)
    model, data = world.model, world.data
    data.qpos[:7] = setup.q_start
    mujoco.mj_forward(model, data)
    data.ctrl[:7] = data.qfrc_bias[:7]
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / n_steps * 1e6


def in_loop_physics_us(trial: Callable[[], TrialResult]) -> tuple[float, float]:
    """Mean wall times [us] of ``mj_step`` and of pinocchio's terms of (1) inside one closed-loop
    trial (an instrumented run): the floor of that very trial, contacts included."""
    from blendctl.dynamics import PandaDynamics

    totals = {"mj_step": [0.0, 0], "pinocchio": [0.0, 0]}
    step, compute = mujoco.mj_step, PandaDynamics.compute

    def timed_step(model: Any, data: Any) -> None:
        t0 = time.perf_counter()
        step(model, data)
        totals["mj_step"][0] += time.perf_counter() - t0
        totals["mj_step"][1] += 1

    def timed_compute(self: PandaDynamics, q: Any, dq: Any) -> Any:
        t0 = time.perf_counter()
        out = compute(self, q, dq)
        totals["pinocchio"][0] += time.perf_counter() - t0
        totals["pinocchio"][1] += 1
        return out

    setattr(executor.mujoco, "mj_step", timed_step)  # noqa: B010 - the module attribute the loop calls
    setattr(PandaDynamics, "compute", timed_compute)  # noqa: B010
    try:
        trial()
    finally:
        setattr(executor.mujoco, "mj_step", step)  # noqa: B010
        setattr(PandaDynamics, "compute", compute)  # noqa: B010
    physics, pin = (t / max(n, 1) * 1e6 for t, n in totals.values())
    return physics, pin


def floor_us(recipe: Recipe, position: str, seed: int, n_steps: int = 5000) -> float:
    """The floor [us/step]: ``mj_step`` plus pinocchio's terms of (1) at the measured state, nothing else."""
    from blendctl.dynamics import PandaDynamics
    from blendctl.sim.robot import panda_urdf_with_tool
    from blendctl.sim.tools import TOOLS

    setup = TrialSetup.draw(recipe, seed)
    _, _, world = build_trial_world(recipe, position, setup)
    dyn = PandaDynamics(panda_urdf_with_tool(TOOLS[recipe.tool]))
    model, data = world.model, world.data
    data.qpos[:7] = setup.q_start
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    for _ in range(n_steps):
        terms = dyn.compute(data.qpos[:7], data.qvel[:7])
        data.ctrl[:7] = terms[3]  # gravity compensation
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / n_steps * 1e6


def percentiles_us(samples: np.ndarray) -> dict[str, float]:
    """p50, p99, p99.9 and max of ``samples`` [s], in us."""
    q = np.percentile(samples, [50, 99, 99.9]) * 1e6 if samples.size else [math.nan] * 3
    return {"p50": float(q[0]), "p99": float(q[1]), "p99.9": float(q[2]), "max": float(samples.max() * 1e6)}


PHASES: dict[str, tuple[tuple[str, str, str], ...]] = {
    # what a real cell's 1 kHz callback would not run: the simulator's judge and its disturbances
    "simulation": (
        ("blendctl.sim.truth", "GroundTruth", "update"),
        ("blendctl.referee", "Referee", "new_true_ends"),
        ("blendctl.referee", "Referee", "check"),
        ("blendctl.sim.disturbances", "Disturber", "step"),
    ),
    # what a real cell hands to a logger thread: the MCAP writer and the Foxglove topics
    "logging": (
        ("blendctl.runlog", "RunLogWriter", "step"),
        ("blendctl.runlog", "RunLogWriter", "event"),
        ("blendctl.foxglove", "FoxgloveViews", "step"),
    ),
    # the controller's own parts, named in the outliers (the controller is the rest of the step)
    "sense": (("blendctl.executor", "Proprioception", "sense"),),
    "sequencer": (
        ("blendctl.sequencer", "BOSequencer", "step"),
        ("blendctl.sequencer", "BOSequencer", "end_step"),
    ),
}
"""Parts of a step timed apart by :func:`latency`: (module, class, method) per part."""


def latency(trial: Callable[[], TrialResult], n_outliers: int = 10) -> dict[str, Any]:
    """One instrumented trial: controller compute per step, detector latency and waits, GC.

    Between the end of one ``mj_step`` and the start of the next, minus any wait for the
    detector's answer, is ``controller_us`` (everything the loop computes). It splits into
    ``split_us``: ``simulation`` (the ground truth, the referee and the disturbances, which a real
    robot does not run), ``logging`` (the MCAP writer and the Foxglove topics, which a real cell
    would hand to a logger thread) and ``controller`` (the rest: sensing, pinocchio, PQMs,
    switching, blending, UFIC, torques, tank, building the log row). ``outliers`` are the slowest
    steps, each with its parts and whether a garbage collection ran in it.
    """
    import gc
    import importlib
    from concurrent.futures import Future

    from blendctl.memory.detector import Detector

    stamps: list[tuple[float, float, float, float]] = []  # wall and thread CPU time around mj_step
    waits: dict[int, float] = {}
    parts: dict[str, dict[int, float]] = {name: {} for name in PHASES}
    calls: list[float] = []
    collections: dict[int, float] = {}  # step -> time in garbage collections [s]
    step, result, predict = mujoco.mj_step, Future.result, Detector.predict
    gc_start = [0.0]

    def timed_step(model: Any, data: Any) -> None:
        c0, t0 = time.thread_time(), time.perf_counter()
        step(model, data)
        stamps.append((t0, time.perf_counter(), c0, time.thread_time()))

    def timed_result(self: Future[Any], timeout: float | None = None) -> Any:
        t0 = time.perf_counter()
        out = result(self, timeout)
        waits[len(stamps)] = waits.get(len(stamps), 0.0) + time.perf_counter() - t0
        return out

    def timed_predict(self: Detector, window: Any) -> float:
        t0 = time.perf_counter()
        out = predict(self, window)
        calls.append(time.perf_counter() - t0)
        return out

    def timed_part(fn: Callable[..., Any], into: dict[int, float]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                k = len(stamps)
                into[k] = into.get(k, 0.0) + time.perf_counter() - t0

        return timed

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            gc_start[0] = time.perf_counter()
        else:
            k = len(stamps)
            collections[k] = collections.get(k, 0.0) + time.perf_counter() - gc_start[0]

    patches: list[tuple[Any, str, Any, Any]] = [
        (executor.mujoco, "mj_step", timed_step, step),
        (Future, "result", timed_result, result),
        (Detector, "predict", timed_predict, predict),
    ]
    for name, targets in PHASES.items():
        for module, cls, method in targets:
            owner = getattr(importlib.import_module(module), cls)
            original = getattr(owner, method)
            patches.append((owner, method, timed_part(original, parts[name]), original))
    for owner, name, timed, _ in patches:
        setattr(owner, name, timed)
    gc.callbacks.append(on_gc)
    try:
        trial()
    finally:
        for owner, name, _, original in reversed(patches):
            setattr(owner, name, original)
        gc.callbacks.remove(on_gc)
    t = np.asarray(stamps)
    between = t[1:, 0] - t[:-1, 1]  # end of one mj_step to the start of the next
    steps = range(1, len(stamps))  # the step after mj_step k-1 counts as k
    wait = np.array([waits.get(k, 0.0) for k in steps])
    per = {name: np.array([times.get(k, 0.0) for k in steps]) for name, times in parts.items()}
    compute = between - wait
    # the loop thread's own CPU time over the same stretch; the rest of the wall time it was
    # not running: preempted (another process, a kernel thread, the host) or waiting for the GIL
    off_cpu = np.maximum(compute - (t[1:, 2] - t[:-1, 3]), 0.0)
    controller = compute - per["simulation"] - per["logging"]
    outliers = [
        {
            "step": int(i + 1),
            "total_us": float(compute[i] * 1e6),
            "controller_us": float(controller[i] * 1e6),
            "off_cpu_us": float(off_cpu[i] * 1e6),
            **{f"{name}_us": float(per[name][i] * 1e6) for name in PHASES},
            "gc": i + 1 in collections,
        }
        for i in np.argsort(compute)[::-1][:n_outliers]
    ]
    return {
        "controller_us": percentiles_us(compute),
        "split_us": {
            "controller": percentiles_us(controller),
            "simulation": percentiles_us(per["simulation"]),
            "logging": percentiles_us(per["logging"]),
        },
        "off_cpu_us": {"total_ms": float(off_cpu.sum() * 1e3), **percentiles_us(off_cpu)},
        "on_cpu_us": percentiles_us(compute - off_cpu),
        "outliers": outliers,
        "detector_wait_us": {"total_ms": float(wait.sum() * 1e3), **percentiles_us(wait[wait > 0])}
        if wait.any()
        else None,
        "detector_call_us": percentiles_us(np.asarray(calls)) if calls else None,
        "gc": {  # in the measured steps only: not the trial's setup before them or its end after them
            "collections": sum(k in collections for k in steps),
            "longest_us": max((collections[k] for k in steps if k in collections), default=0.0) * 1e6,
        },
    }


def detector_call_ms() -> float:
    """Median wall time of one shipped detector call on a 500 x 32 window [ms]."""
    from blendctl.memory.detector import Detector
    from blendctl.recipe import models_dir
    from blendctl.vocabulary import INPUT_SIZE, WINDOW

    detector = Detector(models_dir() / "establish_contact", kind="establish_contact")
    window = np.random.default_rng(0).standard_normal((WINDOW, INPUT_SIZE)).astype(np.float32)
    for _ in range(20):
        detector.predict(window)
    times = []
    for _ in range(200):
        t0 = time.perf_counter()
        detector.predict(window)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def print_views_cost(
    process: str, trial: Callable[..., TrialResult], steps: int, sim_s: float, repeat: int, tmp: Path
) -> dict[str, Any]:
    """Loop time and log size without and with the Foxglove topics, trials interleaved.

    Beside the difference of the two loop times (which the machine's drift between trials blurs),
    the time spent inside ``FoxgloveViews.step`` is measured in the trials with the topics, as a
    share of their own loop time: the same trial, so drift cancels.
    """
    from blendctl.foxglove import FoxgloveViews

    loops: dict[bool, list[float]] = {False: [], True: []}
    size: dict[bool, float] = {}
    inside = [0.0]
    step = FoxgloveViews.step

    def timed(self: FoxgloveViews, t_s: float, rec: Any) -> None:
        t0 = time.perf_counter()
        step(self, t_s, rec)
        inside[0] += time.perf_counter() - t0

    shares = []
    setattr(FoxgloveViews, "step", timed)  # noqa: B010 - the method the loop calls
    try:
        for _ in range(repeat):
            for on in (False, True):
                inside[0] = 0.0
                wall = trial(foxglove=on).loop_wall_s
                loops[on].append(wall)
                if on:
                    shares.append(inside[0] / (wall - inside[0]))
                size[on] = (tmp / f"{process}-{on}.mcap").stat().st_size / sim_s / 1024
    finally:
        setattr(FoxgloveViews, "step", step)  # noqa: B010
    share = statistics.median(shares)
    off_us, on_us = (statistics.median(loops[on]) / steps * 1e6 for on in (False, True))
    out = {
        "loop_us": {"without": off_us, "with": on_us},
        "inside_views_share": share,
        "log_kib_per_s": {"without": size[False], "with": size[True]},
    }
    print(
        f"  foxglove topics: loop {off_us:.1f} -> {on_us:.1f} us/step ({on_us / off_us - 1:+.1%}); "
        f"inside them {share:.1%} of the rest of the loop; "
        f"log {size[False]:.0f} -> {size[True]:.0f} KiB per simulated s ({size[True] / size[False] - 1:+.1%})"
    )
    return out


def _outlier(row: dict[str, Any]) -> str:
    """One slow step as text: its total, its largest part, and a garbage collection if one ran."""
    named = {name: row[f"{name}_us"] for name in ("simulation", "logging", "sense", "sequencer")}
    named["other controller"] = row["controller_us"] - row["sense_us"] - row["sequencer_us"]
    top = max(named, key=lambda k: named[k])
    off = row.get("off_cpu_us", 0.0)  # absent in reports from before 2026-12-17's second session
    off_text = f", off the CPU {off:.0f}" if off >= 0.25 * row["total_us"] else ""
    gc_text = ", gc" if row["gc"] else ""
    return f"{row['step']} {row['total_us']:.0f} ({top} {named[top]:.0f}{off_text}{gc_text})"


def speed_table(before: dict[str, Any], after: dict[str, Any]) -> str:
    """The before/after speed table (markdown) from two ``--json`` reports of the same processes.

    Per process: the floor (mj_step + pinocchio's terms, ``--floor``) in free space and inside the
    trial (contacts included), the loop before and after with its ratio to each report's own
    in-trial floor and its real-time factor, and the step's compute p99.9 (``--latency``) where
    measured, with the controller proper's (simulation side and logging left out) in brackets.
    """

    def in_trial(row: dict[str, Any]) -> float:
        return float(row["physics_us"] + row["pinocchio_us"])

    def cell(row: dict[str, Any]) -> str:
        return f"{row['loop_us']:.0f} ({row['loop_us'] / in_trial(row):.1f}x), {row['rtf']:.1f}x"

    def tail(row: dict[str, Any]) -> str:
        lat = row.get("latency")
        if not lat:
            return "-"
        split = lat.get("split_us")  # reports from before the split have the total only
        proper = f" (controller {split['controller']['p99.9']:.0f})" if split else ""
        return f"{lat['controller_us']['p99.9']:.0f}{proper}"

    rows_before = {r["process"]: r for r in before["rows"]}
    lines = [
        f"| process ({after['method']}) | floor free / in trial [us] | loop [us] (x in-trial floor), "
        f"real-time factor: before ({before['code_version']}) | after ({after['code_version']}) "
        "| compute p99.9 [us] before -> after |",
        "|---|---|---|---|---|",
    ]
    for row in after["rows"]:
        old = rows_before.get(row["process"])
        if old is None:
            continue
        free = f"{row['floor_us']:.0f}" if "floor_us" in row else "-"
        floor = f"{free} / {in_trial(row):.0f}"
        p999 = f"{tail(old)} -> {tail(row)}"
        lines.append(f"| {row['process']} | {floor} | {cell(old)} | {cell(row)} | {p999} |")
    return "\n".join(lines)


@dataclass
class BenchCase:
    """One benchmarked variant: a process at a detector rate or in a disturbance scenario."""

    process: str
    """The row's name: the process, with its detector rate or scenario."""
    recipe: Recipe
    trial: Callable[..., TrialResult]
    """Runs one logged trial (``foxglove=False``: without the Foxglove topics)."""
    result: TrialResult
    """The warm-up trial's result."""
    steps: int
    scenario: str | None
    """The disturbance scenario (:mod:`blendctl.experiments.scenarios`), if any."""


def bench_case(
    process: str,
    hz: float | None,
    scenario: str | None,
    sets: list[str],
    tmp: Path,
    position: str,
    method: str,
    seed: int,
) -> BenchCase:
    """``process``'s recipe with ``sets``, then the detector rate ``hz`` or ``scenario``'s
    overrides (:mod:`blendctl.experiments.scenarios`); its trial, warmed up once."""
    path = resolve_process(process)
    text = path.read_text(encoding="utf-8")
    overrides = [*sets, *(scenarios.overrides(scenario) if scenario else ())]
    recipe, text = apply_overrides(text, overrides, str(path)) if overrides else (load_recipe(path), text)
    name = process
    if hz is not None:
        data = recipe.model_dump(mode="json")
        data["simulation"]["detector_every_n_steps"] = max(1, round(1.0 / (hz * recipe.simulation.dt_s)))
        recipe = Recipe.model_validate(data)
        name = f"{hz:g}Hz {name}"
    if scenario is not None:
        name = f"{name} [{scenario}]"

    def trial(foxglove: bool = True) -> TrialResult:
        log = tmp / f"{name}-{foxglove}.mcap"
        return run_trial(recipe, text, position, method, seed, log, foxglove=foxglove)

    result = trial()  # warm-up: fixture imports, caches
    steps = round(result.duration_s / recipe.simulation.dt_s) + 1
    return BenchCase(name, recipe, trial, result, steps, scenario)


def measure_row(
    case: BenchCase, loops: list[float], trials: list[float], args: argparse.Namespace, tmp: Path, width: int
) -> dict[str, Any]:
    """Print ``case``'s line from its timed repeats (``loops``: loop wall times, ``trials``: whole
    trials [s]), measure what ``args`` asks beside (physics, floor, latency, views); its report row.
    ``width``: of the name column."""
    process, recipe, trial, result, steps = case.process, case.recipe, case.trial, case.result, case.steps
    loop_us = statistics.median(loops) / steps * 1e6
    physics_us, pinocchio_us = in_loop_physics_us(trial)
    bare_us = bare_step_us(recipe, args.pos, args.seed)
    sim_s = result.duration_s
    rtf, best = sim_s / statistics.median(loops), sim_s / min(loops)
    rtf_trial = sim_s / statistics.median(trials)
    print(
        f"{process:{width}s} {steps:6d} {loop_us:8.1f} {physics_us:10.1f} {bare_us:8.1f} "
        f"{loop_us / bare_us:6.1f} {rtf:5.1f}x {best:5.1f}x {rtf_trial:5.1f}x  {result.reason}"
    )
    row: dict[str, Any] = {
        "process": process,
        "scenario": case.scenario,
        "steps": steps,
        "loop_us": loop_us,
        "physics_us": physics_us,
        "pinocchio_us": pinocchio_us,
        "bare_us": bare_us,
        "rtf": rtf,
        "rtf_best": best,
        "rtf_trial": rtf_trial,
        "outcome": result.reason,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if args.floor:
        row["floor_us"] = floor_us(recipe, args.pos, args.seed)
        in_trial = physics_us + pinocchio_us
        print(
            f"  floor (mj_step + pinocchio terms): {row['floor_us']:.1f} us/step in free space, "
            f"{in_trial:.1f} inside this trial (contacts); loop / floor "
            f"{loop_us / row['floor_us']:.1f} and {loop_us / in_trial:.1f}; "
            f"peak memory {row['peak_rss_mib']:.0f} MiB"
        )
    if args.latency:
        row["latency"] = lat = latency(trial)
        c = lat["controller_us"]
        print(
            f"  controller compute per step: p50 {c['p50']:.0f}, p99 {c['p99']:.0f}, "
            f"p99.9 {c['p99.9']:.0f}, max {c['max']:.0f} us; gc {lat['gc']['collections']} "
            f"collections, longest {lat['gc']['longest_us']:.0f} us"
        )
        on, off = lat["on_cpu_us"], lat["off_cpu_us"]
        print(
            f"    on the CPU p50 {on['p50']:5.0f}, p99 {on['p99']:5.0f}, p99.9 {on['p99.9']:5.0f}, "
            f"max {on['max']:6.0f} us; off it (preempted, GIL) p99.9 {off['p99.9']:.0f}, "
            f"max {off['max']:.0f} us, {off['total_ms']:.0f} ms in all"
        )
        for name, q in lat["split_us"].items():
            print(
                f"    {name:10s} p50 {q['p50']:5.0f}, p99 {q['p99']:5.0f}, "
                f"p99.9 {q['p99.9']:5.0f}, max {q['max']:6.0f} us"
            )
        print("  slowest steps (us): " + "; ".join(_outlier(o) for o in lat["outliers"][:5]))
        if lat["detector_call_us"]:
            d, w = lat["detector_call_us"], lat["detector_wait_us"]
            waited = f"waits {w['total_ms']:.0f} ms in all, max {w['max']:.0f} us" if w else "no waits"
            print(
                f"  detector window -> answer: p50 {d['p50']:.0f}, p99 {d['p99']:.0f}, "
                f"max {d['max']:.0f} us; the loop's {waited}"
            )
    if args.views:
        row["views"] = print_views_cost(process, trial, steps, sim_s, args.repeat, tmp)
    return row


def main() -> None:
    """Run the benchmark and print one line per process (``--table``: render two reports)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("processes", nargs="*", default=["touch"])
    parser.add_argument("--pos", default="A")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--method", default=Method.ORACLE, choices=list(Method))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--detector-hz", type=float, nargs="*", default=[], help="learned: detector rates")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="recipe override (repeatable), e.g. simulation.recovery=true or simulation.disturbances=[...]",
    )
    parser.add_argument(
        "--scenario",
        action="append",
        default=[],
        choices=list(scenarios.SCENARIOS),
        help="a disturbance scenario of docs/results (repeatable): each process runs in each, interleaved",
    )
    parser.add_argument(
        "--views", action="store_true", help="also time trials without the Foxglove topics against with them"
    )
    parser.add_argument("--floor", action="store_true", help="also time the floor: mj_step + pinocchio terms")
    parser.add_argument("--latency", action="store_true", help="per-step controller compute distribution")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="write every number to FILE")
    parser.add_argument(
        "--table",
        type=Path,
        nargs=2,
        default=None,
        metavar=("BEFORE", "AFTER"),
        help="print the before/after speed table from two --json reports, and run nothing",
    )
    args = parser.parse_args()
    if args.table is not None:
        before, after = (json.loads(f.read_text(encoding="utf-8")) for f in args.table)
        print(speed_table(before, after))
        return
    report: dict[str, Any] = {
        "method": args.method,
        "position": args.pos,
        "seed": args.seed,
        "repeat": args.repeat,
        "code_version": executor.code_version(),
        "rows": [],
    }
    if args.method == Method.LEARNED:
        report["detector_call_ms"] = detector_call_ms()
        print(f"one detector call: {report['detector_call_ms']:.2f} ms (median of 200, 1 thread)")
    width = 12 + max((len(name) + 3 for name in args.scenario), default=0)  # "usb [push-insert]"
    head = ("process", "steps", "loop us", "physics us", "bare us", "ratio", "RTF", "best", "trial")
    print(
        f"{head[0]:{width}s} {head[1]:>6s} {head[2]:>8s} {head[3]:>10s} {head[4]:>8s} {head[5]:>6s} "
        f"{head[6]:>6s} {head[7]:>6s} {head[8]:>6s}  outcome"
    )
    with tempfile.TemporaryDirectory() as tmp:
        rates: list[float | None] = list(args.detector_hz) or [None]
        named: list[str | None] = list(args.scenario) or [None]
        for group in ([(p, r, n) for r in rates for n in named] for p in args.processes):
            cases = [bench_case(*c, args.set, Path(tmp), args.pos, args.method, args.seed) for c in group]
            # the repeats of one process's variants interleaved, so the machine's drift is shared
            loops: list[list[float]] = [[] for _ in cases]
            trials: list[list[float]] = [[] for _ in cases]
            for _ in range(args.repeat):
                for i, case in enumerate(cases):
                    t0 = time.perf_counter()
                    loops[i].append(case.trial().loop_wall_s)
                    trials[i].append(time.perf_counter() - t0)
            for case, case_loops, case_trials in zip(cases, loops, trials, strict=True):
                report["rows"].append(measure_row(case, case_loops, case_trials, args, Path(tmp), width))
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    try:
        main()
    except BlendctlError as err:  # a bad recipe, override or process name: the message, no traceback
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
