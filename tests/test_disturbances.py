"""Position disturbances (fixture shift, push) and recovery, on real runs in MuJoCo.

The runs are the touch recipe (a plate: fast) with disturbances added, and peg-lt with a policy
made to miss the hole once (or always), so the recovery the recipe declares is what saves it.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from blendctl import recipe as rc
from blendctl import sequencer
from blendctl.cli import app
from blendctl.dynamics import PandaDynamics
from blendctl.errors import RecipeError
from blendctl.executor import TrialSetup, build_trial_world, run_trial
from blendctl.experiments import scenarios
from blendctl.experiments.plot import _mark_events, plot_run
from blendctl.recipe import load_recipe, parse_recipe, recipes_dir
from blendctl.referee import Referee
from blendctl.runlog import read_run
from blendctl.sim.disturbances import Disturber, DrawnShift, draw_disturbances
from blendctl.sim.fixtures.base import FixturePose
from blendctl.sim.fixtures.mount import CLAMP_HOLDING_FORCE_N, CLAMP_STIFFNESS_N_PER_M
from blendctl.sim.robot import panda_urdf_with_tool
from blendctl.sim.scene import World, build_world
from blendctl.sim.tools import TOOLS
from blendctl.sim.truth import GroundTruth
from blendctl.state import F64
from blendctl.switching.base import SwitchInput
from blendctl.switching.oracle import OraclePolicy
from blendctl.timeline import bo_timeline
from blendctl.vocabulary import PQM_NAMES, EndCause, EventKind, Method


def _data(name: str) -> dict[str, Any]:
    return dict(yaml.safe_load((recipes_dir() / f"{name}.yaml").read_text(encoding="utf-8")))


def _recipe(data: dict[str, Any]) -> tuple[rc.Recipe, str]:
    text = yaml.safe_dump(data, sort_keys=False)
    return parse_recipe(text, "test.yaml"), text


SHIFT = {
    "kind": "fixture_shift",
    "during": "establish_contact",
    "after_s": [0.1, 0.1],
    "distance_m": [0.002, 0.002],
    "direction_rad": [0.0, 0.0],
    "duration_s": 0.05,
}
PUSH = {
    "kind": "push",
    "during": ["establish_contact"],
    "after_s": [0.3, 0.3],
    "force_n": [20.0, 20.0],
    "duration_s": [0.2, 0.2],
    "direction_rad": [0.0, 0.0],
}


def _touch_with(*disturbances: dict[str, Any]) -> tuple[rc.Recipe, str]:
    data = _data("touch")
    data["simulation"]["disturbances"] = list(disturbances)
    return _recipe(data)


def _events(log: Path, kind: EventKind) -> list[dict[str, Any]]:
    return [e for e in read_run(log).events if e["kind"] == kind]


def test_a_fixture_shift_moves_the_true_fixture_and_not_the_believed_one() -> None:
    recipe, _ = _touch_with(SHIFT)
    setup = TrialSetup.draw(recipe, 1)
    believed, true_pose, world = build_trial_world(recipe, "A", setup)
    drawn = draw_disturbances(recipe, 1)
    assert isinstance(drawn[0], DrawnShift) and drawn[0].offset_m == pytest.approx((0.002, 0.0, 0.0))
    labels = [bo.label for bo in recipe.bos]
    disturber = Disturber(drawn, world, labels)
    frame = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "plate_frame")
    mujoco.mj_forward(world.model, world.data)
    before = world.data.xpos[frame].copy()
    contact = labels.index("establish_contact")
    kinds, pending = [], []
    for k in range(400):  # 0.4 s with establish_contact active from t = 0
        kinds += [e.kind for e in disturber.step(k * 1e-3, (contact,))]
        pending.append(disturber.pending)
        mujoco.mj_step(world.model, world.data)
    assert kinds == [EventKind.DISTURBANCE, EventKind.DISTURBANCE_END]
    # pending until the step that ends the shift, then never again (the loop stops calling step)
    assert pending[0] and not pending[-1] and pending == sorted(pending, reverse=True)
    # the part followed its clamp's set-point on the spring and settled there (250 ms after the move)
    np.testing.assert_allclose(world.data.xpos[frame] - before, [0.002, 0.0, 0.0], atol=1e-9)
    world.fixture.follow(world.data)  # the truth reads it where it is (GroundTruth.update does this)
    np.testing.assert_allclose(
        world.fixture.true_position_m(), np.add(true_pose.position_m, [0.002, 0, 0]), atol=1e-9
    )
    # the truth is read in the moved frame: the old feature point is now 2 mm off in fixture x
    old_feature = world.fixture.to_fixture_frame(np.asarray(true_pose.position_m))
    assert np.linalg.norm(old_feature) == pytest.approx(0.002, abs=1e-9)
    assert believed.position_m == recipe.positions.A.xyz_m  # the controller's belief is the recipe's


@pytest.mark.slow
def test_the_run_log_records_the_shift_and_the_true_pose_after_it(tmp_path: Path) -> None:
    recipe, text = _touch_with(SHIFT)
    log = tmp_path / "shift.mcap"
    result = run_trial(recipe, text, "A", Method.ORACLE, 1, log)
    start, end = _events(log, EventKind.DISTURBANCE), _events(log, EventKind.DISTURBANCE_END)
    assert [e["what"] for e in start] == ["fixture_shift"] and start[0]["offset_m"] == pytest.approx(
        [0.002, 0, 0]
    )
    assert end[0]["t_s"] - start[0]["t_s"] == pytest.approx(0.05, abs=1.5e-3)
    meta = read_run(log).metadata
    true = [float(v) for v in meta["true_feature_m"].split(",")]
    # where the part is when its set-point arrives: behind it by the spring's lag, about 2 zeta /
    # omega = 7 ms of the move for the 1.35 kg plate on 1e5 N/m (measured: 0.26 mm short of 2 mm)
    moved = np.subtract(end[0]["true_feature_m"], true)
    assert 0.0015 < moved[0] < 0.002 and moved[1:] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert meta["goal_position_m"] == ",".join(repr(float(v)) for v in recipe.positions.A.xyz_m)
    assert result.reason in ("success", "process_not_complete")  # the plate is flat: touch still works


@pytest.mark.slow
def test_a_push_is_applied_as_drawn_and_the_f_ext_estimate_sees_it(tmp_path: Path) -> None:
    recipe, text = _touch_with(PUSH)
    log = tmp_path / "push.mcap"
    run_trial(recipe, text, "A", Method.ORACLE, 1, log)
    (start,), (end,) = _events(log, EventKind.DISTURBANCE), _events(log, EventKind.DISTURBANCE_END)
    assert start["what"] == "push" and start["force_n"] == pytest.approx([20.0, 0.0, 0.0])
    assert end["t_s"] - start["t_s"] == pytest.approx(0.2, abs=1.5e-3)
    run = read_run(log)
    t, f_ext = run.t_s, run.fields["wrench_ext_est"]
    during = (t > start["t_s"] + 0.05) & (t < end["t_s"])  # the observer's 5 ms settled
    before = (t > start["t_s"] - 0.1) & (t < start["t_s"])
    seen = f_ext[during, 0].mean() - f_ext[before, 0].mean()
    assert seen == pytest.approx(20.0, abs=2.0)  # the force acts on the robot along +x


@pytest.mark.slow
def test_every_method_meets_the_same_disturbances_for_a_seed(tmp_path: Path) -> None:
    recipe, text = _touch_with(SHIFT, PUSH)
    drawn = {}
    for method in (Method.ORACLE, Method.BASELINE):
        log = tmp_path / f"{method}.mcap"
        run_trial(recipe, text, "A", method, 7, log)
        drawn[method] = [
            {k: v for k, v in e.items() if k != "t_s"} for e in _events(log, EventKind.DISTURBANCE)
        ]
    assert drawn[Method.ORACLE] == drawn[Method.BASELINE] and len(drawn[Method.ORACLE]) == 2
    ranged, _ = _touch_with({**SHIFT, "distance_m": [0.0005, 0.003], "direction_rad": [-3.14, 3.14]})
    assert draw_disturbances(ranged, 7) == draw_disturbances(ranged, 7) != draw_disturbances(ranged, 8)


class _MissesTheHole(OraclePolicy):
    """The oracle, except that find_hole ends at once the first ``misses`` times it starts."""

    def __init__(self, truth: GroundTruth, misses: int) -> None:
        super().__init__(truth)
        self._misses = misses
        self._starts = 0

    def bo_started(self, index: int, bo: rc.BO) -> None:
        super().bo_started(index, bo)
        if bo.kind == "find_hole":
            self._starts += 1

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        if inp.bo.kind == "find_hole" and self._starts <= self._misses:
            return EndCause.DETECTOR  # a wrong switch: the peg is still on the flat
        return super().done(inp, start_position)


def _peg_with_recovery() -> tuple[rc.Recipe, str]:
    data = _data("peg-lt")
    data["simulation"]["recovery"] = True
    return _recipe(data)


@pytest.mark.slow
def test_a_run_made_to_miss_is_recovered_and_completes(tmp_path: Path) -> None:
    recipe, text = _peg_with_recovery()
    log = tmp_path / "miss.mcap"
    result = run_trial(
        recipe, text, "A", Method.ORACLE, 1, log, policy_factory=lambda truth: _MissesTheHole(truth, 1)
    )
    (rec,) = _events(log, EventKind.RECOVERY)
    assert (rec["from_bo"], rec["to_bo"], rec["try"]) == ("insert", "move_to_pose", 1)
    assert rec["reason"] == "no_progress"
    assert result.success is False and result.reason == "premature_transition"  # strict: the paper's verdict
    assert result.completed is True and result.recoveries == 1
    outcome = read_run(log).outcome
    assert outcome is not None and outcome["completed"] is True and outcome["recoveries"] == 1
    # plot shows it: the recovery has its own mark and legend entry
    png = plot_run(log, tmp_path / "miss.png")
    assert png.stat().st_size > 0
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    run = read_run(log)
    labels = [h.get_label() for h in _mark_events([ax], run, bo_timeline(run))]
    plt.close(fig)
    assert "recovery (back to an earlier BO)" in labels


@pytest.mark.slow
def test_recoveries_used_up_end_the_run_with_a_clear_reason(tmp_path: Path) -> None:
    recipe, text = _peg_with_recovery()
    log = tmp_path / "always.mcap"
    result = run_trial(
        recipe, text, "A", Method.ORACLE, 1, log, policy_factory=lambda truth: _MissesTheHole(truth, 99)
    )
    assert [e["try"] for e in _events(log, EventKind.RECOVERY)] == [1, 2]
    assert result.success is False and result.completed is False
    assert result.reason == "premature_transition"
    assert "2 recoveries to move_to_pose used up" in result.detail


@pytest.mark.slow
def test_recovery_off_keeps_the_strict_run(tmp_path: Path) -> None:
    """Off (the default), the same miss ends the run at the premature transition, as in the paper."""
    recipe = load_recipe(recipes_dir() / "peg-lt.yaml")
    assert recipe.simulation.recovery is False
    log = tmp_path / "strict.mcap"
    result = run_trial(
        recipe, (recipes_dir() / "peg-lt.yaml").read_text(), "A", Method.ORACLE, 1, log,
        policy_factory=lambda truth: _MissesTheHole(truth, 1),
    )  # fmt: skip
    assert result.reason == "premature_transition" and not result.completed and result.recoveries == 0
    assert not _events(log, EventKind.RECOVERY)


RECOVER = ("bos", 3, "recover")
DISTURBANCES = ("simulation", "disturbances")
BAD = [
    (RECOVER, {"back_to": "unplug", "when": ["timeout"], "max_tries": 1}, "bos.3.recover.back_to"),
    (RECOVER, {"back_to": "insert", "when": ["timeout"], "max_tries": 1}, "bos.3.recover.back_to"),
    (
        ("bos", 1, "recover"),
        {"back_to": "find_hole", "when": ["timeout"], "max_tries": 1},
        "bos.1.recover.back_to",
    ),
    (
        ("bos", 2, "recover"),
        {"back_to": "move_to_pose", "when": ["no_progress"], "max_tries": 1},
        "recover.when",
    ),
    (DISTURBANCES, [{**SHIFT, "during": "plug"}], "simulation.disturbances.0.during"),
    (DISTURBANCES, [{**SHIFT, "during": "find_hole", "distance_m": [-0.001, 0.002]}], "distance_m"),
    (DISTURBANCES, [{**PUSH, "during": "insert", "force_n": [-5.0, 10.0]}], "force_n"),
]


def _bad_peg_lt(path: tuple[str | int, ...], value: object) -> str:
    """The peg-lt recipe's YAML with the entry at ``path`` set to ``value``."""
    data = _data("peg-lt")
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return yaml.safe_dump(data, sort_keys=False)


@pytest.mark.parametrize(("path", "value", "field"), BAD, ids=[b[2] for b in BAD])
def test_bad_recoveries_and_disturbances_are_refused_naming_the_field(
    path: tuple[str | int, ...], value: object, field: str
) -> None:
    with pytest.raises(RecipeError) as info:
        parse_recipe(_bad_peg_lt(path, value), "bad.yaml")
    message = str(info.value)
    assert field in message and "line" in message, message


@pytest.mark.parametrize(("path", "value", "field"), BAD, ids=[b[2] for b in BAD])
def test_validate_refuses_them_with_exit_2_and_the_line(
    path: tuple[str | int, ...], value: object, field: str, tmp_path: Path
) -> None:
    bad, text = tmp_path / "bad.yaml", _bad_peg_lt(path, value)
    bad.write_text(text, encoding="utf-8")
    result = CliRunner().invoke(app, ["validate", str(bad)])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)  # a usage error, not a traceback
    named = re.search(rf"{re.escape(str(bad))}:(\d+): (\S+):", result.stderr)
    assert named is not None and field in named.group(2), result.stderr
    # the line named is the field's key or its value just below it
    lines = text.splitlines()[: int(named.group(1))]
    key = field.rsplit(".", 1)[-1] + ":"
    assert any(key in line for line in lines[-3:]), (lines[-3:], field)


def _hold_arm_clear(world: World, steps: int) -> None:
    """Step with the arm held still by its own bias torques, the tool far from the fixture."""
    model, data = world.model, world.data
    data.qpos[:7] = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
    mujoco.mj_forward(model, data)
    for _ in range(steps):
        data.ctrl[:7] = data.qfrc_bias[:7]
        mujoco.mj_step(model, data)


def test_only_a_recipe_that_bumps_the_fixture_mounts_it_on_springs() -> None:
    recipe, _ = _touch_with(PUSH)
    _, _, static = build_trial_world(recipe, "A", TrialSetup.draw(recipe, 1))
    assert static.fixture.mount is None and static.model.nu == 7 and static.model.njnt == 7
    recipe, _ = _touch_with(SHIFT)
    _, _, sprung = build_trial_world(recipe, "A", TrialSetup.draw(recipe, 1))
    assert sprung.fixture.mount is not None and sprung.model.nu == 10 and sprung.model.njnt == 10


@pytest.mark.parametrize("fixture", ["peg_hole_6mm", "usb_socket", "screw_m4"])
def test_the_sprung_fixture_rests_exactly_where_the_static_one_stands(fixture: str) -> None:
    pose = FixturePose((0.45, -0.1, 0.05), 0.3, (0.002, 0.001))  # yawed and tilted
    tool = {"peg_hole_6mm": "peg_6mm", "usb_socket": "usb_plug", "screw_m4": "screwdriver"}[fixture]
    static = build_world(tool, fixture, pose, 0.3, 1e-3)
    sprung = build_world(tool, fixture, pose, 0.3, 1e-3, sprung_mount=True)
    frame = static.fixture.frame_body
    mujoco.mj_forward(static.model, static.data)
    mujoco.mj_forward(sprung.model, sprung.data)
    xpos = static.data.body(frame).xpos.copy()
    assert np.array_equal(sprung.data.body(frame).xpos, xpos)
    np.testing.assert_allclose(sprung.data.body(frame).xmat, static.data.body(frame).xmat, atol=1e-15)
    _hold_arm_clear(sprung, 1000)  # 1 s: no sag under gravity, no drift, the spring at rest
    mount = sprung.fixture.mount
    assert mount is not None and mount.mass_kg > 0.0
    # the peg block has no moving part: exactly still. The socket's preloaded tabs and the screw's
    # weight on its tilted slide push on their blocks: 1e-17 to 1e-14 m
    if fixture == "peg_hole_6mm":
        assert np.array_equal(mount.displacement(sprung.data), np.zeros(3))
        assert np.array_equal(sprung.data.body(frame).xpos, xpos)
    assert np.abs(mount.displacement(sprung.data)).max() < 1e-12


def test_the_clamp_holds_its_part_up_to_its_holding_force() -> None:
    world = build_world(
        "peg_6mm", "peg_hole_6mm", FixturePose((0.45, -0.1, 0.05)), 0.3, 1e-3, sprung_mount=True
    )
    mount = world.fixture.mount
    assert mount is not None and mount.mass_kg == pytest.approx(2700 * 0.05 * 0.05 * 0.022)  # 0.15 kg
    frame = world.model.body(world.fixture.frame_body).id
    world.data.xfrc_applied[frame, :3] = [50.0, 0.0, 0.0]  # a steady sideways load: elastic
    _hold_arm_clear(world, 300)
    assert mount.displacement(world.data)[0] == pytest.approx(50.0 / CLAMP_STIFFNESS_N_PER_M, rel=1e-3)
    world.data.xfrc_applied[frame, :3] = [400.0, 0.0, 0.0]  # above the holding force: it slips
    for _ in range(20):
        world.data.ctrl[:7] = world.data.qfrc_bias[:7]
        mujoco.mj_step(world.model, world.data)
    clamp = world.model.actuator(f"{world.fixture.frame_body}_clamp_x").id
    assert world.data.actuator_force[clamp] == pytest.approx(-CLAMP_HOLDING_FORCE_N)
    assert mount.displacement(world.data)[0] > CLAMP_HOLDING_FORCE_N / CLAMP_STIFFNESS_N_PER_M


@pytest.mark.slow
def test_a_2mm_bump_with_the_peg_engaged_drags_it_within_what_the_springs_explain(
    tmp_path: Path,
) -> None:
    # peg-lt at training position T1, oracle, seed 1, the shift-insert-2mm scenario's bump, 0.6 s
    # into the insert: the peg 5 mm deep in the bore (15 um clearance). The scenario's own 0.1-0.4 s
    # mostly meets it still on the chamfer, where the part's slope strikes it (docs/bump-model.md).
    path = recipes_dir() / "peg-lt.yaml"
    sets = [*scenarios.overrides("shift-insert-2mm"), "simulation.disturbances.0.after_s=[0.6, 0.6]"]
    recipe, text = rc.apply_overrides(path.read_text(encoding="utf-8"), sets, path.name)
    truth_box: list[GroundTruth] = []

    def factory(port: GroundTruth) -> OraclePolicy:
        truth_box.append(port)
        return OraclePolicy(port)

    log = tmp_path / "bump.mcap"
    forces: list[float] = []
    real_check = Referee.check

    def check(self: Referee, t_s: float) -> None:
        f = truth_box[0].fixture_force_n
        forces.append(float(np.linalg.norm(f)))
        real_check(self, t_s)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(Referee, "check", check)
        result = run_trial(recipe, text, "T1", Method.ORACLE, 1, log, policy_factory=factory, foxglove=False)
    run = read_run(log)
    start = next(e for e in run.events if e["kind"] == EventKind.DISTURBANCE)
    end = next(e for e in run.events if e["kind"] == EventKind.DISTURBANCE_END)
    k0 = round(start["t_s"] / 1e-3)
    peak = max(forces[k0 : k0 + 300])  # the 0.3 s from the bump's start
    # What explains it: the hole drags the peg, and the arm resists with the insert's impedance
    # (K 200 N/m sideways, critically damped on the arm's own inertia) and its inertia, while the
    # part carries the insert's 8 N press. With the set-point's smoothstep over T = 50 ms
    # (d = 2 mm: v_max = 1.5 d / T = 0.06 m/s, a_max = 6 d / T^2 = 4.8 m/s^2) and Lambda the largest
    # eigenvalue of the arm's horizontal Cartesian inertia at the bump:
    #   |F| <= K d + 2 sqrt(Lambda K) v_max + Lambda a_max + f_press
    # and never more than the clamp can push: sqrt(2) x 250 N + m a.
    dyn = PandaDynamics(panda_urdf_with_tool(TOOLS[recipe.tool]))
    q = run.fields["q"][k0].astype(float)
    _, minv, _, _, jac, _, _ = dyn.compute(q, np.zeros(7))
    lam_xyz = np.linalg.inv(jac[:3] @ minv @ jac[:3].T)
    lam = float(np.linalg.eigvalsh(lam_xyz[:2, :2]).max())  # the bump is horizontal
    d, duration = 0.002, 0.05
    k_arm, f_press = 200.0, 8.0
    bound = k_arm * d + 2 * (lam * k_arm) ** 0.5 * 1.5 * d / duration + lam * 6 * d / duration**2 + f_press
    assert 0.5 < lam < 15.0  # kg: a Panda's tip
    assert peak <= bound, (peak, bound, lam)
    assert peak <= 2**0.5 * CLAMP_HOLDING_FORCE_N
    # the peg was dragged with the hole and went on to full depth; the part sits 2 mm over
    moved = np.subtract(end["true_feature_m"], [float(v) for v in run.metadata["true_feature_m"].split(",")])
    assert np.hypot(*moved[:2]) == pytest.approx(d, abs=3e-4)
    assert result.success, result.detail


@pytest.mark.slow
@pytest.mark.parametrize("bounded", [True, False])
def test_a_push_during_the_descent_no_longer_moves_the_landing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, bounded: bool
) -> None:
    """screw-small at T1: 25 N for 0.14 s, 0.3 s into establish contact (the bit in free space).
    The descent's sideways force integral is bounded (``descent_integral_limits``): the bit lands
    within the approach's 0.5 mm (and the head's recess's 1.7 mm) of the believed axis. Without
    the bound it kept K_i times the push's impulse, 1.75 N against 700 N/m: 2.5 mm off."""
    if not bounded:
        monkeypatch.setattr(sequencer, "descent_integral_limits", lambda k, tol: np.full(6, math.inf))
    data = yaml.safe_load((recipes_dir() / "screw-small.yaml").read_text(encoding="utf-8"))
    push = {"kind": "push", "during": "establish_contact", "after_s": [0.3, 0.3], "force_n": [25.0, 25.0]}
    data["simulation"] |= {
        "disturbances": [{**push, "duration_s": [0.14, 0.14], "direction_rad": [0.0, 0.0]}]
    }
    text = yaml.safe_dump(data)
    log = tmp_path / "descent.mcap"
    result = run_trial(parse_recipe(text), text, "T1", Method.ORACLE, 1000, log)
    run = read_run(log)
    (landed,) = [
        e["t_s"] for e in run.events if e["kind"] == EventKind.TRUE_END and e["bo"] == "establish_contact"
    ]
    pqm = run.fields["pqm"][int(np.searchsorted(run.t_s, landed))]
    off_m = math.hypot(pqm[PQM_NAMES.index("dist_x")], pqm[PQM_NAMES.index("dist_y")])
    if bounded:
        assert off_m < 0.0005 + 0.0002 and result.success  # the approach's tolerance, and its own error
    else:
        assert off_m > 0.002 and not result.success  # beyond the recess's capture: find_screw times out
