"""Scene builder: Panda + tool + table + fixture compiled into one MuJoCo model.

Options set explicitly (the URDF import would give Euler, pyramidal cones and 2 ms):
dt from the recipe (1 ms), ``implicitfast`` integration, elliptic friction cones, armature
and joint damping 0 in both MuJoCo and pinocchio. Robot link geoms do not collide (the
workspace keeps the arm clear of the table); only the tool collides, with the table and
the fixture. Inertia comes from the URDF alone (``inertiafromgeom=false``), so the tool's
collision geoms add no mass and the two dynamics models stay identical.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from blendctl.sim.contacts import contact_wrench, geom_mask
from blendctl.sim.fixtures import make_fixture
from blendctl.sim.fixtures.base import FIXTURE_GROUP, Fixture, FixturePose
from blendctl.sim.robot import JOINT_NAMES, TIP_FRAME, TORQUE_LIMITS_NM, panda_urdf_with_tool
from blendctl.sim.tools import TOOLS, Tool, ToolError
from blendctl.state import F64

TOOL_GROUP = 1
CONTACT_SOLREF = (0.004, 1.0)  # stiffer than MuJoCo's default 0.02: ~10 um penetration (docs/design.md)
CCD_TOLERANCE_M = 1e-9
"""Convergence tolerance of MuJoCo's convex collider (default 1e-6) [m].

The fixtures' clearances are tens of um. With the default, cylinder-box pairs (a peg sliding
over a top surface or entering a bore at 15-35 um clearance) return wrong normals and depths
(measured: spurious contact forces of 300-900 N, pegs stuck in the mouth); 1e-9 removes them.
"""
CCD_ITERATIONS = 100
"""Iteration cap of the convex collider (default 35) [-]."""
MULTI_CCD = False
"""MuJoCo's multi-point convex collision (on by default in MuJoCo 4) is switched off.

With it on, a peg's flat end resting across the edge between a hole's top ring and its 45
degree chamfer plates returned a contact 2.65 mm deep with a horizontal normal (measured:
one-step spikes of 600-1900 N, peg-ht at A, seeds 101 and 105) where the true overlap is a few
um; with it off the same landings give the expected forces. Flat faces then touch at one point
per geom pair, which the fixtures' many box segments make up for.
"""


@dataclass
class World:
    """A compiled scene and the handles the executor and the ground truth need."""

    model: mujoco.MjModel
    data: mujoco.MjData
    urdf_xml: str
    tool: Tool
    fixture: Fixture
    tip_body_id: int
    tool_geom_ids: frozenset[int]
    fixture_geom_ids: frozenset[int]

    def __post_init__(self) -> None:
        self._tool_mask = geom_mask(self.model, self.tool_geom_ids)
        self._not_tool_mask = ~self._tool_mask
        self._fixture_mask = geom_mask(self.model, self.fixture_geom_ids)

    def true_contact_wrench(self) -> tuple[F64, float, F64]:
        """Wrench of all contacts on the tool, acting on the robot, at the tool tip (base frame).

        Returns:
            ((6,) [N, Nm] force and moment about the tip point; of the tool-fixture contacts, the
            sum of their normal-force magnitudes [N] and the net force (3,) [N] the tool exerts on
            the fixture).
        """
        data = self.data
        return contact_wrench(
            data, self._tool_mask, self._not_tool_mask, self._fixture_mask, data.xpos[self.tip_body_id]
        )


def configure(spec: mujoco.MjSpec, dt_s: float) -> None:
    """Simulation options of every blendctl scene (also for small test scenes of a fixture).

    dt, ``implicitfast`` integration, elliptic friction cones, the collider precision the
    fixtures' clearances need, and inertia from explicit inertials only.
    """
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = dt_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.ccd_tolerance = CCD_TOLERANCE_M
    spec.option.ccd_iterations = CCD_ITERATIONS
    if not MULTI_CCD:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_MULTICCD


def _add_tool_geoms(spec: mujoco.MjSpec, tool: Tool, friction: float) -> None:
    body = spec.body(TIP_FRAME)
    for i, g in enumerate(tool.geoms):
        geom = body.add_geom()
        geom.name = f"tool_{i}"
        geom.type = mujoco.mjtGeom.mjGEOM_BOX if g.shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
        geom.size = np.array(g.size_m)
        geom.pos = np.array(g.center_in_tip_m)
        geom.friction = np.array([friction, 0.005, 0.0001])
        geom.solref = np.array(CONTACT_SOLREF)
        geom.group = TOOL_GROUP
        geom.rgba = np.array([0.8, 0.5, 0.2, 1.0])


def build_world(
    tool_name: str,
    fixture_name: str,
    pose: FixturePose,
    friction: float,
    dt_s: float,
    tool_error: ToolError | None = None,
    retention_scale: float = 1.0,
    drawable: bool = False,
    sprung_mount: bool = False,
) -> World:
    """Compile the scene with the fixture's feature at its true ``pose``.

    Args:
        tool_name: Tool of the recipe (its nominal model is what the controller knows).
        fixture_name: Fixture of the recipe.
        pose: True pose of the fixture's feature.
        friction: Sliding friction of tool-fixture contact [-].
        dt_s: Physics step [s].
        tool_error: How the real tool differs from its model (None: it is the model).
        retention_scale: Factor on the fixture's retention springs [-].
        drawable: Keep the arm's link meshes (non-colliding) to draw them; the dynamics are the
            same (:func:`~blendctl.sim.robot.panda_urdf_with_tool`).
        sprung_mount: Clamp the fixture on a sprung planar mount (a trial that bumps it) instead
            of welding it to the world (:mod:`blendctl.sim.fixtures.mount`).

    Raises:
        ModelError: The fixture cannot be built at ``pose``.
    """
    tool = TOOLS[tool_name] if tool_error is None else tool_error.applied_to(TOOLS[tool_name])
    urdf = panda_urdf_with_tool(tool, drawable)
    spec = mujoco.MjSpec.from_string(urdf)
    configure(spec, dt_s)
    for joint in spec.joints:
        joint.armature = 0.0
        joint.damping = np.zeros_like(joint.damping)
        joint.frictionloss = 0.0
    for geom in spec.geoms:  # robot links: no collisions
        geom.contype = 0
        geom.conaffinity = 0
    for name, limit in zip(JOINT_NAMES, TORQUE_LIMITS_NM, strict=True):
        act = spec.add_actuator()
        act.name = f"motor_{name}"
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_motor()
        act.ctrllimited = 1
        act.ctrlrange = np.array([-limit, limit])
    table = spec.worldbody.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = np.array([0.8, 0.8, 0.02])
    table.pos = np.array([0.3, 0.0, -0.02])
    table.group = FIXTURE_GROUP
    _add_tool_geoms(spec, tool, friction)
    fixture = make_fixture(fixture_name)
    fixture.retention_scale = retention_scale
    fixture.sprung = sprung_mount
    fixture.add_to(spec, pose, friction, CONTACT_SOLREF)
    fixture.finish_mount(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    fixture.bind_mount(model)
    fixture.bind(model)
    groups = model.geom_group
    return World(
        model=model,
        data=data,
        urdf_xml=urdf,
        tool=tool,
        fixture=fixture,
        tip_body_id=model.body(TIP_FRAME).id,
        tool_geom_ids=frozenset(int(i) for i in np.flatnonzero(groups == TOOL_GROUP)),
        fixture_geom_ids=frozenset(int(i) for i in np.flatnonzero(groups == FIXTURE_GROUP)),
    )
