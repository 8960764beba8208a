"""Training the Table II detectors (Sec. III.A) from labelled logs, and measuring them where
they will be used: at positions they were not trained at.

Leave one position out. A model's runs (at most ``max_runs``, spread over processes and
training positions) stand at P training positions. For each position p a *fold* trains on the
runs at the other P - 1 positions and replays the detector online on the runs at p, as the
loop runs it (:func:`detector_metrics`: the recipe's detector rate, Table II's k and delta,
from the moment the BO is current, so no blend-in window): early fires (before the true end),
misses (no fire within the segment) and fire minus true end. Beside the folds, the *final*
model trains on all runs with the same sampling and seed. Every job runs the same number of
epochs, and the epoch is then chosen by the folds' online result -- fewest early fires, then
fewest misses, then the smallest median delay, at least :data:`MIN_EPOCHS` -- never by the
windows' loss; the final model is its checkpoint at that epoch. The sidecar carries the
per-fold table at the chosen epoch (``lopo``), every job's curves, and the folds' window loss
(a loss near ln 2 = 0.693 is chance, not a model: flagged ``near_chance``).

Each epoch draws fresh windows from the training runs (:mod:`blendctl.memory.dataset`: only
windows the online detector sees, hard negatives oversampled); binary cross-entropy, Adam with
learning rate 1e-3, at most 100 epochs. The input transform (:mod:`blendctl.memory.features`)
is part of the model; its input statistics are those of the transformed features over the
job's training windows.

Time budget. Each model gets ``budget_s`` of wall time on ``workers`` processes (one torch
thread each; the jobs of all models share one pool, the largest first). The budget is converted
to *window passes* with the measured cost of one (:data:`SECONDS_PER_WINDOW_PASS`, forward and
backward, batch 16, one thread; a forward-only pass for validation and replay costs
:data:`FORWARD_FRACTION` of it): the replays (every :data:`EVAL_EVERY` epochs) and validation
are reserved first, and the rest sizes the windows per segment for :data:`TARGET_EPOCHS` epochs
(never fewer than :data:`MIN_WINDOWS_PER_SEGMENT`: with the disturbed runs beside the
undisturbed ones the floor holds, and training takes longer than the budget). Counting passes
rather than seconds keeps training deterministic for a seed: on a loaded machine it takes
longer, it does not change. A model with stride N (:mod:`blendctl.memory.model`) runs its LSTM
over 500 / N steps, and a pass costs that fraction of a full one (:func:`pass_cost_s`), so the
same budget buys it about N times the windows.

Measured on this 2-core machine (torch 2.13 CPU; forward + backward + Adam step of 500 x 32
windows, per window, median of 6 interleaved repeats):

    threads  batch 16   batch 64   forward only (batch 128)
    1        36 ms      36 ms      2.4 ms      denormal floats in the LSTM's backward
    1        11.4 ms    12.1 ms    2.4 ms      torch.set_flush_denormal(True)

The backward pass through 500 steps makes gradients so small that they are denormal floats,
which the CPU handles about 3x slower; flushing them to zero changes nothing a float32 model
can represent. Two processes of one thread each run side by side without slowing each other
(36 / 33 ms with denormals, measured), while two threads in one process are many times
slower whenever anything else runs, so each job uses one thread and two jobs run at once.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import queue
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from blendctl.errors import BlendctlError
from blendctl.memory import features
from blendctl.memory.dataset import (
    MAX_RUNS_PER_MODEL,
    WINDOW_KINDS,
    LabelledRun,
    Sampling,
    TrainingDataError,
    data_summary,
    draw_windows,
    load_runs,
    replay_ends,
    select_runs,
)
from blendctl.memory.detector import first_fire
from blendctl.memory.label import NO_EVENT
from blendctl.memory.model import (
    DEFAULT_STRIDE,
    MODEL_NAMES,
    BiLSTMDetector,
    check_stride,
    code_version,
    n_parameters,
    save_model,
)
from blendctl.referee import PREMATURE_GRACE_S
from blendctl.vocabulary import EventKind

LEARNING_RATE = 1e-3
"""Adam learning rate (Sec. III.A)."""

MAX_EPOCHS = 100
"""Epochs at most (Sec. III.A)."""

MIN_EPOCHS = 2
"""The chosen epoch is at least this: no shipped model comes from its first epoch."""

BATCH_SIZE = 16
"""Windows per optimiser step."""

TRAIN_THREADS = 1
"""torch threads per training process (the module docstring gives the measurements)."""

WORKERS = 2
"""Training processes at once (this machine's cores)."""

SECONDS_PER_WINDOW_PASS = 0.0105
"""Budgeted cost of one training window pass [s]: forward + backward + Adam, batch 16, one
thread, denormals flushed (11.4 ms measured alone; 9 ms per pass over a whole training of
the six models, two processes, window drawing and replays included)."""


def pass_cost_s(stride: int = 1) -> float:
    """Budgeted cost of one training window pass of a stride-``stride`` model [s]:
    :data:`SECONDS_PER_WINDOW_PASS` times the LSTM's share of the window's steps, 1 / stride.

    The LSTM's recurrence is the cost and it is linear in the steps; measured per window
    (batch 16, one thread, denormals flushed, interleaved, median of 6; forward only at batch
    128 in brackets): stride 1 15.9 ms (5.5), stride 2 8.8 ms (2.4), stride 5 2.9 ms (0.77),
    i.e. 0.55 and 0.18 of stride 1 against the 0.5 and 0.2 used here.
    """
    return SECONDS_PER_WINDOW_PASS / stride


FORWARD_FRACTION = 0.27
"""Cost of a forward-only window pass (validation, replay; batch 128: 2.8 ms) relative to
:data:`SECONDS_PER_WINDOW_PASS`."""

DEFAULT_BUDGET_S = 140.0
"""Per-model wall time on :data:`WORKERS` processes [s]: six models plus loading in 15 minutes."""

TARGET_EPOCHS = 8
"""Epochs the per-epoch window count is sized for, within the budget."""

EVAL_EVERY = 2
"""The folds replay the detector online after every this many epochs (and after the last);
the epoch is chosen among those."""

VAL_WINDOWS_PER_SEGMENT = 16
"""Held-out windows per segment for the folds' window loss (reported, not used to choose)."""

MIN_WINDOWS_PER_SEGMENT = 8
MAX_WINDOWS_PER_SEGMENT = 96
"""Bounds of the per-epoch windows per training segment the budget sizes."""

NEAR_CHANCE_LOSS = 0.6
"""A folds' mean window loss above this is flagged ``near_chance`` (ln 2 = 0.693 is chance)."""

FINAL = "all"
"""Name of the job that trains on every position (the shipped model)."""

Progress = Callable[["EpochStats"], None]
"""Called after every epoch of every job."""


@dataclass(frozen=True)
class EpochStats:
    """One epoch of one job of one model."""

    model: str
    job: str
    """Held-out position of a fold, or :data:`FINAL`."""
    epoch: int
    max_epochs: int
    train_loss: float
    val_loss: float | None
    early: int | None
    misses: int | None
    elapsed_s: float


@dataclass(frozen=True)
class TrainConfig:
    """Knobs of one training run; the defaults are the paper's and this machine's."""

    seed: int = 0
    """Seed of the window draws and the initial weights."""
    budget_s: float = DEFAULT_BUDGET_S
    """Wall time of one model on ``workers`` processes, folds and replays included [s]."""
    max_epochs: int = MAX_EPOCHS
    """Epochs at most."""
    min_epochs: int = MIN_EPOCHS
    """The chosen epoch is at least this."""
    learning_rate: float = LEARNING_RATE
    """Adam learning rate."""
    batch_size: int = BATCH_SIZE
    """Windows per optimiser step."""
    threads: int = TRAIN_THREADS
    """torch threads per training process."""
    workers: int = WORKERS
    """Training processes at once (1: everything in this process)."""
    max_runs: int = MAX_RUNS_PER_MODEL
    """Runs per model at most (the learning curve varies it)."""
    transform: str = features.DEFAULT_TRANSFORM
    """Input transform of the model (:data:`blendctl.memory.features.TRANSFORMS`)."""
    stride: int = DEFAULT_STRIDE
    """The model's LSTM sees every this-many-th sample of the window (1: the paper's 1 kHz;
    :data:`blendctl.memory.model.STRIDES`); a pass then costs 1 / stride (:func:`pass_cost_s`)."""
    sampling: Sampling | None = None
    """Windows per segment per epoch (None: sized from the budget, see :func:`plan_sampling`)."""
    val_windows_per_segment: int = VAL_WINDOWS_PER_SEGMENT
    """Held-out windows per segment for the window loss."""
    eval_every: int = EVAL_EVERY
    """Online replay of the folds after every this many epochs (and after the last)."""

    def __post_init__(self) -> None:
        try:
            check_stride(self.stride)
        except ValueError as exc:
            raise BlendctlError(f"training config: {exc}") from None


@dataclass(frozen=True)
class Job:
    """One training job of a model: a fold (``held_out`` a position) or the final model."""

    model: str
    name: str
    train: tuple[int, ...]
    """Indices into the model's chosen runs."""
    val: tuple[int, ...]
    seed: int
    epochs: int
    sampling: Sampling
    config: TrainConfig
    cost: float
    """Planned window passes (for scheduling the largest first)."""


@dataclass
class JobResult:
    """What a job hands back: its curve and per-epoch checkpoints."""

    name: str
    history: list[dict[str, Any]]
    checkpoints: list[dict[str, np.ndarray]]
    """Per epoch, the weights (the final job only)."""
    window_counts: dict[str, int]
    val_window_counts: dict[str, int]
    online: list[dict[str, Any] | None]
    """Per epoch, the replay's metrics on the held-out runs (folds only)."""


# --- the training summary (the sidecar's own part) ------------------------------------------


@dataclass(frozen=True)
class ReplayTotals:
    """A detector replayed online on segments, pooled (:func:`summarise_rows`)."""

    n_segments: int
    on_arrival: int
    """Segments done on arrival (the BO's end holds when it becomes current)."""
    fired: int
    early: int
    """Fires the referee would judge premature: the true end more than 0.25 s later, or none
    (a fire in the segment of the BO a failed run failed in)."""
    before_true_end: int
    """Fires before the true end, early ones included."""
    earliest_s: float | None
    """The earliest fire minus its reference end [s] (``None``: no fire)."""
    misses: int
    """Segments without a fire."""
    delay_median_s: float | None
    """Median of fire time minus reference end over the fires [s]."""
    delay_p95_s: float | None
    """Its 95th percentile [s]."""
    reference_true_end: int
    """Segments whose reference end is the logged true end."""
    reference_label: int
    """Segments whose reference end is the label (no true end logged)."""
    no_event: int = 0
    """Segments without an event (the BO a failed run failed in): any fire is early, none is no miss."""
    segments: tuple[dict[str, Any], ...] = ()
    """One row per segment (see :func:`detector_metrics`)."""

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ReplayTotals:
        """From the plain form :func:`summarise_rows` returns."""
        return cls(
            n_segments=data["n_segments"],
            on_arrival=data["on_arrival"],
            fired=data["fired"],
            early=data["early"],
            before_true_end=data["before_true_end"],
            earliest_s=data["earliest_s"],
            misses=data["misses"],
            delay_median_s=data["delay_median_s"],
            delay_p95_s=data["delay_p95_s"],
            reference_true_end=data["reference"][EventKind.TRUE_END],
            reference_label=data["reference"]["label"],
            no_event=data.get("no_event", 0),
            segments=tuple(data["segments"]),
        )

    def part(self, disturbed: bool) -> ReplayTotals:
        """The totals of the undisturbed (``False``) or the disturbed (``True``) runs' segments only."""
        rows = [row for row in self.segments if bool(row.get("disturbed")) == disturbed]
        return ReplayTotals.from_json(summarise_rows(rows))

    def brief(self) -> dict[str, Any]:
        """Segments, early fires, misses and the median delay: a table cell's worth."""
        return {
            k: self.to_json(segments=False)[k] for k in ("n_segments", "early", "misses", "delay_median_s")
        }

    def to_json(self, segments: bool = True) -> dict[str, Any]:
        """The plain form, as :func:`summarise_rows` returns it (``segments=False``: without the rows)."""
        out: dict[str, Any] = {
            "n_segments": self.n_segments,
            "on_arrival": self.on_arrival,
            "fired": self.fired,
            "early": self.early,
            "before_true_end": self.before_true_end,
            "earliest_s": self.earliest_s,
            "misses": self.misses,
            "delay_median_s": self.delay_median_s,
            "delay_p95_s": self.delay_p95_s,
            "reference": {EventKind.TRUE_END: self.reference_true_end, "label": self.reference_label},
            "no_event": self.no_event,
        }
        if segments:
            out["segments"] = list(self.segments)
        return out


@dataclass(frozen=True)
class FoldReplay:
    """One leave-one-position-out fold at the chosen epoch: its replay on the position it left out."""

    held_out: str
    """The training position the fold did not train at."""
    runs_train: int
    runs_held_out: int
    replay: ReplayTotals
    """The fold's detector replayed on the held-out runs."""
    window_val_loss: float | None
    """Binary cross-entropy on the held-out windows (``None``: not evaluated)."""

    def to_json(self) -> dict[str, Any]:
        """One row of the sidecar's ``lopo.folds``."""
        r = self.replay
        return {
            "held_out": self.held_out,
            "runs_train": self.runs_train,
            "runs_held_out": self.runs_held_out,
            "n_segments": r.n_segments,
            "on_arrival": r.on_arrival,
            "fired": r.fired,
            "early": r.early,
            "before_true_end": r.before_true_end,
            "earliest_s": r.earliest_s,
            "misses": r.misses,
            "delay_median_s": r.delay_median_s,
            "delay_p95_s": r.delay_p95_s,
            "window_val_loss": self.window_val_loss,
            "undisturbed": r.part(False).brief(),
            "disturbed": r.part(True).brief(),
        }


@dataclass(frozen=True)
class TrainingData:
    """What a model was trained on."""

    SPLIT: ClassVar[str] = "leave one training position out"

    runs: dict[str, Any]
    """Names, processes, positions, seeds, methods and label sources of the chosen runs
    (:func:`~blendctl.memory.dataset.data_summary`)."""
    positions: tuple[str, ...]
    """Training positions of the chosen runs, sorted."""
    selected_of: int
    """Runs chosen."""
    max_runs: int
    """Runs per model at most."""
    label_source: tuple[str, ...]
    """How the runs were labelled, sorted."""
    windows_per_epoch: dict[str, int]
    """The final job's first-epoch windows by kind."""
    held_out_windows: dict[str, int]
    """The folds' held-out windows by kind, summed."""

    def to_json(self) -> dict[str, Any]:
        """The sidecar's ``training_data``."""
        return {
            "all": self.runs,
            "positions": list(self.positions),
            "selected_of": self.selected_of,
            "max_runs": self.max_runs,
            "split": self.SPLIT,
            "label_source": list(self.label_source),
            "windows_per_epoch": self.windows_per_epoch,
            "held_out_windows": self.held_out_windows,
        }


@dataclass(frozen=True)
class TrainingRun:
    """How a model was trained, and how its epoch was chosen."""

    LOSS: ClassVar[str] = "binary cross-entropy"
    OPTIMIZER: ClassVar[str] = "Adam"
    SELECTION: ClassVar[str] = (
        "leave-one-position-out online replay: fewest early fires, then misses, then smallest |median delay|"
    )
    AUGMENTATION: ClassVar[str] = (
        "believed goal moved per window within the recipe's fixture offset, "
        "height and TCP length tolerances (blendctl.memory.dataset.augment_goal)"
    )

    config: TrainConfig
    """The knobs it ran with."""
    epochs_planned: int
    epochs_run: int
    chosen_epoch: int
    """The final model is its checkpoint at this epoch (1-based)."""
    evaluated_epochs: tuple[int, ...]
    """Epochs after which the folds replayed the detector online."""
    sampling: Sampling
    """Windows per training segment per epoch."""
    training_time_s: float
    """Wall time from the start of the pool to this model's last job [s]."""
    curves: dict[str, list[dict[str, Any]]]
    """Per job (held-out position, or :data:`FINAL`), one row per epoch."""

    def to_json(self) -> dict[str, Any]:
        """The sidecar's ``training``."""
        cfg = self.config
        return {
            "seed": cfg.seed,
            "loss": self.LOSS,
            "optimizer": self.OPTIMIZER,
            "learning_rate": cfg.learning_rate,
            "batch_size": cfg.batch_size,
            "max_epochs": cfg.max_epochs,
            "epochs_planned": self.epochs_planned,
            "epochs_run": self.epochs_run,
            "chosen_epoch": self.chosen_epoch,
            "min_epochs": cfg.min_epochs,
            "evaluated_epochs": list(self.evaluated_epochs),
            "selection": self.SELECTION,
            "threads": cfg.threads,
            "workers": cfg.workers,
            "budget_s": cfg.budget_s,
            "seconds_per_window_pass": pass_cost_s(cfg.stride),
            "sampling": asdict(self.sampling),
            "augmentation": self.AUGMENTATION,
            "training_time_s": self.training_time_s,
            "curves": self.curves,
        }


@dataclass(frozen=True)
class Validation:
    """The folds' window loss at the chosen epoch."""

    METHOD: ClassVar[str] = "leave one training position out (window loss of the folds at the chosen epoch)"

    loss: float | None
    """Mean over the folds of the held-out window loss (``None``: none evaluated)."""

    @property
    def near_chance(self) -> bool:
        """No loss, or one above :data:`NEAR_CHANCE_LOSS` (ln 2 = 0.693 is chance)."""
        return self.loss is None or self.loss > NEAR_CHANCE_LOSS

    def to_json(self) -> dict[str, Any]:
        """The sidecar's ``validation``."""
        return {"method": self.METHOD, "loss": self.loss, "near_chance": self.near_chance}


@dataclass(frozen=True)
class TrainingSummary:
    """What training measured about one model: the sidecar's own part (``NAME.json``).

    :func:`~blendctl.memory.model.save_model` adds the model's format, shape and input
    statistics to :meth:`to_json`'s keys.
    """

    model: str
    """Table II model name."""
    training_data: TrainingData
    training: TrainingRun
    validation: Validation
    folds: tuple[FoldReplay, ...]
    """The leave-one-position-out folds at the chosen epoch, by held-out position."""
    detector: ReplayTotals
    """The folds' replays pooled at the chosen epoch."""
    n_parameters: int
    code_version: str

    def to_json(self) -> dict[str, Any]:
        """The sidecar's keys, in the file's order."""
        return {
            "model": self.model,
            "training_data": self.training_data.to_json(),
            "training": self.training.to_json(),
            "validation": self.validation.to_json(),
            "lopo": {
                "epoch": self.training.chosen_epoch,
                "folds": [f.to_json() for f in self.folds],
                "total": self.detector.to_json(segments=False),
                "total_undisturbed": self.detector.part(False).to_json(segments=False),
                "total_disturbed": self.detector.part(True).to_json(segments=False),
            },
            "detector": self.detector.to_json(),
            "n_parameters": self.n_parameters,
            "code_version": self.code_version,
        }


@dataclass
class TrainResult:
    """A trained model and what was measured about it."""

    model: BiLSTMDetector
    summary: TrainingSummary
    history: list[EpochStats] = field(default_factory=list)

    @property
    def sidecar(self) -> dict[str, Any]:
        """:attr:`summary` in its JSON form (what :func:`~blendctl.memory.model.save_model` is given)."""
        return self.summary.to_json()


# --- budget ----------------------------------------------------------------------------------


def n_replay_windows(runs: Sequence[LabelledRun], model: str) -> int:
    """Detector calls the replay makes on ``runs``."""
    return sum(len(replay_ends(s, r.detector_every_n_steps)) for r in runs for s in r.segments_for(model))


def _n_segments(runs: Sequence[LabelledRun], model: str) -> int:
    return sum(len(r.segments_for(model)) for r in runs)


def eval_epochs(epochs: int, min_epochs: int, every: int) -> list[int]:
    """Epochs after which the folds replay the detector online: every ``every`` epochs from
    the later of ``min_epochs`` and half the epochs, and the last one."""
    first = min(epochs, max(min_epochs, epochs // 2))
    return sorted({*range(first, epochs + 1, max(every, 1)), epochs})


@dataclass(frozen=True)
class ModelPlan:
    """What one model costs per epoch, for :func:`plan_sampling`."""

    segment_sets: int
    """Training segments over all its jobs per epoch (about P times its segments)."""
    forward_windows: float
    """Replay and validation windows over the whole training (forward only)."""


def plan_sampling(
    budget_s: float,
    workers: int,
    plans: Sequence[ModelPlan],
    epochs: int = TARGET_EPOCHS,
    stride: int = DEFAULT_STRIDE,
) -> Sampling:
    """One sampling for every model: the windows per training segment that fit ``budget_s``
    per model on ``workers`` processes, for ``epochs`` epochs, once the replays and validation
    are reserved (1/4 far, 1/4 near the label, 1/2 hard negatives; at least
    :data:`MIN_WINDOWS_PER_SEGMENT`, at most :data:`MAX_WINDOWS_PER_SEGMENT`), a window pass
    of a stride-``stride`` model costing :func:`pass_cost_s`.

    One sampling for all models, not one per model: a model with long segments (the peg
    searches replay 3-4 times the ticks of the others) pays for them with budget, not with
    fewer training windows.
    """
    passes = len(plans) * budget_s * workers / pass_cost_s(stride)
    forward = FORWARD_FRACTION * sum(p.forward_windows for p in plans)
    sets = epochs * sum(p.segment_sets for p in plans)
    per_segment = int(
        np.clip((passes - forward) / max(sets, 1), MIN_WINDOWS_PER_SEGMENT, MAX_WINDOWS_PER_SEGMENT)
    )
    n_far = n_near = per_segment // 4
    return Sampling(n_far=n_far, n_near=n_near, n_hard=per_segment - n_far - n_near)


# --- one job ---------------------------------------------------------------------------------

_RUNS: list[LabelledRun] = []
"""The runs a pool's workers read (set before the pool forks)."""

_PROGRESS: Any = None
"""A multiprocessing queue for epoch progress from the workers (or ``None``)."""


def _predict(model: BiLSTMDetector, x: np.ndarray, batch: int = 128) -> np.ndarray:
    """Probabilities (B,) of windows (B, T, 32), forward only, in batches."""
    out = []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            out.append(model(torch.from_numpy(x[i : i + batch])).numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def _bce(model: BiLSTMDetector, x: np.ndarray, y: np.ndarray) -> float:
    """Mean binary cross-entropy of ``model`` on windows ``x`` with labels ``y``."""
    p = np.clip(_predict(model, x).astype(np.float64), 1e-7, 1 - 1e-7)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def feature_stats(model: BiLSTMDetector, x: np.ndarray, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature mean and std (32,) of the transformed features of windows ``x`` (B, T, 32)
    (decimated by the model's stride first, as the model sees them).

    Raises:
        TrainingDataError: ``x`` holds no window.
    """
    if len(x) == 0:
        raise TrainingDataError("no training window to compute the input statistics from")
    total = np.zeros(x.shape[-1])
    total_sq = np.zeros(x.shape[-1])
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            f = model.input_features(torch.from_numpy(x[i : i + batch])).double().reshape(-1, x.shape[-1])
            total += f.sum(0).numpy()
            total_sq += (f * f).sum(0).numpy()
    n = len(x) * model.steps  # rows of f: the decimated windows' steps
    mean = total / n
    std = np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0))
    return mean.astype(np.float32), std.astype(np.float32)


def _run_job(job: Job) -> JobResult:
    """Train one job (in a worker process, or in this one)."""
    torch.set_num_threads(job.config.threads)
    # The LSTM's backward through 500 steps makes denormal floats, which cost the CPU about 3x
    # (measured: 36 vs 11 ms per window); flushing them to zero changes nothing above 1e-38.
    torch.set_flush_denormal(True)
    runs = _RUNS
    train_runs = [runs[i] for i in job.train]
    val_runs = [runs[i] for i in job.val]
    cfg = job.config
    torch.manual_seed(job.seed)
    model = BiLSTMDetector(transform=cfg.transform, stride=cfg.stride)
    counts: dict[str, int] = {}
    rng0 = np.random.default_rng([job.seed, 2, 1])
    x0, y0 = draw_windows(train_runs, job.model, rng0, job.sampling, counts, augment=True)
    mean, std = feature_stats(model, x0)
    model.set_input_stats(torch.from_numpy(mean), torch.from_numpy(std))
    val_counts: dict[str, int] = {}
    half = cfg.val_windows_per_segment // 2
    val_sampling = Sampling(n_far=half, n_near=cfg.val_windows_per_segment - half, n_hard=0)
    x_val, y_val = draw_windows(
        val_runs, job.model, np.random.default_rng([job.seed, 1]), val_sampling, val_counts
    )

    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    loss_fn = nn.BCEWithLogitsLoss()
    history: list[dict[str, Any]] = []
    checkpoints: list[dict[str, np.ndarray]] = []
    online: list[dict[str, Any] | None] = []
    start = time.perf_counter()
    evals = eval_epochs(job.epochs, cfg.min_epochs, cfg.eval_every)
    for epoch in range(1, job.epochs + 1):
        rng = np.random.default_rng([job.seed, 2, epoch])
        x, y = (
            (x0, y0) if epoch == 1 else draw_windows(train_runs, job.model, rng, job.sampling, augment=True)
        )
        order = rng.permutation(len(x))
        model.train()
        total = 0.0
        for i in range(0, len(x), cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            xb, yb = torch.from_numpy(x[idx]), torch.from_numpy(y[idx])
            opt.zero_grad()
            loss = loss_fn(model.logits(xb), yb)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        model.eval()
        if job.name == FINAL:  # the folds' weights are only ever measured, never shipped
            checkpoints.append({k: v.detach().clone().numpy() for k, v in model.state_dict().items()})
        evaluate = bool(val_runs) and epoch in evals
        val_loss = _bce(model, x_val, y_val) if evaluate and len(x_val) else None
        metrics = detector_metrics(model, val_runs, job.model) if evaluate else None
        online.append(metrics)
        row = {
            "epoch": epoch,
            "train_loss": total / max(len(x), 1),
            "val_loss": val_loss,
            "early": None if metrics is None else metrics["early"],
            "misses": None if metrics is None else metrics["misses"],
            "delay_median_s": None if metrics is None else metrics["delay_median_s"],
            "elapsed_s": round(time.perf_counter() - start, 2),
        }
        history.append(row)
        if _PROGRESS is not None:
            _PROGRESS.put((job.model, job.name, job.epochs, row))
    return JobResult(job.name, history, checkpoints, counts, val_counts, online)


def _init_worker(threads: int) -> None:
    os.environ["OMP_NUM_THREADS"] = str(threads)
    torch.set_num_threads(threads)


# --- detector metrics ------------------------------------------------------------------------


def detector_metrics(model: BiLSTMDetector, runs: Sequence[LabelledRun], name: str) -> dict[str, Any]:
    """Replay ``model`` online on ``runs``' ``name`` segments and measure its fires.

    An *early* fire is one the referee would judge a premature transition: the true end does
    not follow within :data:`~blendctl.referee.PREMATURE_GRACE_S` (0.25 s). A search detector
    that fires as the tip starts to drop into the mouth fires some milliseconds before the
    simulator flags the tip as in it; those are counted apart (``before_true_end``), with the
    earliest fire's delay (``earliest_s``).

    Returns:
        ``n_segments``, ``on_arrival`` (segments done on arrival), ``fired``, ``early``,
        ``before_true_end``, ``earliest_s``, ``misses`` (no fire within the segment), ``delay_median_s`` and
        ``delay_p95_s`` of fire time minus true end over the fires, ``reference`` counts (true
        end from the log or the label), and one row per segment.
    """
    rows = []
    for r in runs:
        for s in r.segments_for(name):
            ends = replay_ends(s, r.detector_every_n_steps)
            y = _predict(model, r.windows(ends)) if len(ends) else np.zeros(0, np.float32)
            m = first_fire(y, s.threshold, s.moving_average)
            ref = s.true_end_s if s.true_end_s is not None else s.label_s
            fire_s = float(r.t_s[ends[m]]) if m is not None else None
            reference = EventKind.TRUE_END if s.true_end_s is not None else "label"
            rows.append(
                {
                    "run": r.name,
                    "position": r.position,
                    "disturbed": r.is_disturbed,
                    "index": s.index,
                    "on_arrival": s.on_arrival,
                    "threshold": s.threshold,
                    "moving_average": s.moving_average,
                    "every_n_steps": r.detector_every_n_steps,
                    "fire_s": fire_s,
                    "true_end_s": s.true_end_s,
                    "label_s": s.label_s,
                    "no_event": s.no_event,
                    "reference": NO_EVENT if s.no_event else reference,
                    "delay_s": None if fire_s is None or s.no_event else fire_s - ref,
                }
            )
    return summarise_rows(rows)


def summarise_rows(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts and delay quantiles of replayed segments (see :func:`detector_metrics`)."""
    delays = np.array([row["delay_s"] for row in rows if row["delay_s"] is not None])
    # a fire in a segment without an event (the BO a failed run failed in) is early whenever it comes
    no_event_fires = sum(bool(row.get("no_event")) and row["fire_s"] is not None for row in rows)
    return {
        "n_segments": len(rows),
        "on_arrival": sum(bool(row.get("on_arrival")) for row in rows),
        "no_event": sum(bool(row.get("no_event")) for row in rows),
        "fired": len(delays) + no_event_fires,
        "early": int(np.sum(delays < -PREMATURE_GRACE_S)) + no_event_fires,
        "before_true_end": int(np.sum(delays < 0)),
        "earliest_s": float(delays.min()) if len(delays) else None,
        "misses": sum(row["fire_s"] is None and not row.get("no_event") for row in rows),
        "delay_median_s": float(np.median(delays)) if len(delays) else None,
        "delay_p95_s": float(np.percentile(delays, 95)) if len(delays) else None,
        "reference": {
            EventKind.TRUE_END: sum(row["reference"] == EventKind.TRUE_END for row in rows),
            "label": sum(row["reference"] == "label" for row in rows),
        },
        "segments": list(rows),
    }


# --- choosing the epoch ----------------------------------------------------------------------


def choose_epoch(folds: Sequence[JobResult], min_epochs: int) -> tuple[int, dict[str, Any]]:
    """The epoch (1-based) whose folds together fire early least, then miss least, then have
    the smallest median delay (ties: the earliest); at least ``min_epochs`` where run.

    Returns:
        The epoch and the pooled replay metrics of the folds at it.
    """
    n = min(len(f.online) for f in folds)
    evaluated = [e for e in range(1, n + 1) if all(f.online[e - 1] is not None for f in folds)]
    candidates = [e for e in evaluated if e >= min_epochs] or evaluated
    if not candidates:
        raise TrainingDataError("no epoch was replayed on the held-out positions")
    best: tuple[tuple[float, ...], int, dict[str, Any]] | None = None
    for e in candidates:
        rows = [row for f in folds for row in (f.online[e - 1] or {"segments": []})["segments"]]
        pooled = summarise_rows(rows)
        delay = pooled["delay_median_s"]
        key = (pooled["early"], pooled["misses"], math.inf if delay is None else abs(delay))
        if best is None or key < best[0]:
            best = (key, e, pooled)
    assert best is not None  # candidates is not empty
    return best[1], best[2]


# --- one model -------------------------------------------------------------------------------


def model_plan(name: str, chosen: Sequence[LabelledRun], cfg: TrainConfig, epochs: int) -> ModelPlan:
    """The per-epoch training segments and the forward windows of model ``name``'s jobs."""
    positions = {r.position for r in chosen}
    n_seg = _n_segments(chosen, name)
    n_evals = len(eval_epochs(epochs, cfg.min_epochs, cfg.eval_every))
    forward = n_evals * (n_replay_windows(chosen, name) + n_seg * cfg.val_windows_per_segment)
    return ModelPlan(segment_sets=n_seg * len(positions), forward_windows=forward)


def plan_jobs(
    name: str, chosen: Sequence[LabelledRun], offset: int, cfg: TrainConfig, sampling: Sampling, epochs: int
) -> list[Job]:
    """The folds (one per training position) and the final job of model ``name``.

    ``offset`` is the index of ``chosen[0]`` in the pool's run list.

    Raises:
        TrainingDataError: the runs stand at fewer than two training positions.
    """
    positions = sorted({r.position for r in chosen})
    if len(positions) < 2:
        raise TrainingDataError(
            f"model {name}: its runs stand at {len(positions)} training position(s); leaving one "
            "position out needs runs at two or more"
        )
    per_seg = sampling.n_far + sampling.n_near + sampling.n_hard
    jobs = []
    for p in [*positions, FINAL]:
        train = tuple(offset + i for i, r in enumerate(chosen) if r.position != p)
        val = tuple(offset + i for i, r in enumerate(chosen) if r.position == p)
        held = [chosen[i - offset] for i in val]
        cost = epochs * per_seg * _n_segments(
            [chosen[i - offset] for i in train], name
        ) + FORWARD_FRACTION * (n_replay_windows(held, name))
        # Every job of a model starts from the same weights and draws with the same seed.
        jobs.append(Job(name, p, train, val, cfg.seed, epochs, sampling, cfg, cost))
    return jobs


def _assemble(
    name: str,
    chosen: Sequence[LabelledRun],
    jobs: Sequence[Job],
    results: dict[str, JobResult],
    cfg: TrainConfig,
    elapsed_s: float,
) -> TrainResult:
    folds = [results[j.name] for j in jobs if j.name != FINAL]
    final = results[FINAL]
    epochs_done = min(len(r.history) for r in results.values())
    epoch, pooled = choose_epoch(folds, cfg.min_epochs)
    model = BiLSTMDetector(transform=cfg.transform, stride=cfg.stride)
    model.load_state_dict({k: torch.from_numpy(v) for k, v in final.checkpoints[epoch - 1].items()})
    model.eval()
    by_name = {j.name: j for j in jobs}
    fold_rows = tuple(
        FoldReplay(
            held_out=f.name,
            runs_train=len(by_name[f.name].train),
            runs_held_out=len(by_name[f.name].val),
            replay=ReplayTotals.from_json(f.online[epoch - 1] or summarise_rows([])),
            window_val_loss=f.history[epoch - 1]["val_loss"],
        )
        for f in folds
    )
    val_losses = [r.window_val_loss for r in fold_rows if r.window_val_loss is not None]
    job0 = jobs[-1]
    summary = TrainingSummary(
        model=name,
        training_data=TrainingData(
            runs=data_summary(chosen),
            positions=tuple(sorted({r.position for r in chosen})),
            selected_of=len(chosen),
            max_runs=cfg.max_runs,
            label_source=tuple(sorted({r.label_source for r in chosen})),
            windows_per_epoch=final.window_counts,
            held_out_windows={k: sum(f.val_window_counts.get(k, 0) for f in folds) for k in WINDOW_KINDS},
        ),
        training=TrainingRun(
            config=cfg,
            epochs_planned=job0.epochs,
            epochs_run=epochs_done,
            chosen_epoch=epoch,
            evaluated_epochs=tuple(eval_epochs(job0.epochs, cfg.min_epochs, cfg.eval_every)),
            sampling=job0.sampling,
            training_time_s=round(elapsed_s, 2),
            curves={r.name: r.history for r in results.values()},
        ),
        validation=Validation(float(np.mean(val_losses)) if val_losses else None),
        folds=fold_rows,
        detector=ReplayTotals.from_json(pooled),
        n_parameters=n_parameters(model),
        code_version=code_version(),
    )
    history = [
        EpochStats(
            name,
            r.name,
            h["epoch"],
            job0.epochs,
            h["train_loss"],
            h["val_loss"],
            h["early"],
            h["misses"],
            h["elapsed_s"],
        )
        for r in results.values()
        for h in r.history
    ]
    return TrainResult(model, summary, history)


def _choose_runs(name: str, runs: Sequence[LabelledRun], cfg: TrainConfig) -> list[LabelledRun]:
    if name not in MODEL_NAMES:
        raise BlendctlError(f"unknown model {name!r}; Table II models: {', '.join(MODEL_NAMES)}")
    chosen = select_runs(runs, name, cfg.seed, cfg.max_runs)
    if not chosen:
        raise TrainingDataError(f"model {name}: no labelled run has a BO it decides")
    return chosen


def train_many(
    names: Sequence[str],
    runs: Sequence[LabelledRun],
    config: TrainConfig | None = None,
    progress: Progress | None = None,
    on_model: Callable[[TrainResult], None] | None = None,
) -> list[TrainResult]:
    """Train the Table II models ``names`` on ``runs``, their folds and final jobs sharing one
    pool of ``config.workers`` processes (the largest job first).

    Args:
        on_model: Called with each model as soon as all its jobs are done (e.g. to save it).

    Raises:
        TrainingDataError: a model has no run, or its runs stand at one position only.
    """
    global _RUNS, _PROGRESS
    cfg = config or TrainConfig()
    chosen: dict[str, list[LabelledRun]] = {n: _choose_runs(n, runs, cfg) for n in names}
    pool_runs: list[LabelledRun] = []
    epochs = min(cfg.max_epochs, TARGET_EPOCHS) if cfg.sampling is None else cfg.max_epochs
    sampling = cfg.sampling or plan_sampling(
        cfg.budget_s, cfg.workers, [model_plan(n, chosen[n], cfg, epochs) for n in names], epochs, cfg.stride
    )
    jobs: dict[str, list[Job]] = {}
    for n in names:
        jobs[n] = plan_jobs(n, chosen[n], len(pool_runs), cfg, sampling, epochs)
        pool_runs.extend(chosen[n])
    _RUNS = pool_runs
    start = time.perf_counter()
    results: dict[str, dict[str, JobResult]] = {n: {} for n in names}
    out: dict[str, TrainResult] = {}
    order = sorted((j for js in jobs.values() for j in js), key=lambda j: -j.cost)

    def finish(job: Job, result: JobResult) -> None:
        results[job.model][job.name] = result
        if len(results[job.model]) == len(jobs[job.model]):
            trained = _assemble(
                job.model,
                chosen[job.model],
                jobs[job.model],
                results[job.model],
                cfg,
                time.perf_counter() - start,
            )
            out[job.model] = trained
            if on_model is not None:
                on_model(trained)

    def report(item: tuple[str, str, int, dict[str, Any]]) -> None:
        if progress is None:
            return
        model, job_name, total, h = item
        progress(
            EpochStats(
                model,
                job_name,
                h["epoch"],
                total,
                h["train_loss"],
                h["val_loss"],
                h["early"],
                h["misses"],
                h["elapsed_s"],
            )
        )

    try:
        if cfg.workers <= 1:
            _PROGRESS = None
            threads_before = torch.get_num_threads()
            try:
                for job in order:
                    result = _run_job(job)
                    for h in result.history:
                        report((job.model, job.name, job.epochs, h))
                    finish(job, result)
            finally:
                torch.set_num_threads(threads_before)
        else:
            ctx = multiprocessing.get_context("fork")
            _PROGRESS = ctx.Queue()
            with ProcessPoolExecutor(
                max_workers=cfg.workers, mp_context=ctx, initializer=_init_worker, initargs=(cfg.threads,)
            ) as pool:
                futures: dict[Future[JobResult], Job] = {pool.submit(_run_job, j): j for j in order}
                pending = set(futures)
                while pending:
                    with contextlib.suppress(queue.Empty):
                        report(_PROGRESS.get(timeout=0.2))
                    for fut in [f for f in pending if f.done()]:
                        pending.discard(fut)
                        finish(futures[fut], fut.result())
                while True:
                    try:
                        report(_PROGRESS.get_nowait())
                    except queue.Empty:
                        break
    finally:
        _RUNS, _PROGRESS = [], None
    return [out[n] for n in names]


def train_model(
    name: str,
    runs: Sequence[LabelledRun],
    config: TrainConfig | None = None,
    progress: Progress | None = None,
) -> TrainResult:
    """Train the Table II model ``name`` on the labelled ``runs`` (leave-one-position-out folds
    and the final model) and measure it; see the module docstring.

    Raises:
        TrainingDataError: no run holds a ``name`` segment, or they stand at one position only.
    """
    return train_many([name], runs, config, progress)[0]


# --- all models ------------------------------------------------------------------------------


def train_models(
    logs: Path,
    out: Path,
    models: Sequence[str] | None = None,
    config: TrainConfig | None = None,
    note: Callable[[str], None] | None = None,
    progress: Progress | None = None,
) -> list[tuple[Path, TrainingSummary]]:
    """Train the named models (default: every Table II model with data) on the labelled logs
    under ``logs`` and write each to ``out/NAME.safetensors`` + ``NAME.json`` as soon as it is
    done.

    Returns:
        ``(weights file, summary)`` per model written.

    Raises:
        BlendctlError: an unknown model name; no usable labelled log; a named model without
            runs at two training positions; no model could be trained.
    """
    say = note or (lambda _msg: None)
    unknown = [m for m in models or () if m not in MODEL_NAMES]
    if unknown:
        raise BlendctlError(
            f"unknown model(s) {', '.join(unknown)}; Table II models: {', '.join(MODEL_NAMES)}"
        )
    runs = load_runs(logs, say)
    wanted = list(dict.fromkeys(models)) if models else list(MODEL_NAMES)
    positions = {m: {r.position for r in runs if r.segments_for(m)} for m in wanted}
    short = [m for m in wanted if len(positions[m]) < 2]
    if models and short:
        counts = ", ".join(f"{m} ({len(positions[m])})" for m in short)
        raise TrainingDataError(
            f"{logs}: too few training positions for {counts}; "
            "each model needs labelled runs at two or more (one is held out at a time)"
        )
    for m in short:
        say(f"{m}: labelled runs at {len(positions[m])} training position(s), needs 2 or more: not trained")
    todo = [m for m in wanted if m not in short]
    if not todo:
        raise TrainingDataError(f"{logs}: no model has labelled runs at two training positions")
    written: list[tuple[Path, TrainingSummary]] = []

    def save(result: TrainResult) -> None:
        weights, _ = save_model(out / result.summary.model, result.model, result.summary.to_json())
        written.append((weights, result.summary))

    train_many(todo, runs, config, progress, on_model=save)
    order = {m: i for i, m in enumerate(todo)}
    return sorted(written, key=lambda w: order[w[1].model])
