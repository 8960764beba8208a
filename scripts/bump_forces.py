"""Contact forces around a fixture shift: peak true net force, summed normal force and sensed f_ext.

Usage: python scripts/bump_forces.py PROCESS POSITION SEED [SEED ...] [--scenario NAME]
       [--method oracle] [--set KEY=VALUE ...] [--window-s 0.3]

Runs each seed of ``PROCESS`` at ``POSITION`` in a disturbance scenario
(:mod:`blendctl.experiments.scenarios`, default ``shift-insert-2mm``) and prints, per run, the
peaks inside the window from the shift's start to ``window_s`` after it: the true net force the
tool exerts on the fixture (the tool-fixture contacts' forces summed as vectors), the sum of
those contacts' normal-force magnitudes (the force verdict before the damage verdict), the sensed f_ext
(the observer's estimate the controller sees, its force part) and, for a sprung mount, the
fixture's largest lag behind the clamp's set-point; then the outcome. It reads the world's
truth through the oracle's port (the policy is wrapped, never changed), so it measures the
kinematic bump of older code too: run it there with that code on ``PYTHONPATH``. The table of
``docs/bump-model.md`` was made with it. ``--set simulation.max_contact_force_n=1.0e+9`` lets the
old code run past its force verdict.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from blendctl import recipe as rc
from blendctl.executor import run_trial
from blendctl.experiments import scenarios
from blendctl.runlog import read_run
from blendctl.sim.contacts import geom_mask
from blendctl.switching import make_policy


class _Probe:
    """Delegates to the run's policy and samples the truth once per step (its ``observe``)."""

    def __init__(self, policy: Any, truth: Any) -> None:
        self._policy, self._truth = policy, truth
        world = truth._world  # the oracle's port: the script's only view of the world
        self._world = world
        self._tool = geom_mask(world.model, world.tool_geom_ids)
        self._fixture = geom_mask(world.model, world.fixture_geom_ids)
        self.rows: list[tuple[float, float, float]] = []  # (net force, summed normal, lag) [N, N, m]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)

    def observe(self, pqm: Any) -> None:
        data, model = self._world.data, self._world.model
        net, normal, f6 = np.zeros(3), 0.0, np.zeros(6)
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            if not ((self._tool[g1] and self._fixture[g2]) or (self._tool[g2] and self._fixture[g1])):
                continue
            mujoco.mj_contactForce(model, data, i, f6)
            force_on_g2 = c.frame.reshape(3, 3).T @ f6[:3]
            net += force_on_g2 if self._fixture[g2] else -force_on_g2
            normal += f6[0]
        lag = 0.0
        mount = getattr(self._world.fixture, "mount", None)
        if mount is not None:
            lag = float(mount.lag_m(data))
        self.rows.append((float(np.linalg.norm(net)), normal, lag))
        self._policy.observe(pqm)


def main() -> None:
    """Print one line per seed."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("process")
    parser.add_argument("position")
    parser.add_argument("seeds", nargs="+", type=int)
    parser.add_argument("--scenario", default="shift-insert-2mm")
    parser.add_argument("--method", default="oracle")
    parser.add_argument("--set", dest="sets", action="append", default=[])
    parser.add_argument("--window-s", type=float, default=0.3)
    args = parser.parse_args()
    path = rc.recipes_dir() / f"{args.process}.yaml"
    overrides = [*scenarios.overrides(args.scenario), *args.sets]
    recipe, text = rc.apply_overrides(path.read_text(encoding="utf-8"), overrides, path.name)
    print(
        f"{'run':22s} {'net N':>7s} {'sum|n| N':>9s} {'f_ext N':>8s} {'lag mm':>7s} "
        f"{'net all':>8s} {'sum all':>8s}  outcome"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            probes: list[_Probe] = []

            def factory(port: Any, seed: int = seed, probes: list[_Probe] = probes) -> Any:
                probe = _Probe(make_policy(args.method, port, seed, recipe), port)
                probes.append(probe)
                return probe

            log = Path(tmp) / f"{seed}.mcap"
            result = run_trial(recipe, text, args.position, args.method, seed, log, policy_factory=factory)
            run = read_run(log)
            n = min(len(probes[0].rows), len(run.t_s))  # the last step may be observed, not logged
            rows, t = np.asarray(probes[0].rows)[:n], run.t_s[:n]
            starts = [e["t_s"] for e in run.events if e["kind"] == "disturbance"]
            f_ext = np.linalg.norm(run.fields["wrench_ext_est"][:n, :3].astype(float), axis=1)
            if starts:
                sel = (t >= starts[0]) & (t <= starts[0] + args.window_s)
            else:
                sel = np.zeros(len(t), dtype=bool)
            peak = [float(v[sel].max()) if sel.any() else math.nan for v in (rows[:, 0], rows[:, 1], f_ext)]
            lag_mm = float(rows[sel, 2].max()) * 1e3 if sel.any() else math.nan
            name = f"{args.process} {args.position} s{seed}"
            shift = f"shift {starts[0]:.3f} s" if starts else "no shift"
            print(
                f"{name:22s} {peak[0]:7.1f} {peak[1]:9.1f} {peak[2]:8.1f} {lag_mm:7.3f} "
                f"{rows[:, 0].max():8.1f} {rows[:, 1].max():8.1f}  {result.reason} at "
                f"{result.duration_s:.3f} s ({shift}; {result.detail})"
            )


if __name__ == "__main__":
    main()
