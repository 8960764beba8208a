"""The world's ground truth: the port through which only the oracle and the referee see the simulator.

A real robot has no such port. The controller, the baseline and the learned detector are never
handed a :class:`GroundTruth`; the oracle (an upper bound, and how training data is recorded)
and the referee (who judges the run) are, at construction. A leak is then impossible by
construction; ``tests/test_leaks.py`` checks it by replacing the truth with garbage.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from blendctl.state import F64

if TYPE_CHECKING:
    from blendctl.sim.scene import World


class GroundTruth:
    """Contact wrench and fixture flags of the simulator, read once per control step."""

    def __init__(self, world: World) -> None:
        self._world = world
        self.wrench_true: F64 = np.zeros(6)
        """All contacts on the tool, acting on the robot, about the tool tip (6,) [N, Nm]."""
        self.normal_force_n = 0.0
        """Sum of the normal-force magnitudes of the tool-fixture contacts [N] (marks contact; a
        part squeezed from several sides adds up here without any net load on it)."""
        self.fixture_force_n: F64 = np.zeros(3)
        """Net force the tool exerts on the fixture, its contacts' forces summed as vectors, base
        frame (3,) [N]: the load the part carries (the referee's damage verdict)."""
        self.flags: dict[str, bool] = {}
        """Fixture flags (``contact``, ``inserted``, ...) of this step."""

    def update(self) -> None:
        """Read this step's truth (before the controller acts)."""
        world = self._world
        world.fixture.follow(world.data)  # a bumped fixture on its sprung mount moves
        self.wrench_true, self.normal_force_n, self.fixture_force_n = world.true_contact_wrench()
        # Python bools already (Fixture.flags), as the referee's "is False" needs
        self.flags = world.fixture.flags(world.model, world.data, self.normal_force_n)

    def process_complete(self) -> bool:
        """Whether the fixture's success condition holds now (docs/design.md)."""
        return self._world.fixture.process_complete(self.flags)
