"""Loop benchmark: closed-loop step time vs. the bare MuJoCo step of the same scene.

Usage: python scripts/bench_loop.py [PROCESS ...] [--pos A] [--seed 1] [--method oracle] [--repeat 3]
       [--detector-hz 25 50 100]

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

Ratios measured in one run are what to compare: the machine is shared and absolute times
drift by tens of percent between runs.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import blendctl.executor as executor
from blendctl.executor import TrialResult, TrialSetup, build_trial_world, run_trial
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


def in_loop_physics_us(trial: Callable[[], TrialResult]) -> float:
    """Mean wall time of ``mj_step`` [us] inside one closed-loop trial (an instrumented run)."""
    total = [0.0, 0]
    step = mujoco.mj_step

    def timed(model: Any, data: Any) -> None:
        t0 = time.perf_counter()
        step(model, data)
        total[0] += time.perf_counter() - t0
        total[1] += 1

    executor.mujoco.mj_step = timed  # type: ignore[attr-defined]
    try:
        trial()
    finally:
        executor.mujoco.mj_step = step  # type: ignore[attr-defined]
    return total[0] / max(total[1], 1) * 1e6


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


def main() -> None:
    """Run the benchmark and print one line per process."""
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
    args = parser.parse_args()
    if args.method == Method.LEARNED:
        print(f"one detector call: {detector_call_ms():.2f} ms (median of 200, 1 thread)")
    head = ("process", "steps", "loop us", "physics us", "bare us", "ratio", "RTF", "best", "trial")
    print(
        f"{head[0]:12s} {head[1]:>6s} {head[2]:>8s} {head[3]:>10s} {head[4]:>8s} {head[5]:>6s} "
        f"{head[6]:>6s} {head[7]:>6s} {head[8]:>6s}  outcome"
    )
    with tempfile.TemporaryDirectory() as tmp:
        rates: list[float | None] = list(args.detector_hz) or [None]
        for process, hz in ((p, r) for p in args.processes for r in rates):
            path = resolve_process(process)
            text = path.read_text(encoding="utf-8")
            recipe, text = (
                apply_overrides(text, args.set, str(path)) if args.set else (load_recipe(path), text)
            )
            if hz is not None:
                data = recipe.model_dump(mode="json")
                data["simulation"]["detector_every_n_steps"] = max(
                    1, round(1.0 / (hz * recipe.simulation.dt_s))
                )
                recipe = Recipe.model_validate(data)
                process = f"{hz:g}Hz {process}"

            def trial(recipe: Recipe = recipe, text: str = text, process: str = process) -> TrialResult:
                log = Path(tmp) / f"{process}.mcap"
                return run_trial(recipe, text, args.pos, args.method, args.seed, log)

            result = trial()  # warm-up: fixture imports, caches
            steps = round(result.duration_s / recipe.simulation.dt_s) + 1
            loops, trials = [], []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                loops.append(trial().loop_wall_s)
                trials.append(time.perf_counter() - t0)
            loop_us = statistics.median(loops) / steps * 1e6
            physics_us = in_loop_physics_us(trial)
            bare_us = bare_step_us(recipe, args.pos, args.seed)
            sim_s = result.duration_s
            rtf, best = sim_s / statistics.median(loops), sim_s / min(loops)
            rtf_trial = sim_s / statistics.median(trials)
            print(
                f"{process:12s} {steps:6d} {loop_us:8.1f} {physics_us:10.1f} {bare_us:8.1f} "
                f"{loop_us / bare_us:6.1f} {rtf:5.1f}x {best:5.1f}x {rtf_trial:5.1f}x  {result.reason}"
            )


if __name__ == "__main__":
    main()
