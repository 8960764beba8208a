"""Screw fixtures: push-to-trigger drive, thread pitch, seat and clutch reaction, on small scenes.

The small scenes hold the fixture and a bare screwdriver bit on x/y/z slides and a z hinge with a
50 Nm/rad spring (the rotational stiffness of the screw BO), pushed down by an external force with
its weight compensated; no robot. One end-to-end oracle run covers the whole process.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from blendctl.executor import run_trial
from blendctl.recipe import load_recipe, recipes_dir
from blendctl.sim.fixtures import make_fixture
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.fixtures.screw import TRIGGER_FORCE_N, ScrewFixture
from blendctl.sim.robot import TIP_FRAME, TOOL_LINK
from blendctl.sim.scene import configure

FEATURE_XYZ = np.array([0.4, 0.0, 0.05])
BIT_MASS_KG = 2.0
TWIST_STIFFNESS_NM_RAD = 50.0
SOLREF = (0.004, 1.0)


class BitScene:
    """A screw fixture and a free-floating bit pushed down by :meth:`step`."""

    def __init__(
        self, fixture_name: str, offset_xy_m: tuple[float, float] = (0.0, 0.0), friction: float = 0.9
    ):
        fixture = make_fixture(fixture_name)
        if not isinstance(fixture, ScrewFixture):
            raise TypeError(fixture_name)
        self.fixture = fixture
        spec = mujoco.MjSpec()
        configure(spec, 0.001)
        fixture.add_to(spec, FixturePose((0.4, 0.0, 0.05)), friction, SOLREF)
        tool = spec.worldbody.add_body()
        tool.name = TOOL_LINK
        # Start with the bit over the recess, its tip 0.2 mm above the head top.
        tool.pos = FEATURE_XYZ + np.array([offset_xy_m[0], offset_xy_m[1], 0.0002])
        tool.mass = BIT_MASS_KG
        tool.inertia = np.full(3, 0.01)
        tool.explicitinertial = True
        for name, axis in (("tx", (1, 0, 0)), ("ty", (0, 1, 0)), ("tz", (0, 0, 1))):
            joint = tool.add_joint()
            joint.name, joint.type, joint.axis = name, mujoco.mjtJoint.mjJNT_SLIDE, np.array(axis, float)
            joint.damping = np.array([60.0, 0.0, 0.0])
        twist = tool.add_joint()
        twist.name, twist.type, twist.axis = "twist", mujoco.mjtJoint.mjJNT_HINGE, np.array([0.0, 0.0, 1.0])
        twist.stiffness = np.array([TWIST_STIFFNESS_NM_RAD, 0.0, 0.0])
        twist.damping = np.array([1.0, 0.0, 0.0])
        tip = tool.add_body()
        tip.name = TIP_FRAME
        tip.explicitinertial = True
        bit = tip.add_geom()
        bit.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        bit.size = np.array([fixture.bit_radius_m, 0.015, 0.0])
        bit.pos = np.array([0.0, 0.0, 0.015])  # tip frame at the bit's end, bit above it
        bit.friction = np.array([friction, 0.005, 0.0001])
        bit.solref = np.array(SOLREF)
        bit.group = 1
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        fixture.bind(self.model)
        self._tool = self.model.body(TOOL_LINK).id
        self._twist_q = int(self.model.joint("twist").qposadr[0])

    def step(self, press_n: float) -> dict[str, bool]:
        """One physics step, the bit pushed down with ``press_n`` [N] (weight compensated); then the flags."""
        self.data.xfrc_applied[self._tool, :3] = (0.0, 0.0, BIT_MASS_KG * 9.81 - press_n)
        self.fixture.before_step(self.model, self.data)
        mujoco.mj_step(self.model, self.data)
        flags = self.fixture.flags(self.model, self.data, 0.0)
        assert {type(v) for v in flags.values()} == {bool}, flags  # the truth passes them on as is
        return flags

    def settle(self, press_n: float = 5.0, steps: int = 300) -> None:
        """Let the bit slide into the recess under a light push (well below the trigger)."""
        for k in range(steps):
            self.step(press_n * min(1.0, k / 100))

    @property
    def twist_rad(self) -> float:
        """Rotation of the bit about +z [rad] (the reaction torque turns it against its spring)."""
        return float(self.data.qpos[self._twist_q])


@pytest.mark.parametrize("fixture_name", ["screw_m4", "screw_m8"])
def test_driver_never_turns_below_the_trigger_force_and_always_above_it(fixture_name: str) -> None:
    scene = BitScene(fixture_name)
    scene.settle()
    fixture = scene.fixture
    assert scene.step(5.0)["screw_engaged"]
    # Ramp the push slowly from 5 N to 24 N and hold it: the screw must not turn at all.
    turns0 = fixture.turns(scene.data)
    for k in range(800):
        scene.step(5.0 + 19.0 * min(1.0, k / 400))
        assert fixture.axial_force_n < TRIGGER_FORCE_N and not fixture.running
    assert fixture.turns(scene.data) == turns0
    # Then ramp to 30 N: at every step the screw turns exactly when the bit force is >= 25 N
    # (near 25 N the force dips as the screw moves away under the bit: the driver stutters).
    turns_before = fixture.turns(scene.data)
    n_running = 0
    for k in range(400):
        before = fixture.turns(scene.data)
        scene.step(24.0 + 6.0 * min(1.0, k / 100))
        turned = fixture.turns(scene.data) - before
        pressed = fixture.axial_force_n >= TRIGGER_FORCE_N
        assert fixture.running == pressed
        assert (turned > 0.0) == pressed
        if pressed:
            assert turned == pytest.approx(fixture.speed_rev_s * scene.model.opt.timestep)
            n_running += 1
    assert n_running > 250  # at 30 N it runs steadily
    assert fixture.turns(scene.data) - turns_before == pytest.approx(n_running * fixture.speed_rev_s * 1e-3)


@pytest.mark.parametrize("fixture_name", ["screw_m4", "screw_m8"])
def test_screw_advances_one_pitch_per_turn_then_seats_and_the_clutch_torque_reaches_the_tool(
    fixture_name: str,
) -> None:
    scene = BitScene(fixture_name)
    scene.settle()
    fixture, data = scene.fixture, scene.data
    turns, advance, torque = [], [], []
    seated_at = None
    for k in range(2500):
        flags = scene.step(5.0 + 30.0 * min(1.0, k / 200))  # up to 35 N, as the screw BO
        turns.append(fixture.turns(data))
        advance.append(fixture.advance_m(data))
        torque.append(fixture.reaction_torque_nm)
        if seated_at is None and flags["seated"]:
            seated_at = k
    turns_a, advance_a = np.array(turns), np.array(advance)
    assert seated_at is not None
    # Advance per turn over the run-down (away from the start and the seat): the pitch.
    mask = (turns_a > 1.0) & (turns_a < fixture.turns_to_seat - 1.0)
    pitch = np.polyfit(turns_a[mask], advance_a[mask], 1)[0]
    assert pitch == pytest.approx(fixture.pitch_m, rel=0.005)
    # Seated: the full remaining thread is driven, the screw has stopped turning.
    assert advance_a[-1] == pytest.approx(fixture.remaining_m, abs=1e-5)
    assert turns_a[-1] == pytest.approx(fixture.turns_to_seat, abs=1e-6)
    assert turns_a[-1] == turns_a[-300]
    # While running down the driver reacts with the thread's running torque; seated, the
    # clutch slips at its setting and the tool twists against its 50 Nm/rad spring (a few
    # percent less: static friction between the bit and the recess floor takes some of it).
    run_down = np.array(torque)[mask]
    assert np.allclose(run_down, fixture.run_torque_nm)
    assert torque[-1] == pytest.approx(fixture.clutch_torque_nm)
    assert scene.twist_rad == pytest.approx(fixture.clutch_torque_nm / TWIST_STIFFNESS_NM_RAD, rel=0.1)
    assert fixture.flags(scene.model, data, 0.0)["clutch_slipping"]


@pytest.mark.parametrize(("fixture_name", "offset_m"), [("screw_m4", 0.0015), ("screw_m8", 0.003)])
def test_pressing_on_the_cone_centres_the_bit_from_an_offset_landing(
    fixture_name: str, offset_m: float
) -> None:
    scene = BitScene(fixture_name, offset_xy_m=(0.6 * offset_m, 0.8 * offset_m), friction=1.0)
    engaged = False
    for k in range(600):
        engaged = scene.step(10.0 * min(1.0, k / 200))["screw_engaged"]
    assert engaged
    assert scene.fixture.turns(scene.data) < 0.05  # 10 N does not drive the screw


def test_screw_small_end_to_end_with_oracle_switching(tmp_path: Path) -> None:
    path = recipes_dir() / "screw-small.yaml"
    recipe = load_recipe(path)
    result = run_trial(recipe, path.read_text(encoding="utf-8"), "A", "oracle", 1, tmp_path / "run.mcap")
    assert result.success, result.detail
    assert result.tank_min_j >= 0.0
    assert len(result.bo_end_times_s) == 4
    assert math.isfinite(result.duration_s)
