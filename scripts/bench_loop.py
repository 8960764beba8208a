"""Loop benchmark: closed-loop step time vs. the bare MuJoCo step of the same scene.

Usage: python scripts/bench_loop.py [PROCESS ...] [--pos A] [--seed 1] [--method oracle]

For each process it runs one full trial with MCAP logging on (to a temporary folder) and,
in the same run, times ``mj_step`` alone on the same compiled scene. It prints the
closed-loop step time, the bare step time, their ratio and the real-time factor
(simulated seconds per wall-clock second). Ratios measured in one run are what to compare:
the machine is shared and absolute times drift.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from blendctl.executor import READY_Q, TrialSetup, run_trial
from blendctl.recipe import load_recipe, resolve_process
from blendctl.sim.scene import build_world


def bare_step_us(process: str, position: str, seed: int, n_steps: int = 5000) -> float:
    """Mean wall time of ``mj_step`` [us] on the trial's scene, the robot held by gravity compensation."""
    recipe = load_recipe(resolve_process(process))
    setup = TrialSetup.draw(recipe, seed)
    pose = recipe.positions.get(position)
    feature = np.asarray(pose.xyz_m) + np.asarray(setup.fixture_offset_m)
    world = build_world(recipe.tool, recipe.fixture, feature, setup.friction, recipe.simulation.dt_s)
    model, data = world.model, world.data
    data.qpos[:7] = READY_Q
    mujoco.mj_forward(model, data)
    data.ctrl[:7] = data.qfrc_bias[:7]
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / n_steps * 1e6


def main() -> None:
    """Run the benchmark and print one line per process."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("processes", nargs="*", default=["touch"])
    parser.add_argument("--pos", default="A")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--method", default="oracle")
    args = parser.parse_args()
    head = ("process", "steps", "loop us/step", "mj_step us", "ratio", "RTF")
    print(f"{head[0]:12s} {head[1]:>7s} {head[2]:>13s} {head[3]:>11s} {head[4]:>7s} {head[5]:>7s}  outcome")
    with tempfile.TemporaryDirectory() as tmp:
        # Warm-up: the first trial of a process loads the compiled kernels (numba disk cache,
        # or compiles them on a fresh install); every later trial runs at the steady rate.
        warm = resolve_process("touch")
        t0 = time.perf_counter()
        run_trial(
            load_recipe(warm), warm.read_text(encoding="utf-8"), "A", "oracle", 0, Path(tmp) / "warm.mcap"
        )
        print(f"(warm-up trial incl. kernel load/compile: {time.perf_counter() - t0:.2f} s)")
        for process in args.processes:
            path = resolve_process(process)
            recipe = load_recipe(path)
            text = path.read_text(encoding="utf-8")
            t0 = time.perf_counter()
            result = run_trial(recipe, text, args.pos, args.method, args.seed, Path(tmp) / f"{process}.mcap")
            wall = time.perf_counter() - t0
            steps = round(result.duration_s / recipe.simulation.dt_s) + 1
            loop_us = wall / steps * 1e6
            bare_us = bare_step_us(process, args.pos, args.seed)
            rtf = result.duration_s / wall
            ratio = loop_us / bare_us
            cols = f"{process:12s} {steps:7d} {loop_us:13.1f} {bare_us:11.1f} {ratio:7.1f} {rtf:7.1f}x"
            print(f"{cols}  {result.reason}")


if __name__ == "__main__":
    main()
