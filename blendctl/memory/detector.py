"""The online inference path: one BiLSTM call on the last 500 PQM vectors, then Table II.

:class:`Detector` loads a model file pair (:mod:`blendctl.memory.model`) and answers
``predict(window) -> y_hat``; :class:`MovingAverageTrigger` smooths its outputs with Table
II's moving average of size k and says when the mean exceeds delta. :func:`first_fire` is the
same rule over a whole sequence, for replaying logs.

Moving average: the BO is done at the first detector output at which the mean of the last k
outputs *of this BO* exceeds delta; before k outputs exist it cannot fire (so a single
confident output right after a BO starts does not end it).

Single-threaded: ``Detector`` sets ``torch.set_num_threads(1)`` (process-wide). Per-call cost
of one 500 x 32 window on this 2-core machine (torch 2.13 CPU, median of 300 calls after 20
warm-up calls, the paths interleaved so that other load hits all alike; ``python -m
blendctl.memory.detector --bench``), all paths giving the same output:

    eager, torch.no_grad                   3.59 ms
    eager, torch.inference_mode            3.49 ms
    TorchScript trace + freeze             3.49 ms   <- chosen (see below)
    eager, inference_mode, 2 threads       4.51 ms   (slower; far worse when the other core is busy)
    ONNX Runtime 1.32, 1 thread            2.70 ms   (torch eager 3.78 ms in the same interleaved run)

The single-thread torch paths are within noise of each other when called alone: the cost is the
LSTM kernels. In the loop, though, the call runs on a worker thread beside the control loop,
and there every return from torch to Python takes the GIL back from the loop; the eager
model's dozen Python-level steps then made the loop wait (usb at 50 Hz: 3.1x real time, 6.0x
with the TorchScript call; ``blendctl.switching.learned``). So the LSTM part runs as one traced
and frozen TorchScript call (the same output, bit for bit) and the input transform runs in the
loop's own thread (:meth:`Detector.features`). ONNX Runtime is about 28 % faster with the same
output, but it would add a dependency; not taken here (issue 16 weighs the runtimes).
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch

from blendctl.errors import ModelError
from blendctl.memory.model import BiLSTMDetector, load_model
from blendctl.vocabulary import INPUT_SIZE, WINDOW

BACKEND = "torchscript_trace_freeze"
"""Chosen inference path of the LSTM (see the module docstring): one frozen TorchScript call."""


def first_fire(outputs: np.ndarray, threshold: float, k: int) -> int | None:
    """Index of the first output at which the mean of the last ``k`` outputs exceeds
    ``threshold`` (needs ``k`` outputs), or ``None``."""
    y = np.asarray(outputs, dtype=np.float64)
    if len(y) < k:
        return None
    c = np.concatenate(([0.0], np.cumsum(y)))
    means = (c[k:] - c[:-k]) / k  # means[i] averages y[i : i + k]
    hits = np.flatnonzero(means > threshold)
    return int(hits[0]) + k - 1 if len(hits) else None


class MovingAverageTrigger:
    """Table II's rule online: the mean of the last ``k`` detector outputs above ``threshold``.

    Args:
        threshold: delta in (0, 1).
        k: Moving-average size (>= 1).
    """

    def __init__(self, threshold: float, k: int) -> None:
        if not 0.0 < threshold < 1.0 or k < 1:
            raise ValueError(f"need 0 < threshold < 1 and k >= 1, got {threshold}, {k}")
        self.threshold, self.k = float(threshold), int(k)
        self._recent: deque[float] = deque(maxlen=self.k)

    def reset(self) -> None:
        """Forget the outputs (call when a BO starts)."""
        self._recent.clear()

    def update(self, y_hat: float) -> bool:
        """Add one detector output; whether the BO is now done."""
        self._recent.append(float(y_hat))
        return len(self._recent) == self.k and sum(self._recent) / self.k > self.threshold

    @property
    def mean(self) -> float:
        """Current moving average (0 before any output)."""
        return sum(self._recent) / len(self._recent) if self._recent else 0.0


class _Readout(torch.nn.Module):
    """sigmoid(logits) of transformed features: the part of the model the thread runs."""

    def __init__(self, model: BiLSTMDetector) -> None:
        super().__init__()
        self.model = model

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.model.logits_of_features(feats))


class Detector:
    """A loaded Table II model, ready for single-window calls in the control loop.

    Args:
        path: Model file (``NAME``, ``NAME.safetensors`` or ``NAME.json``).
        kind: BO kind it is loaded for; a model for another kind is a :class:`ModelError`.

    Raises:
        ModelError: the files cannot be loaded or do not fit (see
            :func:`~blendctl.memory.model.load_model`).
    """

    def __init__(self, path: str | Path, kind: str | None = None) -> None:
        torch.set_num_threads(1)  # measured fastest for one window; the loop is single-threaded
        self.model, self.sidecar = load_model(path, kind)
        self.path = Path(path)
        self.name: str = self.sidecar["model"]
        self._net: BiLSTMDetector = self.model
        # The LSTM part as one frozen TorchScript call: the same arithmetic, but one call into
        # torch instead of a dozen Python-level ones, each of which takes the GIL back from
        # the control loop when it runs on the detector thread.
        with torch.inference_mode(False), torch.no_grad():
            example = torch.zeros(1, WINDOW, INPUT_SIZE)
            self._lstm = torch.jit.freeze(torch.jit.trace(_Readout(self.model).eval(), example))

    @property
    def input_mean(self) -> np.ndarray:
        """Stored input statistics (32,)."""
        return self.model.input_mean.numpy().copy()

    @property
    def input_std(self) -> np.ndarray:
        """Stored input standard deviations (32,)."""
        return self.model.input_std.numpy().copy()

    def features(self, window: np.ndarray) -> torch.Tensor:
        """The model's input transform (:mod:`blendctl.memory.features`) of one raw PQM window
        (500, 32), oldest sample first, as a (1, 500, 32) tensor.

        Split from :meth:`predict_features` so that the loop can run these few dozen small
        tensor operations itself and hand only the LSTM to the detector thread: each small
        operation takes Python's GIL, and a thread that needs it many times per call waits on
        the loop's switch interval every time (measured: usb at 50 Hz ran at 3.1x real time
        with the transform on the detector thread, against 6.7x oracle).
        """
        w = np.asarray(window, dtype=np.float32)
        if w.shape != (WINDOW, INPUT_SIZE):
            raise ModelError(f"{self.path}: window must have shape ({WINDOW}, {INPUT_SIZE}), got {w.shape}")
        with torch.inference_mode():
            return self._net.input_features(torch.from_numpy(w)[None])

    def predict_features(self, feats: torch.Tensor) -> float:
        """y_hat in (0, 1) of one window already transformed by :meth:`features`."""
        with torch.no_grad():
            return float(self._lstm(feats)[0])

    def predict(self, window: np.ndarray) -> float:
        """y_hat in (0, 1) of one raw PQM window (500, 32), oldest sample first."""
        return self.predict_features(self.features(window))


def bench(calls: int = 300, seed: int = 0) -> dict[str, Any]:
    """Median per-call cost [ms] of the candidate inference paths on one random window."""
    torch.manual_seed(seed)
    model = BiLSTMDetector().eval()
    x = torch.from_numpy(np.random.default_rng(seed).normal(size=(1, WINDOW, INPUT_SIZE)).astype(np.float32))

    def eager_no_grad() -> torch.Tensor:
        with torch.no_grad():
            return model(x)[0]

    def eager_inference() -> torch.Tensor:
        with torch.inference_mode():
            return model(x)[0]

    with torch.no_grad():
        traced = torch.jit.freeze(torch.jit.trace(model, x))

    def scripted() -> torch.Tensor:
        with torch.no_grad():
            return traced(x)[0]

    paths: dict[str, tuple[Any, int]] = {
        "eager_no_grad": (eager_no_grad, 1),
        "eager_inference_mode": (eager_inference, 1),
        "torchscript_trace_freeze": (scripted, 1),
        "eager_inference_mode_2_threads": (eager_inference, 2),
    }
    times: dict[str, list[float]] = {label: [] for label in paths}
    outputs: dict[str, float] = {}
    for rep in range(calls + 20):  # interleaved, so that other load on the machine hits all alike
        for label, (fn, threads) in paths.items():
            torch.set_num_threads(threads)
            t0 = time.perf_counter()
            outputs[label] = float(fn())
            if rep >= 20:
                times[label].append(time.perf_counter() - t0)
    results: dict[str, Any] = {
        label: {"ms": round(1e3 * float(np.median(t)), 3), "y": outputs[label]} for label, t in times.items()
    }
    torch.set_num_threads(1)
    return results


if __name__ == "__main__":
    import json
    import sys

    if "--bench" in sys.argv:
        print(json.dumps(bench(), indent=2))
