"""Position disturbances of a trial: a bumped fixture and a push on the tool, drawn from the seed.

Both are physical. A fixture shift displaces the set-point of the clamp that holds the fixture on
its sprung planar mount (:mod:`blendctl.sim.fixtures.mount`): the part follows through a stiff,
damped spring whose force is limited to the clamp's holding force, so the contact solver sees a
part with a mass and a velocity, and the ground truth is read where the part truly is. (Before the
sprung mount, the fixture's pose was rewritten each step, 40 um a step for a 2 mm bump in 50 ms
against 15 um of clearance: the solver met penetration, not a moving part; docs/bump-model.md
compares the two.) A push is a force applied to the tool's tip body through ``xfrc_applied``.
The believed pose never changes: the controller learns of either only through what the robot
senses. The draws come from their own stream of the trial's seed, so every
switching method meets the same disturbances for a seed, and a recipe without disturbances draws
exactly what it drew before they existed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from blendctl import recipe as rc
from blendctl.runlog import Event
from blendctl.sim.scene import World
from blendctl.state import F64
from blendctl.vocabulary import EventKind

__all__ = ["Disturber", "DrawnPush", "DrawnShift", "draw_disturbances"]

RNG_STREAM = 3
"""Stream of the trial seed the disturbances are drawn from (0-2 serve the world, noise, holds)."""


@dataclass(frozen=True)
class DrawnShift:
    """One fixture shift as drawn for a trial."""

    index: int
    """Position in ``simulation.disturbances``."""
    during: str
    """Label of the BO it happens in."""
    after_s: float
    """Start, after the BO first became active [s]."""
    offset_m: tuple[float, float, float]
    """Horizontal displacement of the clamp's set-point, base frame [m]."""
    duration_s: float
    """Time the set-point takes to move (a smoothstep) [s]."""

    def describe(self) -> dict[str, Any]:
        """The draw, for the log's event."""
        return {"offset_m": list(self.offset_m), "duration_s": self.duration_s}


@dataclass(frozen=True)
class DrawnPush:
    """One push on the tool as drawn for a trial."""

    index: int
    """Position in ``simulation.disturbances``."""
    during: str
    """Label of the BO it happens in."""
    after_s: float
    """Start, after the BO first became active [s]."""
    force_n: tuple[float, float, float]
    """Force applied to the tool tip, base frame [N]."""
    duration_s: float
    """Length of the pulse [s]."""

    def describe(self) -> dict[str, Any]:
        """The draw, for the log's event."""
        return {"force_n": list(self.force_n), "duration_s": self.duration_s}


Drawn = DrawnShift | DrawnPush


def draw_disturbances(recipe: rc.Recipe, seed: int) -> list[Drawn]:
    """Every declared disturbance of ``recipe``, drawn for the trial ``seed`` (uniform in each range)."""
    rng = np.random.default_rng([seed, RNG_STREAM])
    out: list[Drawn] = []
    for i, d in enumerate(recipe.simulation.disturbances):
        bo = rc.disturbance_bo(d.during, recipe.bos)
        assert bo is not None  # the recipe validated it
        during = recipe.bos[bo].label
        after = float(rng.uniform(*d.after_s))
        azimuth = float(rng.uniform(*d.direction_rad))
        if isinstance(d, rc.FixtureShift):
            dist = float(rng.uniform(*d.distance_m))
            offset = (dist * math.cos(azimuth), dist * math.sin(azimuth), 0.0)
            out.append(DrawnShift(i, during, after, offset, d.duration_s))
        else:
            magnitude = float(rng.uniform(*d.force_n))
            duration = float(rng.uniform(*d.duration_s))
            elevation = float(rng.uniform(*d.elevation_rad))
            horizontal = magnitude * math.cos(elevation)
            force = (
                horizontal * math.cos(azimuth),
                horizontal * math.sin(azimuth),
                magnitude * math.sin(elevation),
            )
            out.append(DrawnPush(i, during, after, force, duration))
    return out


def _smoothstep(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * (3.0 - 2.0 * u)


class Disturber:
    """Applies a trial's drawn disturbances to its world, step by step.

    Args:
        drawn: The trial's draws (:func:`draw_disturbances`).
        world: The trial's true world (built with a sprung mount when a shift is drawn).
        labels: The recipe's BO labels, in order.
    """

    def __init__(self, drawn: list[Drawn], world: World, labels: list[str]) -> None:
        self.drawn = drawn
        self._world = world
        if any(isinstance(d, DrawnShift) for d in drawn) and world.fixture.mount is None:
            raise ValueError("a fixture shift needs the world built with sprung_mount=True")
        self._bo = [labels.index(d.during) for d in drawn]
        self._t0: list[float | None] = [None] * len(drawn)  # when each one starts [s]
        self._started = [False] * len(drawn)
        self._done = [False] * len(drawn)
        self._push = np.zeros(3)  # the force on the tool now [N]
        self.pending = bool(drawn)
        """Whether a disturbance is yet to start or still acting; once false, :meth:`step` has
        nothing left to do (the fixtures stay where they went, the tool's applied force is zero)."""

    @property
    def push_force_n(self) -> F64:
        """Force the push applies to the tool at this step (3,) [N] (zero outside a pulse)."""
        return self._push

    def step(self, t_s: float, active: tuple[int, ...]) -> list[Event]:
        """Apply what is due at ``t_s`` (before the physics step); the events (kind, data) to log.

        Args:
            t_s: Time of the step [s].
            active: The BOs active at this step (the sequencer's ``active``).
        """
        events: list[Event] = []
        push = np.zeros(3)
        for j, d in enumerate(self.drawn):
            if self._done[j]:
                continue
            if self._t0[j] is None:
                if self._bo[j] not in active:
                    continue
                self._t0[j] = t_s + d.after_s  # after the BO first became active
            t0 = self._t0[j]
            assert t0 is not None
            if t_s < t0:
                continue
            kind = "fixture_shift" if isinstance(d, DrawnShift) else "push"
            if not self._started[j]:
                self._started[j] = True
                start = {"what": kind, "index": j, "during": d.during, **d.describe()}
                events.append(Event(EventKind.DISTURBANCE, start))
            u = (t_s - t0) / d.duration_s
            if isinstance(d, DrawnShift):  # the clamp is knocked to its new place and stays there
                mount = self._world.fixture.mount
                assert mount is not None  # checked at construction
                mount.set_point(self._world.data, np.asarray(d.offset_m) * _smoothstep(u))
                if u >= 1.0:
                    self._done[j] = True
                    where = [float(v) for v in self._world.fixture.true_position_m()]
                    end = {"what": kind, "index": j, "true_feature_m": where}
                    events.append(Event(EventKind.DISTURBANCE_END, end))
            elif u < 1.0:
                push += np.asarray(d.force_n)
            else:
                self._done[j] = True
                events.append(Event(EventKind.DISTURBANCE_END, {"what": kind, "index": j}))
        self._push = push
        data = self._world.data
        data.xfrc_applied[self._world.tip_body_id, :3] = push
        self.pending = not all(self._done)
        return events
