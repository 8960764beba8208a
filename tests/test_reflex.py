"""The robot's collision reflex: its filter and thresholds, the stop in the sequencer, and whole runs.

The filter's maths is checked against the closed form of a first-order low-pass; the sequencer's
stop, hold and error recovery on hand-made states (:mod:`states`); and two runs of the touch
recipe at the training position T1 (fast: a plate) show a push tripping the reflex and being
recovered, and a damaged part staying a strict failure however the reflex and recovery act.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
import yaml
from states import make_state

from blendctl import recipe as rc
from blendctl.control.reflex import AXES, CollisionReflex, lowpass, lowpass_gain, tripped
from blendctl.errors import RecipeError
from blendctl.executor import run_trial
from blendctl.experiments.plot import _mark_events
from blendctl.recipe import parse_recipe, recipes_dir
from blendctl.referee import RunEnded
from blendctl.runlog import read_run
from blendctl.sequencer import BOSequencer
from blendctl.state import F64
from blendctl.switching.base import SwitchInput
from blendctl.timeline import bo_timeline, event_rows
from blendctl.vocabulary import EndCause, EventKind, Method

DT = 1e-3


# --- the filter and the thresholds ---------------------------------------------------------------


@pytest.mark.parametrize("dt_s", [1e-3, 2e-3])
def test_the_lowpass_follows_a_step_as_a_first_order_lag(dt_s: float) -> None:
    """A step of h: y_k = h (1 - exp(-k dt / T_f)) at every sample, for any dt (exact discretisation)."""
    tau, h = 0.01, np.array([50.0, -30.0, 10.0, 1.0, -2.0, 0.5])
    gain = lowpass_gain(dt_s, tau)
    assert gain == pytest.approx(1.0 - math.exp(-dt_s / tau), rel=1e-12)
    y = np.zeros(6)
    for k in range(1, 60):
        lowpass(y, h, gain)
        assert y == pytest.approx(h * (1.0 - math.exp(-k * dt_s / tau)), rel=1e-9)
    assert lowpass_gain(dt_s, 0.0) == 1.0  # T_f = 0: the sample itself


def test_the_threshold_trips_on_the_axis_that_passes_it_most_and_strictly() -> None:
    thresholds = np.array([20.0, 20.0, 45.0, 25.0, 25.0, 25.0])
    assert tripped(np.array([20.0, -20.0, 45.0, 25.0, -25.0, 0.0]), thresholds) is None  # equal: no trip
    trip = tripped(np.array([21.0, 0.0, -50.0, 0.0, 0.0, 0.0]), thresholds)  # 1.05x and 1.11x
    assert trip is not None and (trip.axis, trip.value, trip.threshold) == ("fz", -50.0, 45.0)
    trip = tripped(np.array([0.0, 0.0, 0.0, 0.0, 0.0, -26.0]), thresholds)
    assert trip is not None and trip.axis == AXES[5] == "mz"


def test_a_force_step_trips_when_the_filtered_value_crosses_the_threshold() -> None:
    """50 N on x against 20 N with T_f = 10 ms: 50 (1 - exp(-t/T_f)) > 20 first at t = 6 ms."""
    reflex = CollisionReflex((20.0, 20.0, 45.0), (25.0, 25.0, 25.0), 0.01, DT)
    push = np.array([50.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    crossing_s = -0.01 * math.log(1.0 - 20.0 / 50.0)  # 5.1 ms
    steps = [k for k in range(1, 30) if reflex.update(push) is not None]
    assert steps[0] == math.ceil(crossing_s / DT) == 6
    # noise as the observer passes it (0.1 N) never trips, however long
    quiet = CollisionReflex((20.0, 20.0, 45.0), (25.0, 25.0, 25.0), 0.01, DT)
    rng = np.random.default_rng(0)
    assert all(quiet.update(rng.normal(0.0, 0.1, 6)) is None for _ in range(5000))


# --- the recipe field --------------------------------------------------------------------------


def _touch_data() -> dict[str, Any]:
    return dict(yaml.safe_load((recipes_dir() / "touch.yaml").read_text(encoding="utf-8")))


def _parse(data: dict[str, Any]) -> tuple[rc.Recipe, str]:
    text = yaml.safe_dump(data, sort_keys=False)
    return parse_recipe(text, "test.yaml"), text


def test_the_reflex_is_off_by_default_and_an_empty_one_takes_the_documented_defaults() -> None:
    data = _touch_data()
    assert _parse(data)[0].simulation.reflex is None
    data["simulation"]["reflex"] = {}
    reflex = _parse(data)[0].simulation.reflex
    assert reflex is not None
    assert (reflex.force_n, reflex.torque_nm) == ((20.0, 20.0, 45.0), (25.0, 25.0, 25.0))
    assert (reflex.filter_s, reflex.hold_s) == (0.01, 0.5)


@pytest.mark.parametrize(
    ("field", "value"),
    [("force_n", [20.0, 0.0, 45.0]), ("torque_nm", [25.0, 25.0, 500.0]), ("filter_s", 1.0)],
)
def test_a_bad_reflex_is_refused_naming_the_field(field: str, value: object) -> None:
    data = _touch_data()
    data["simulation"]["reflex"] = {field: value}
    with pytest.raises(RecipeError, match=f"simulation.reflex.{field}"):
        _parse(data)


# --- the stop in the sequencer, on hand-made states ----------------------------------------------


class _EndsTheFirst:
    """A policy that ends the first BO at once with a hard switch, and never the second."""

    blends = False

    def bo_started(self, index: int, bo: rc.BO) -> None:
        pass

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        return EndCause.SETTLED if inp.bo.kind == "move_to_pose" else None


def _sequencer(recipe: rc.Recipe, recovery: bool) -> BOSequencer:
    reflex = rc.Reflex(hold_s=0.1)
    return BOSequencer(
        recipe.bos,
        recipe.blending,
        _EndsTheFirst(),
        np.array([0.4, 0.0, 0.1]),
        np.diag([1.0, -1.0, -1.0]),
        np.full(6, 500.0),
        0.05,
        DT,
        recovery=recovery,
        reflex=reflex,
    )


def _with_recover(recipe: rc.Recipe) -> rc.Recipe:
    """touch with establish contact declaring a recovery on timeout alone (the reflex needs none listed)."""
    bos = list(recipe.bos)
    recover = rc.Recovery(back_to=bos[0].label, when=("timeout",), max_tries=1)
    bos[1] = bos[1].model_copy(update={"recover": recover})
    return recipe.model_copy(update={"bos": bos})


def test_a_tripped_reflex_stops_holds_and_then_recovers(touch_recipe: rc.Recipe) -> None:
    seq = _sequencer(_with_recover(touch_recipe), recovery=True)
    quiet, pushed = make_state(), make_state(wrench_ext=np.array([60.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    for k in range(5):
        seq.step(k * DT, quiet, np.zeros(32), 1.0)
    assert seq.phase == "establish_contact"
    events: list[tuple[float, EventKind, dict[str, Any]]] = []
    cmds = []
    for k in range(5, 400):
        t = k * DT
        cmd = seq.step(t, pushed if k < 50 else quiet, np.zeros(32), 1.0)
        events += [(t, ev.kind, ev.data) for ev in cmd.events]
        cmds.append((t, cmd))
        if any(kind == EventKind.RECOVERY for _, kind, _ in events):
            break
    kinds = [kind for _, kind, _ in events]
    assert kinds[:2] == [EventKind.REFLEX, EventKind.RECOVERY]
    (t_trip, _, trip), (t_rec, _, rec) = events[0], events[1]
    assert trip["axis"] == "fx" and trip["value"] > 20.0 and trip["bo"] == "establish_contact"
    assert t_trip == pytest.approx(5 * DT + 4 * DT)  # 60 (1 - exp(-t / 10 ms)) > 20 after 4 ms
    assert t_rec - t_trip == pytest.approx(0.1)  # hold_s
    assert (rec["reason"], rec["from_bo"], rec["to_bo"], rec["try"]) == (
        "reflex",
        "establish_contact",
        "move_to_pose",
        1,
    )
    held = [cmd for t, cmd in cmds if t_trip <= t < t_rec]
    assert all(
        not cmd.weights.any() and not cmd.wrench_target.any() for cmd in held
    )  # no BO, no force target
    assert all(np.array_equal(cmd.reference.position, quiet.position) for cmd in held)  # the pose at the trip


@pytest.mark.parametrize("declared", [True, False])
def test_a_reflex_with_no_recovery_ends_the_run_as_reflex(touch_recipe: rc.Recipe, declared: bool) -> None:
    """Recovery off (with a ``recover`` declared), or on with none declared: the stop ends the run."""
    recipe = _with_recover(touch_recipe) if declared else touch_recipe
    seq = _sequencer(recipe, recovery=not declared)
    pushed = make_state(wrench_ext=np.array([0.0, 0.0, -60.0, 0.0, 0.0, 0.0]))
    with pytest.raises(RunEnded) as info:
        for k in range(300):
            seq.step(k * DT, pushed, np.zeros(32), 1.0)
    assert info.value.reason == "reflex" and not info.value.success and not info.value.completed
    assert "fz" in info.value.detail and "45 N" in info.value.detail


# --- whole runs at a training position -----------------------------------------------------------

PUSH = {
    "kind": "push",
    "during": "establish_contact",
    "direction_rad": [0.0, 0.0],
}


def _touch_with_reflex(push: dict[str, Any], **simulation: Any) -> tuple[rc.Recipe, str]:
    """touch with recovery and the default reflex on, establish contact recovering to the approach."""
    data = _touch_data()
    data["simulation"] |= {"recovery": True, "reflex": {}, "disturbances": [{**PUSH, **push}], **simulation}
    data["bos"][1]["recover"] = {"back_to": "move_to_pose", "when": ["timeout"], "max_tries": 1}
    return _parse(data)


@pytest.mark.slow
def test_a_push_trips_the_reflex_the_robot_stops_and_recovers_and_the_run_completes(tmp_path: Path) -> None:
    """50 N along x for 0.2 s, 0.3 s into establish contact (the tool in free space above the plate)."""
    recipe, text = _touch_with_reflex(
        {"after_s": [0.3, 0.3], "force_n": [50.0, 50.0], "duration_s": [0.2, 0.2]}
    )
    log = tmp_path / "reflex.mcap"
    result = run_trial(recipe, text, "T1", Method.ORACLE, 1000, log)
    run = read_run(log)
    (push,) = [e for e in run.events if e["kind"] == EventKind.DISTURBANCE]
    (trip,) = [e for e in run.events if e["kind"] == EventKind.REFLEX]
    (rec,) = [e for e in run.events if e["kind"] == EventKind.RECOVERY]
    assert trip["axis"] == "fx" and trip["threshold"] == 20.0 and trip["bo"] == "establish_contact"
    assert 0.0 < trip["t_s"] - push["t_s"] <= 0.02  # the observer's 5 ms and the filter's lag
    assert rec["reason"] == "reflex" and rec["to_bo"] == "move_to_pose"
    assert rec["t_s"] - trip["t_s"] == pytest.approx(0.5, abs=1.5e-3)  # hold_s
    # the robot stops on its brakes: no task wrench is commanded, and the tool comes to rest
    t, speed = run.t_s, np.linalg.norm(run.fields["pqm"][:, 6:9], axis=1)
    position = run.fields["pqm"][:, 0:3]
    hold = (t >= trip["t_s"]) & (t < rec["t_s"])
    assert not run.fields["weights"][hold].any() and not run.fields["wrench_cmd"][hold].any()
    held = position[np.searchsorted(t, trip["t_s"])]
    # on the brakes the 50 N push moves the tool by little (a Cartesian hold at 3000 N/m gave 15.5 mm)
    assert np.linalg.norm(position[hold] - held, axis=1).max() < 0.002
    end_of_hold = (t >= rec["t_s"] - 0.03) & (t < rec["t_s"])
    assert speed[end_of_hold].max() < 0.005 < 0.05 * speed[hold].max()  # at rest: < 5 mm/s, < 5 % of the peak
    # the stop is the robot's, not the task controller's: no tank gates it, it draws nothing
    tank = run.fields["tank"]
    assert (tank[hold, 1] == 1.0).all() and np.ptp(tank[hold, 0]) == 0.0
    assert tank[hold, 0][0] == tank[np.searchsorted(t, trip["t_s"]) - 1, 0]  # as the trip found it
    # the recovery runs the process again, and it completes; strict, the reflex is the failure
    assert result.completed and result.recoveries == 1
    assert not result.success and result.reason == "reflex"
    assert [e["kind"] for e in run.events].count(EventKind.PROCESS_END) == 1
    # inspect names it, plot marks it
    (row,) = [r for r in event_rows(run) if r["kind"] == EventKind.REFLEX]
    assert (row["bo"], row["cause"]) == ("establish_contact", "fx")
    fig, ax = plt.subplots()
    labels = [h.get_label() for h in _mark_events([ax], run, bo_timeline(run))]
    plt.close(fig)
    assert "reflex (the robot stops and holds)" in labels


@pytest.mark.slow
def test_a_push_during_the_insert_is_recovered_by_the_recipes_own_recover(tmp_path: Path) -> None:
    """peg-lt at T1: 50 N along x 0.3 s into the insert. The hole's walls take much of the push, so
    the sensed f_ext trips later than in free space; the insert's shipped ``recover`` (back to the
    approach, two tries, declared for timeout and no_progress) is the error recovery."""
    data = dict(yaml.safe_load((recipes_dir() / "peg-lt.yaml").read_text(encoding="utf-8")))
    push = {
        **PUSH,
        "during": "insert",
        "after_s": [0.3, 0.3],
        "force_n": [50.0, 50.0],
        "duration_s": [0.2, 0.2],
    }
    data["simulation"] |= {"recovery": True, "reflex": {}, "disturbances": [push]}
    recipe, text = _parse(data)
    log = tmp_path / "peg.mcap"
    result = run_trial(recipe, text, "T1", Method.ORACLE, 1000, log)
    run = read_run(log)
    (trip,) = [e for e in run.events if e["kind"] == EventKind.REFLEX]
    (rec,) = [e for e in run.events if e["kind"] == EventKind.RECOVERY]
    assert (trip["axis"], trip["bo"]) == ("fx", "insert")
    assert (rec["reason"], rec["from_bo"], rec["to_bo"], rec["try"], rec["max_tries"]) == (
        "reflex", "insert", "move_to_pose", 1, 2
    )  # fmt: skip
    t, speed = run.t_s, np.linalg.norm(run.fields["pqm"][:, 6:9], axis=1)
    end_of_hold = (t >= rec["t_s"] - 0.03) & (t < rec["t_s"])
    assert speed[end_of_hold].max() < 0.005  # at rest when the recovery starts
    assert result.completed and result.recoveries == 1 and result.reason == "reflex"


@pytest.mark.slow
def test_a_damaged_part_stays_a_strict_failure_with_the_reflex_and_recovery_on(tmp_path: Path) -> None:
    """60 N straight down 1.2 s into establish contact, on a part rated 30 N, with the reflex's z
    threshold at 100 N (a cell that lets the arm press hard): the reflex does not trip, the push
    drives the tool onto the plate, and the damage ends the run. (With the default 45 N it trips
    and the brakes hold the tool off the plate: no damage.)"""
    recipe, text = _touch_with_reflex(
        {
            "after_s": [1.2, 1.2],
            "force_n": [60.0, 60.0],
            "duration_s": [0.3, 0.3],
            "elevation_rad": [-math.pi / 2, -math.pi / 2],
        },
        max_contact_force_n=30.0,
        reflex={"force_n": [20.0, 20.0, 100.0]},
    )
    log = tmp_path / "damage.mcap"
    result = run_trial(recipe, text, "T1", Method.ORACLE, 1000, log)
    events = read_run(log).events
    assert not [e for e in events if e["kind"] in (EventKind.REFLEX, EventKind.RECOVERY)]  # none undoes it
    assert result.reason == "damage" and not result.success and not result.completed
    assert "30 N limit" in result.detail


@pytest.mark.slow
def test_a_reflex_that_never_trips_changes_nothing(tmp_path: Path) -> None:
    """On, it only watches: a touch run at T1 that never reaches a threshold is bit-identical to
    the same run with the reflex off (the golden runs pin the off case itself)."""
    runs = {}
    for reflex in (None, {}):
        data = _touch_data()
        data["simulation"]["reflex"] = reflex
        recipe, text = _parse(data)
        log = tmp_path / f"{reflex is not None}.mcap"
        run_trial(recipe, text, "T1", Method.ORACLE, 1000, log)
        runs[reflex is not None] = read_run(log)
    off, on = runs[False], runs[True]
    assert not [e for e in on.events if e["kind"] == EventKind.REFLEX]
    assert on.n_steps == off.n_steps
    for name, values in off.fields.items():
        assert np.array_equal(values, on.fields[name], equal_nan=True), name  # no detector: NaN
    strip = ("loop_wall_s",)
    assert [{k: v for k, v in e.items() if k not in strip} for e in on.events] == [
        {k: v for k, v in e.items() if k not in strip} for e in off.events
    ]
