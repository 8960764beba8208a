"""Learned switching (paper Sec. II.C, Table II): a BiLSTM per BO decides when it is done.

The policy keeps the last 500 PQM vectors s_t of (7) (0.5 s at 1 kHz) in a ring buffer fed
every control step. While a BO with a Table II model is current (after its blend in is over),
its detector runs every ``detector_every_n_steps`` steps on that window; the outputs y_hat of
(10)-(12) pass Table II's moving average of size k, and the BO is done at the first output at
which the mean exceeds delta (13): the executor then starts the sigmoid blend into the next BO.
BOs without a model end on their recipe condition. The policy sees only what a real robot has:
the PQMs of the proprioceptive state, never the ground truth.

A detector ends its BO only while the tip is within the process's reach of the believed goal,
from its spiral search on (:func:`~blendctl.memory.label.process_reach_m`: the spiral's radius
plus the fixture's offset tolerance, the recipe's own geometry): the mouth, and so the socket or
the hole's floor, cannot lie farther out. A plug pushed 16-27 mm off the USB socket drops 4-9 mm
down the housing's flank, as deep as a find; a peg pushed off the block during its insertion
lands on the table 22 mm below the surface and 26 mm aside, pressed as at the hole's floor. The
labeller applies the same rule to the training runs.
"""

from __future__ import annotations

import math
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from blendctl import recipe as rc
from blendctl.errors import ModelError
from blendctl.memory.detector import Detector, MovingAverageTrigger
from blendctl.memory.label import process_reach_m
from blendctl.memory.model import model_paths
from blendctl.state import F64
from blendctl.switching.base import (
    SwitchingPolicy,
    SwitchInput,
    condition_cause,
    missing_models,
)
from blendctl.vocabulary import INPUT_SIZE, WINDOW, EndCause, Method

SWITCH_INTERVAL_S = 5e-4
"""Python's thread switch interval while a pipelined detector runs [s] (see ``__init__``)."""


class LearnedPolicy(SwitchingPolicy):
    """Switch when the current BO's detector, smoothed by Table II's moving average, exceeds delta.

    Args:
        detectors: Per BO index with a Table II model, its loaded detector.
        every_n_steps: Detector rate: one call every this many control steps.
        pipelined: Run each call on a worker thread while the loop goes on, and use its answer
            at the next detector tick (one detector period, 20 ms at 50 Hz, of latency, as a
            real cell's asynchronous detector has). One call (~3.5 ms) is longer than the loop's
            20 steps take on one core (~3 ms), so on a second core it is nearly free; the
            answers, and so the runs, stay deterministic (the loop waits for each at a fixed
            step). False: call it in the loop, no latency.
        reach_m: Per BO index, the process's reach of the believed goal in xy [m]: its detector
            ends it only within (the module docstring); BOs not named are not gated.
    """

    name = Method.LEARNED

    def __init__(
        self,
        detectors: dict[int, Detector],
        every_n_steps: int,
        pipelined: bool = True,
        reach_m: dict[int, float] | None = None,
    ) -> None:
        self._detectors = detectors
        self._reach_m = reach_m or {}
        self._every = every_n_steps
        self._pipelined = pipelined
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="detector")
        # The detector thread takes Python's GIL back after each tensor operation; with the
        # default 5 ms switch interval it waits up to 5 ms each time on the loop (pure Python
        # between MuJoCo calls), so the call finished only when the loop blocked on it.
        # Measured, usb at 50 Hz: 3.8x real time at 5 ms, 4.8x at 0.5 ms, 4.7x at 0.1 ms.
        self._switch_interval_before = sys.getswitchinterval()
        if pipelined:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._pending: Future[float] | None = None
        self._ring = np.zeros((WINDOW, INPUT_SIZE), dtype=np.float32)
        self._pos = 0  # next row to write
        self._filled = 0
        self._index = -1
        self._trigger: MovingAverageTrigger | None = None
        self._calls = 0
        self._raw = math.nan
        self._smoothed = math.nan

    @classmethod
    def for_recipe(cls, recipe: rc.Recipe, models_dir: Path) -> LearnedPolicy:
        """Load the recipe's Table II models from ``models_dir``.

        Raises:
            ModelError: A model is missing, unreadable, or does not fit its BO.
        """
        missing = missing_models(recipe, models_dir)
        if missing:
            raise ModelError(
                f"{recipe.name}: no trained model {', '.join(missing)} in {models_dir}; "
                "record, label and train them (docs/tactile-memory.md), or choose --switch oracle/baseline"
            )
        cache: dict[str, Detector] = {}
        detectors: dict[int, Detector] = {}
        for index, bo in enumerate(recipe.bos):
            learned = bo.termination.learned
            if learned is None:
                continue
            if learned.model not in cache:
                cache[learned.model] = Detector(models_dir / learned.model, kind=bo.kind)
            elif bo.kind not in cache[learned.model].sidecar["kinds"]:
                raise ModelError(f"{models_dir / learned.model}: does not serve BO kind {bo.kind!r}")
            detectors[index] = cache[learned.model]
        reach = {i: r for i in detectors if (r := process_reach_m(recipe, i)) is not None}
        return cls(detectors, recipe.simulation.detector_every_n_steps, reach_m=reach)

    def observe(self, pqm: F64) -> None:
        """Append this step's s_t to the window (every step, blends included)."""
        self._ring[self._pos] = pqm
        self._pos = (self._pos + 1) % WINDOW
        self._filled = min(self._filled + 1, WINDOW)

    def bo_started(self, index: int, bo: rc.BO) -> None:
        """A new BO became current: a fresh moving average of its own outputs."""
        self._index = index
        if self._pending is not None:  # a window of the previous BO: its answer no longer matters
            self._pending.result()
            self._pending = None
        learned = bo.termination.learned
        self._trigger = (
            None if learned is None else MovingAverageTrigger(learned.threshold, learned.moving_average)
        )
        self._calls = 0
        self._raw = self._smoothed = math.nan

    def done(self, inp: SwitchInput, start_position: F64) -> EndCause | None:
        """Detector every N steps with the moving average and threshold, else the recipe condition."""
        if self._trigger is None:
            return condition_cause(inp, start_position)
        fired = self._fired()
        reach = self._reach_m.get(self._index)
        if fired and reach is not None:  # a BO ends only where the process's goal can be
            off = inp.state.position[:2] - inp.goal_position[:2]
            fired = math.hypot(float(off[0]), float(off[1])) <= reach
        return EndCause.DETECTOR if fired else None

    def _fired(self) -> bool:
        """Whether the detector's moving average exceeds delta at this step (13)."""
        self._calls += 1
        if self._calls % self._every or self._filled < WINDOW:
            return False
        window = np.concatenate((self._ring[self._pos :], self._ring[: self._pos]))  # oldest first
        if not self._pipelined:
            return self._update(self._detectors[self._index].predict(window))
        fired = False
        if self._pending is not None:  # the previous tick's window, computed meanwhile
            fired = self._update(self._pending.result())
        # the whole model on the thread, one frozen TorchScript call (Detector: the GIL)
        self._pending = self._pool.submit(self._detectors[self._index].predict, window)
        return fired

    def _update(self, y_hat: float) -> bool:
        """Moving average (13) of this BO's outputs; whether it exceeds delta."""
        assert self._trigger is not None  # invariant: only BOs with a model call the detector
        self._raw = y_hat
        fired = self._trigger.update(y_hat)
        self._smoothed = self._trigger.mean
        return fired

    def close(self) -> None:
        """Stop the detector thread (the executor calls it when the run ends)."""
        self._pending = None
        self._pool.shutdown(wait=True, cancel_futures=True)
        sys.setswitchinterval(self._switch_interval_before)

    def detector_output(self) -> tuple[float, float]:
        """(raw y_hat, its moving average) of the latest call; NaN when none ran in this BO."""
        return self._raw, self._smoothed

    def model_files(self) -> tuple[Path, ...]:
        """Each loaded detector's ``NAME.safetensors`` and ``NAME.json``, in BO order, once each."""
        loaded = dict.fromkeys(p for d in self._detectors.values() for p in model_paths(d.path))
        return tuple(loaded)
