"""Per-trial uncertainty of the world, drawn from the run's seed (docs/design.md: same seed, same run).

What a real cell leaves uncertain, each magnitude set (and justified) in the recipe's
``simulation.randomisation``: where the fixture truly stands (x, y, height, yaw, tilt) against
where the recipe believes it is; how the real tool differs from the controller's model of it
(tool-centre-point length, load mass and centre of mass); friction; the fixture's retention
springs; the start configuration. Sensor noise is drawn separately, per step, by the executor.

The controller is never handed a :class:`TrialSetup`: it knows the recipe's believed pose and
the nominal tool. The simulator builds the true world from it, and the log's metadata records
both sides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from blendctl import recipe as rc
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.tools import TOOLS, ToolError

READY_Q = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
"""Start configuration before the per-trial spread: the Panda's ready pose, tool pointing down."""


@dataclass(frozen=True)
class TrialSetup:
    """The uncertain parts of one trial's world."""

    seed: int
    fixture_offset_m: tuple[float, float, float]
    """True minus believed feature position, base frame [m] (x, y in a disc; z uniform)."""
    fixture_yaw_error_rad: float
    """True minus believed fixture yaw about base z [rad]."""
    fixture_tilt_rad: tuple[float, float]
    """Tilt of the fixture's axis as a rotation vector about base x and y [rad]."""
    friction: float
    """Sliding friction coefficient of tool-fixture contact [-]."""
    q_start: tuple[float, ...]
    """Start joint configuration (7,) [rad]."""
    tool_error: ToolError
    """True minus modelled tool."""
    retention_scale: float
    """Factor on the fixture's retention springs [-]."""

    @classmethod
    def draw(cls, recipe: rc.Recipe, seed: int) -> TrialSetup:
        """Draw every uncertain quantity of the trial from ``seed``.

        Raises:
            ValueError: ``seed`` is negative (numpy seeds are non-negative integers).
        """
        rnd = recipe.simulation.randomisation
        rng = np.random.default_rng(seed)
        radius = rnd.fixture_offset_m * math.sqrt(rng.uniform())
        angle = rng.uniform(0.0, 2 * math.pi)
        friction = rng.uniform(*rnd.friction)
        spread = rng.uniform(-rnd.start_joint_spread_rad, rnd.start_joint_spread_rad, size=7)
        # Drawn after the draws above so that adding a source keeps the older ones as they were.
        dz = rng.uniform(-rnd.fixture_height_m, rnd.fixture_height_m)
        yaw = rng.uniform(-rnd.fixture_yaw_rad, rnd.fixture_yaw_rad)
        tilt = rnd.fixture_tilt_rad * rng.uniform()
        tilt_dir = rng.uniform(0.0, 2 * math.pi)
        d_len = rng.uniform(-rnd.tool_length_m, rnd.tool_length_m)
        d_mass = rng.uniform(-rnd.tool_mass_fraction, rnd.tool_mass_fraction) * TOOLS[recipe.tool].mass_kg
        d_com = rng.uniform(-rnd.tool_com_m, rnd.tool_com_m, size=3)
        retention = rng.uniform(*rnd.retention_scale)
        return cls(
            seed=seed,
            fixture_offset_m=(radius * math.cos(angle), radius * math.sin(angle), float(dz)),
            fixture_yaw_error_rad=float(yaw),
            fixture_tilt_rad=(tilt * math.cos(tilt_dir), tilt * math.sin(tilt_dir)),
            friction=float(friction),
            q_start=tuple(float(a + b) for a, b in zip(READY_Q, spread, strict=True)),
            tool_error=ToolError(
                length_m=float(d_len),
                mass_kg=float(d_mass),
                com_m=(float(d_com[0]), float(d_com[1]), float(d_com[2])),
            ),
            retention_scale=float(retention),
        )

    def true_pose(self, believed: FixturePose) -> FixturePose:
        """Where the fixture truly stands, given where the recipe believes it is (untilted)."""
        (x, y, z), (dx, dy, dz) = believed.position_m, self.fixture_offset_m
        return FixturePose(
            position_m=(x + dx, y + dy, z + dz),
            yaw_rad=believed.yaw_rad + self.fixture_yaw_error_rad,
            tilt_rad=self.fixture_tilt_rad,
        )
