"""The BO sequencer alone, on hand-made states: blend, hard switch, hold, post-roll, last BO, timeout.

No simulator: a scripted policy says when each BO is done, and the robot snapshot is made by
hand (:mod:`states`), so every event and weight can be checked against (14)-(20) directly.
"""

from __future__ import annotations

import numpy as np
import pytest
from states import DOWN, make_state

from blendctl.control.blend import blend_alpha, blend_weights
from blendctl.recipe import BO, Recipe
from blendctl.referee import RunEnded
from blendctl.sequencer import BOSequencer, Command
from blendctl.state import F64
from blendctl.switching.base import SwitchInput
from blendctl.vocabulary import EndCause, EventKind

DT = 1e-3  # the tests' own control period [s]
POST_ROLL_S = 0.05


class ScriptedPolicy:
    """Ends BO i at the first step at or after ``ends_s[i]`` seconds into it."""

    def __init__(self, ends_s: list[float], blends: bool) -> None:
        self.ends_s = ends_s
        self.blends = blends
        self.started: list[tuple[int, str]] = []
        self.asked: list[tuple[str, float]] = []

    def bo_started(self, index: int, bo: BO) -> None:
        self.started.append((index, bo.label))

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        self.asked.append((inp.bo.label, inp.t_in_bo_s))
        index = [label for _, label in self.started].index(inp.bo.label)
        return EndCause.SETTLED if inp.t_in_bo_s >= self.ends_s[index] - 1e-12 else None


def make_sequencer(recipe: Recipe, policy: ScriptedPolicy) -> BOSequencer:
    return BOSequencer(
        recipe.bos,
        recipe.blending,
        policy,
        np.array([0.4, 0.0, 0.1]),
        DOWN.copy(),
        np.full(6, 500.0),
        POST_ROLL_S,
        DT,
    )


Steps = list[tuple[float, Command]]
Events = list[tuple[float, EventKind, dict[str, object]]]


def run(seq: BOSequencer, n_steps: int) -> tuple[Steps, Events]:
    """Step the sequencer on a still robot as the executor does: (t, command) per step, all events."""
    steps: Steps = []
    events: Events = []
    state, pqm = make_state(), np.zeros(32)
    for k in range(n_steps):
        t = k * DT
        if seq.post_roll_over(t):
            break
        cmd = seq.step(t, state, pqm, tank_j=1.0 - k * 1e-4)
        steps.append((t, cmd))
        ended = seq.end_step(t, tank_j=1.0 - (k + 1) * 1e-4)  # the tank after this step's update
        events += [(round(t, 6), ev.kind, ev.data) for ev in (*cmd.events, *ended)]
    return steps, events


@pytest.fixture(scope="module")
def two_bos(touch_recipe: Recipe) -> Recipe:
    """The touch recipe cut to its first two BOs, with a 0.1 s blend."""
    assert len(touch_recipe.bos) >= 2
    return touch_recipe.model_copy(
        update={
            "bos": list(touch_recipe.bos[:2]),
            "blending": touch_recipe.blending.model_copy(update={"duration_s": 0.1}),
        }
    )


def test_first_bo_starts_at_the_first_step(two_bos: Recipe) -> None:
    policy = ScriptedPolicy([10.0, 10.0], blends=True)
    seq = make_sequencer(two_bos, policy)
    cmd = seq.step(0.0, make_state(), np.zeros(32), tank_j=1.0)
    assert [e.kind for e in cmd.events] == [EventKind.BO_START]
    assert cmd.events[0].data == {"index": 0, "bo": two_bos.bos[0].label, "tank_j": 1.0}
    assert policy.started == [(0, two_bos.bos[0].label)]
    assert cmd.active_bo == 0 and seq.active == (0,)
    np.testing.assert_array_equal(cmd.weights, [1.0, 0.0])


def test_blend_follows_the_sigmoid_and_ends_with_the_next_bo_current(two_bos: Recipe) -> None:
    policy = ScriptedPolicy([0.02, 10.0], blends=True)
    seq = make_sequencer(two_bos, policy)
    steps, ev = run(seq, 200)
    first, second = two_bos.bos[0].label, two_bos.bos[1].label
    # the blend ends at the first step whose t_norm of (14) reaches 1 (in floating point)
    k_end = next(k for k in range(20, 200) if (k * DT - 0.02) / 0.1 >= 1.0)
    assert [(t, k) for t, k, _ in ev] == [
        (0.0, EventKind.BO_START),
        (0.02, EventKind.BO_END),
        (0.02, EventKind.BLEND_START),
        (round(k_end * DT, 6), EventKind.BLEND_END),
    ]
    assert ev[2][2] == {"src": 0, "dst": 1} and ev[3][2] == {"bo": second}
    assert ev[1][2]["cause"] == EndCause.SETTLED  # the bo_end says what the policy saw
    assert policy.started == [(0, first), (1, second)]
    # during the blend: w = (1 - alpha, alpha) of (15)-(17), the policy is not asked
    blend = [(t, c) for t, c in steps if c.active_bo == 0 and round(t, 6) >= 0.02]
    assert len(blend) == k_end - 20 + 1
    for t, c in blend:
        alpha = blend_alpha((t - 0.02) / 0.1, two_bos.blending.sharpness)
        np.testing.assert_allclose(c.weights, blend_weights(2, 0, alpha))
        assert c.alpha == pytest.approx(alpha)
    assert max(t for label, t in policy.asked if label == first) == pytest.approx(0.02)
    # the second BO started with the blend, so its time counts from 0.02; it is asked once current
    assert min(t for label, t in policy.asked if label == second) == pytest.approx((k_end + 1) * DT - 0.02)
    # after it: the second BO alone, and the policy asked about it
    after = [c for t, c in steps if t > k_end * DT + DT / 2]
    assert after and all(c.active_bo == 1 for c in after)
    np.testing.assert_array_equal(after[0].weights, [0.0, 1.0])
    assert policy.asked[-1][0] == second
    # tank marks: at the start, and when the second BO became current (after that step's update)
    assert seq.tank_marks_j == pytest.approx([1.0, 1.0 - (k_end + 1) * 1e-4])
    assert seq.bo_end_times_s == pytest.approx([0.02])


def test_hard_switch_hands_over_at_the_same_step(two_bos: Recipe) -> None:
    policy = ScriptedPolicy([0.02, 10.0], blends=False)
    seq = make_sequencer(two_bos, policy)
    steps, ev = run(seq, 50)
    assert [(t, k) for t, k, _ in ev] == [
        (0.0, EventKind.BO_START),
        (0.02, EventKind.BO_END),
        (0.02, EventKind.BO_START),
    ]
    assert ev[2][2]["index"] == 1
    at_switch = next(c for t, c in steps if round(t, 6) == 0.02)
    assert at_switch.active_bo == 1 and at_switch.alpha == 0.0
    np.testing.assert_array_equal(at_switch.weights, [0.0, 1.0])
    assert policy.started == [(0, two_bos.bos[0].label), (1, two_bos.bos[1].label)]
    assert seq.tank_marks_j == pytest.approx([1.0, 1.0 - 20 * 1e-4])  # before the switch step's update


def test_last_bo_ends_into_the_hold_and_the_post_roll(two_bos: Recipe) -> None:
    policy = ScriptedPolicy([0.01, 0.03], blends=False)
    seq = make_sequencer(two_bos, policy)
    steps, ev = run(seq, 500)
    assert [k for _, k, _ in ev] == [
        EventKind.BO_START,
        EventKind.BO_END,
        EventKind.BO_START,
        EventKind.BO_END,
        EventKind.PROCESS_END,
    ]
    assert ev[-1][2] == {"post_roll_s": POST_ROLL_S}
    end_s = ev[-1][0]
    assert seq.finished_at_s == pytest.approx(end_s) and seq.phase == "hold"
    hold = [c for t, c in steps if t >= end_s - 1e-9]
    assert all(c.active_bo == 2 for c in hold)  # n_bos: no BO acts in the hold
    assert all(not c.weights.any() and not c.wrench_target.any() for c in hold)
    # the hold keeps the pose the tool had when the last BO ended
    np.testing.assert_array_equal(hold[0].reference.position, make_state().position)
    # the post-roll ends after post_roll_s, and no BO is asked again
    finished = seq.finished_at_s
    assert finished is not None
    k_over = next(k for k in range(500) if k * DT - finished >= POST_ROLL_S)
    assert steps[-1][0] == pytest.approx((k_over - 1) * DT)
    assert not seq.post_roll_over(finished + POST_ROLL_S / 2) and seq.post_roll_over(
        finished + POST_ROLL_S + DT
    )
    # the second BO is first asked at the step after the hard switch (0.011 s) and last at its end
    asked_second = [t for label, t in policy.asked if label == two_bos.bos[1].label]
    assert len(asked_second) == 30 and asked_second[-1] == pytest.approx(0.03)
    assert seq.bo_end_times_s == pytest.approx([0.01, 0.04])


def test_a_bo_past_its_timeout_ends_the_run(two_bos: Recipe) -> None:
    policy = ScriptedPolicy([1e9, 1e9], blends=True)
    seq = make_sequencer(two_bos, policy)
    timeout = two_bos.bos[0].timeout_s
    state = make_state()
    seq.step(0.0, state, np.zeros(32), 1.0)
    seq.step(timeout, state, np.zeros(32), 1.0)  # exactly at the timeout: still running
    with pytest.raises(RunEnded) as info:
        seq.step(timeout + DT, state, np.zeros(32), 1.0)
    assert info.value.reason == "bo_timeout" and two_bos.bos[0].label in info.value.detail


def test_commanded_wrench_is_the_blend_of_both_bos(two_bos: Recipe) -> None:
    """f'_ctrl of (20) during a blend lies between the two BOs' own wrenches, weighted by alpha."""
    policy = ScriptedPolicy([0.0, 10.0], blends=True)
    alone = make_sequencer(two_bos, ScriptedPolicy([0.0, 10.0], blends=False))
    seq = make_sequencer(two_bos, policy)
    state = make_state(position=np.array([0.41, 0.01, 0.2]))
    c0 = seq.step(0.0, state, np.zeros(32), 1.0)  # BO 0 ends at once: blend starts, alpha = 0
    assert c0.alpha == 0.0 and [e.kind for e in c0.events][-1] is EventKind.BLEND_START
    mid = seq.step(0.05, state, np.zeros(32), 1.0)
    assert mid.alpha == pytest.approx(0.5)
    hard = alone.step(0.0, state, np.zeros(32), 1.0)  # the second BO alone, started at the same time
    second_alone = alone.step(0.05, state, np.zeros(32), 1.0).wrench
    assert hard.active_bo == 1
    first_only = make_sequencer(two_bos, ScriptedPolicy([10.0, 10.0], blends=True))
    first_only.step(0.0, state, np.zeros(32), 1.0)
    first_alone = first_only.step(0.05, state, np.zeros(32), 1.0).wrench
    np.testing.assert_allclose(mid.wrench, 0.5 * first_alone + 0.5 * second_alone, rtol=1e-9, atol=1e-9)
