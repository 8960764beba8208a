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
with the TorchScript call; ``blendctl.switching.learned``). So the whole model -- decimation,
input transform, standardisation, LSTM and readout -- runs as one traced and frozen TorchScript
call (the same output as eager, bit for bit): TorchScript runs its graph with the GIL released,
so the worker thread takes the GIL only to start and to return. (Until 2026-12-17 the input
transform, a few dozen small tensor operations, ran in the loop's own thread instead: 1-1.4 ms
of the loop's time at every detector tick.) ONNX Runtime is about 28 % faster, with outputs
within 1.2e-7 of torch's, but it would add a dependency; not taken (weighed below).

Re-measured on a loaded machine (load average ~4 on the 2 cores, so every absolute
value is ~2.5x the table above; read the ratios), the LSTM call alone on real usb features,
interleaved, median of 300, 1 thread; ONNX Runtime 1.32 in a throwaway venv, not a dependency:

    stride 1  TorchScript 8.6 ms   ONNX Runtime 6.3 ms (0.73)   |diff| <= 1.2e-7
    stride 2  TorchScript 5.0 ms   ONNX Runtime 3.2 ms (0.65)   |diff| <= 3.2e-8
    stride 5  TorchScript 2.9 ms   ONNX Runtime 1.5 ms (0.51)   |diff| <= 6.0e-8
    torch.compile (inductor, stride 1): compiles here (gcc), no faster than TorchScript

A stride (:mod:`blendctl.memory.model`) cuts the call about in proportion to the steps; ONNX
Runtime is not bit-identical to torch (the golden runs would change) and stays out. Computing
the forward direction incrementally between calls is not exact: the input transform refers
every feature to the window's first sample and the forward LSTM starts from zero there, so
when the window's start moves every forward state changes; only layer 1's forward direction
could be carried at all (layer 1's backward and both of layer 2's depend on the newest
samples), an upper bound of 2.3 of 8.6 ms. Exact but not bit-identical (1 ulp of y_hat on
10-20 % of windows): layer 2's backward output at the last step sees only that step, so it
is one LSTM cell step instead of 500 (6.9 vs 8.6 ms); not taken, for the golden runs.
"""

from __future__ import annotations

import time
import warnings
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
        # The whole model as one frozen TorchScript call (see the module docstring: the GIL),
        # traced at the raw window's shape; the trace records the model's own stride and
        # transform, so it warns that its shape check became a constant, which it is.
        with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            example = torch.zeros(1, WINDOW, INPUT_SIZE)
            self._frozen = torch.jit.freeze(torch.jit.trace(self.model.eval(), example))

    @property
    def input_mean(self) -> np.ndarray:
        """Stored input statistics (32,)."""
        return self.model.input_mean.numpy().copy()

    @property
    def input_std(self) -> np.ndarray:
        """Stored input standard deviations (32,)."""
        return self.model.input_std.numpy().copy()

    @property
    def stride(self) -> int:
        """The model's stride: its LSTM sees every this-many-th sample of the window."""
        return self.model.stride

    def predict(self, window: np.ndarray) -> float:
        """y_hat in (0, 1) of one raw PQM window (500, 32), oldest sample first, in one frozen
        TorchScript call (the model's decimation and input transform included).

        Raises:
            ModelError: The window does not have shape (500, 32).
        """
        w = np.asarray(window, dtype=np.float32)
        if w.shape != (WINDOW, INPUT_SIZE):
            raise ModelError(f"{self.path}: window must have shape ({WINDOW}, {INPUT_SIZE}), got {w.shape}")
        with torch.no_grad():
            return float(self._frozen(torch.from_numpy(w)[None])[0])


BENCH_STRIDES: tuple[int, ...] = (1, 2, 5)
"""Strides the benchmark times on the chosen path (:mod:`blendctl.memory.model`)."""

WARMUP_CALLS = 20
"""Calls of every path before the timed ones."""


def _compiled(model: BiLSTMDetector, x: torch.Tensor) -> tuple[Any, str | None]:
    """``torch.compile(model)`` after one compiling call, or ``None`` and why it failed."""
    try:
        compiled = torch.compile(model, dynamic=False)
        with torch.no_grad():
            compiled(x)
    except Exception as exc:  # a missing compiler or header is reported, not raised
        first = (str(exc).strip().splitlines() or [""])[0][:300]
        return None, f"{type(exc).__name__}: {first}"
    return compiled, None


def bench(calls: int = 300, seed: int = 0, compile_: bool = True) -> dict[str, Any]:
    """Median per-call cost [ms] of the candidate inference paths on one random window.

    Every path gets the same (1, 500, 32) raw window and the same weights; the paths run
    interleaved, one call each per round, so that other load on the machine hits all alike
    (:data:`WARMUP_CALLS` untimed rounds first). ``torchscript_trace_freeze_stride_N`` is the
    chosen path for a stride-N model (the decimation and input transform inside the trace, as
    :class:`Detector` runs it); ``torch_compile`` (the inductor
    backend, stride 1) is timed only if it compiles here, else its error is returned.

    Returns:
        Per path ``ms`` (median per call), ``y`` (its output), ``stride``, ``threads`` and
        ``max_abs_diff`` against eager ``no_grad`` at the same stride; ``torch_compile_error``
        where that path failed; and ``calls``, ``torch`` (version).
    """
    torch.manual_seed(seed)
    model = BiLSTMDetector().eval()
    x = torch.from_numpy(np.random.default_rng(seed).normal(size=(1, WINDOW, INPUT_SIZE)).astype(np.float32))
    by_stride: dict[int, BiLSTMDetector] = {}
    for stride in BENCH_STRIDES:  # the same weights, each stride's decimation
        m = BiLSTMDetector(stride=stride)
        m.load_state_dict(model.state_dict())
        by_stride[stride] = m.eval()

    def eager_no_grad() -> torch.Tensor:
        with torch.no_grad():
            return model(x)[0]

    def eager_inference() -> torch.Tensor:
        with torch.inference_mode():
            return model(x)[0]

    def frozen(m: BiLSTMDetector) -> Any:
        with torch.no_grad():
            traced = torch.jit.freeze(torch.jit.trace(m, x))

        def call() -> torch.Tensor:
            with torch.no_grad():
                return traced(x)[0]

        return call

    # label -> (call, threads, stride)
    paths: dict[str, tuple[Any, int, int]] = {
        "eager_no_grad": (eager_no_grad, 1, 1),
        "eager_inference_mode": (eager_inference, 1, 1),
        "torchscript_trace_freeze": (frozen(model), 1, 1),
        "eager_inference_mode_2_threads": (eager_inference, 2, 1),
    }
    for stride in BENCH_STRIDES[1:]:
        paths[f"torchscript_trace_freeze_stride_{stride}"] = (frozen(by_stride[stride]), 1, stride)
    results: dict[str, Any] = {"calls": calls, "torch": torch.__version__}
    if compile_:
        torch.set_num_threads(1)
        compiled, error = _compiled(model, x)
        if compiled is None:
            results["torch_compile_error"] = error
        else:

            def compiled_call() -> torch.Tensor:
                with torch.no_grad():
                    return compiled(x)[0]

            paths["torch_compile"] = (compiled_call, 1, 1)
    with torch.no_grad():
        reference = {stride: float(m(x)[0]) for stride, m in by_stride.items()}
    times: dict[str, list[float]] = {label: [] for label in paths}
    outputs: dict[str, float] = {}
    for rep in range(calls + WARMUP_CALLS):
        for label, (fn, threads, _stride) in paths.items():
            torch.set_num_threads(threads)
            t0 = time.perf_counter()
            outputs[label] = float(fn())
            if rep >= WARMUP_CALLS:
                times[label].append(time.perf_counter() - t0)
    for label, (_fn, threads, stride) in paths.items():
        results[label] = {
            "ms": round(1e3 * float(np.median(times[label])), 3),
            "y": outputs[label],
            "stride": stride,
            "threads": threads,
            "max_abs_diff": abs(outputs[label] - reference[stride]),
        }
    torch.set_num_threads(1)
    return results


if __name__ == "__main__":
    import json
    import sys

    if "--bench" in sys.argv:
        print(json.dumps(bench(compile_="--no-compile" not in sys.argv), indent=2))
