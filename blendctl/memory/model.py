"""The BiLSTM termination detector of Sec. II.C.2, and its files.

    w   = s_{t-T+1..t}, every N-th sample ending at t  the input window, stride N (default 1)
    u_t = T(w)_t                                   the input transform (blendctl.memory.features)
    z_t = (u_t - mean) / std                       standardised, statistics stored with the model
    h_t = [LSTM_f(z_t, h_t-1); LSTM_b(z_t, h_t+1)]  (10)-(12), two bidirectional layers of 64 units
    y_hat = sigmoid(W h_T + b)                      (13) on the window's last step T

Stride. The paper's input is every sample of the last :data:`WINDOW` (0.5 s at 1 kHz), and
``stride=1`` keeps it, bit for bit. A model with stride N > 1 sees every N-th sample of the
same 0.5 s ending at the newest one (samples N-1, 2N-1, ..., T-1 of the window: T/N steps,
N a divisor of T), so the recurrence (10)-(12) runs over T/N steps and one call costs about
1/N (``python -m blendctl.memory.detector --bench``). The decimation happens in one place,
:meth:`BiLSTMDetector.input_features`, before the input transform, so training, the replays
of :mod:`blendctl.memory.train` and the control loop (:mod:`blendctl.memory.detector`) all
decimate alike; the loop's ring buffer keeps the full window. The stride is stored in the
sidecar; a sidecar without it (every model before the option) means stride 1.

One model per Table II name (``establish_contact``, ``find_hole``, ...); a model file pair is

* ``NAME.safetensors``: the weights and the input statistics as float32 tensors (safetensors,
  so loading never unpickles and never executes code), with ``format_version`` and ``model``
  in its string metadata so that a weights file cannot silently pair with another sidecar;
* ``NAME.json``: the sidecar, human-readable: format version, model name, the BO kinds it
  serves, input size, window, stride, input transform and feature names, input statistics, training
  data summary, validation and detector metrics, training time, code version.

:func:`load_model` checks both files against each other and against this code and raises
:class:`~blendctl.errors.ModelError` naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save
from torch import nn

from blendctl import code_version
from blendctl.errors import ModelError
from blendctl.files import read_limited, write_atomic
from blendctl.memory import features
from blendctl.runlog import json_safe
from blendctl.vocabulary import INPUT_SIZE, MODEL_FOR_KIND, MODEL_NAMES, WINDOW, kinds_for_model

FORMAT_VERSION = 2
"""Version of the model file pair; :func:`load_model` refuses any other (1: raw PQMs, no
input transform; 2: the input transform named in the sidecar, and an optional ``stride``,
1 where absent, so that every version-2 file written before the option loads unchanged)."""

HIDDEN_SIZE = 64
"""Units per direction of each LSTM layer (Sec. III.A) [-]."""

NUM_LAYERS = 2
"""Stacked bidirectional LSTM layers (Sec. III.A) [-]."""

MIN_STD = 1e-6
"""Floor of a stored input standard deviation: a constant PQM channel is divided by 1, not 0."""

DEFAULT_STRIDE = 1
"""The paper's input: every sample of the window (1 kHz); a sidecar without ``stride`` has it."""

STRIDES: tuple[int, ...] = tuple(n for n in range(1, WINDOW // 2 + 1) if WINDOW % n == 0)
"""Allowed strides [samples]: the divisors of :data:`WINDOW` that leave at least 2 steps
(1, 2, 4, 5, 10, 20, 25, ...)."""


MAX_SIDECAR_BYTES = 1 << 20
"""Largest sidecar read [bytes]: one is about 35 kB (as a recipe, 1 MiB at most)."""

MAX_WEIGHTS_BYTES = 16 << 20
"""Largest weights file read [bytes]: the BiLSTM's is about 0.6 MB; a file far larger is not one."""


def check_stride(stride: object) -> int:
    """``stride`` as an int if it is one of :data:`STRIDES`.

    Raises:
        ValueError: not an integer, or not a divisor of :data:`WINDOW` leaving 2 steps or more.
    """
    if isinstance(stride, bool) or not isinstance(stride, int) or stride not in STRIDES:
        raise ValueError(
            f"stride must be an integer dividing the {WINDOW}-sample window into 2 or more steps "
            f"({', '.join(map(str, STRIDES))}), got {stride!r}"
        )
    return stride


class BiLSTMDetector(nn.Module):
    """Termination probability of one BO from the last :data:`WINDOW` PQM vectors.

    The window's decimation (``stride``) and the input transform (:mod:`blendctl.memory.features`)
    run first, inside the model, so training and the loop apply them alike. The input
    statistics are those of the transformed features, as buffers (saved and loaded with the
    weights); until :meth:`set_input_stats` is called they are mean 0 and std 1.

    Args:
        input_size: PQMs per step.
        hidden_size: Units per direction of each LSTM layer.
        num_layers: Stacked bidirectional layers.
        transform: Input transform name (:data:`blendctl.memory.features.TRANSFORMS`).
        stride: The LSTM sees every ``stride``-th sample of a :data:`WINDOW`-sample window,
            ending at the newest (:data:`STRIDES`; 1, the default, is the paper's input).

    Raises:
        ValueError: an unknown transform or a stride not in :data:`STRIDES`.
    """

    input_mean: torch.Tensor
    input_std: torch.Tensor

    def __init__(
        self,
        input_size: int = INPUT_SIZE,
        hidden_size: int = HIDDEN_SIZE,
        num_layers: int = NUM_LAYERS,
        transform: str = features.DEFAULT_TRANSFORM,
        stride: int = DEFAULT_STRIDE,
    ) -> None:
        super().__init__()
        if transform not in features.TRANSFORMS:
            raise ValueError(
                f"unknown input transform {transform!r}; known: {', '.join(features.TRANSFORMS)}"
            )
        self.input_size = input_size
        self.transform = transform
        self.stride = check_stride(stride)
        self.register_buffer("input_mean", torch.zeros(input_size))
        self.register_buffer("input_std", torch.ones(input_size))
        self.lstm = nn.LSTM(
            input_size, hidden_size, num_layers=num_layers, bidirectional=True, batch_first=True
        )
        self.readout = nn.Linear(2 * hidden_size, 1)  # (13): W in R^{1 x 2d}, b in R

    def set_input_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Store the training data's per-PQM mean and standard deviation, (input_size,) each."""
        if mean.shape != (self.input_size,) or std.shape != (self.input_size,):
            raise ValueError(f"input statistics must have shape ({self.input_size},)")
        self.input_mean.copy_(mean)
        self.input_std.copy_(torch.clamp(std, min=MIN_STD))

    @property
    def steps(self) -> int:
        """Steps the LSTM runs over per :data:`WINDOW`-sample window: ``WINDOW // stride``."""
        return WINDOW // self.stride

    def decimate(self, windows: torch.Tensor) -> torch.Tensor:
        """Every ``stride``-th sample (B, T // stride, input_size) of raw windows (B, T,
        input_size), ending at the newest; the windows themselves at stride 1."""
        if self.stride == 1:
            return windows
        if windows.shape[-2] % self.stride:
            raise ValueError(
                f"window of {windows.shape[-2]} samples is not a multiple of stride {self.stride}"
            )
        return windows[..., self.stride - 1 :: self.stride, :]

    def input_features(self, windows: torch.Tensor) -> torch.Tensor:
        """Transformed features (B, T // stride, input_size) of raw PQM windows (B, T,
        input_size), decimated first (:meth:`decimate`), before standardising."""
        return features.apply(self.decimate(windows), self.transform)

    def logits(self, windows: torch.Tensor) -> torch.Tensor:
        """Pre-sigmoid output ``W h_T + b`` (B,) of raw PQM windows (B, T, input_size), (13)."""
        return self.logits_of_features(self.input_features(windows))

    def logits_of_features(self, feats: torch.Tensor) -> torch.Tensor:
        """Pre-sigmoid output (B,) of already decimated and transformed features (B, T', input_size)."""
        z = (feats - self.input_mean) / self.input_std
        h, _ = self.lstm(z)  # (B, T, 2d), (12)
        return self.readout(h[:, -1]).squeeze(-1)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        """Termination probability y_hat (B,) in (0, 1) of raw PQM windows (B, T, input_size), (13)."""
        return torch.sigmoid(self.logits(windows))


def n_parameters(model: nn.Module) -> int:
    """Trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def model_paths(path: str | Path) -> tuple[Path, Path]:
    """The ``(NAME.safetensors, NAME.json)`` pair for ``path`` given with either suffix or none."""
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.parent / f"{p.name}.safetensors", p.parent / f"{p.name}.json"


def save_model(path: str | Path, model: BiLSTMDetector, sidecar: Mapping[str, Any]) -> tuple[Path, Path]:
    """Write ``model`` as ``NAME.safetensors`` plus the ``NAME.json`` sidecar.

    Args:
        path: ``NAME``, ``NAME.safetensors`` or ``NAME.json``; the folder is created.
        model: The trained detector (its input statistics are saved with it).
        sidecar: At least ``model`` (a Table II name); anything else JSON-able is kept
            (training data summary, validation and detector metrics, training time). The format
            version, BO kinds, input size, window, stride, architecture, input statistics and
            code version are filled in here and override the caller's.

    Returns:
        The two files written.

    Raises:
        ValueError: ``sidecar["model"]`` is not a Table II model name.
    """
    name = sidecar.get("model")
    if name not in MODEL_NAMES:
        raise ValueError(f"sidecar 'model' must be one of {', '.join(MODEL_NAMES)}, got {name!r}")
    weights_path, sidecar_path = model_paths(path)
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    meta = {
        **dict(sidecar),
        "format_version": FORMAT_VERSION,
        "model": name,
        "kinds": kinds_for_model(str(name)),
        "input_size": model.input_size,
        "window": WINDOW,
        "stride": model.stride,
        "input_transform": model.transform,
        "feature_names": list(features.feature_names(model.transform)),
        "hidden_size": model.lstm.hidden_size,
        "num_layers": model.lstm.num_layers,
        "n_parameters": n_parameters(model),
        "input_mean": model.input_mean.tolist(),
        "input_std": model.input_std.tolist(),
        "code_version": sidecar.get("code_version") or code_version(),
    }
    blob = st_save(state, metadata={"format_version": str(FORMAT_VERSION), "model": str(name)})
    write_atomic(weights_path, blob)
    text = json.dumps(json_safe(meta), indent=2, allow_nan=False) + "\n"
    write_atomic(sidecar_path, text.encode("utf-8"))
    return weights_path, sidecar_path


def _read_sidecar(path: Path) -> dict[str, Any]:
    try:
        raw = read_limited(path, MAX_SIDECAR_BYTES)
    except FileNotFoundError:
        raise ModelError(
            f"{path}: model sidecar not found (a model is NAME.safetensors + NAME.json)"
        ) from None
    except OSError as exc:
        raise ModelError(f"{path}: cannot read the model sidecar ({exc.strerror or exc})") from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise ModelError(f"{path}: model sidecar is not valid JSON ({why})") from None
    if not isinstance(data, dict):
        raise ModelError(f"{path}: model sidecar must be a JSON object, not {type(data).__name__}")
    return data


def _expect(path: Path, side: Mapping[str, Any], key: str, want: object) -> None:
    got = side.get(key)
    if isinstance(got, bool) or got != want:
        raise ModelError(f"{path}: {key} is {got!r}, this code needs {want!r}")


def _stats(path: Path, side: Mapping[str, Any], key: str) -> list[float]:
    values = side.get(key)
    if not isinstance(values, list) or len(values) != INPUT_SIZE:
        raise ModelError(f"{path}: {key} must be a list of {INPUT_SIZE} numbers")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        raise ModelError(f"{path}: {key} holds a value that is not a finite number")
    return [float(v) for v in values]


def sidecar_stride(path: Path, side: Mapping[str, Any]) -> int:
    """The sidecar's ``stride`` (:data:`DEFAULT_STRIDE` where it has none: models written
    before the option).

    Raises:
        ModelError: ``stride`` is not one of :data:`STRIDES`.
    """
    stride = side.get("stride", DEFAULT_STRIDE)
    try:
        return check_stride(stride)
    except ValueError as exc:
        raise ModelError(f"{path}: {exc}") from None


def _check_sidecar(path: Path, side: Mapping[str, Any], kind: str | None) -> str:
    """Validate the sidecar against this code (and ``kind``); return the model name."""
    _expect(path, side, "format_version", FORMAT_VERSION)
    name = side.get("model")
    if name not in MODEL_NAMES:
        raise ModelError(f"{path}: model is {name!r}, not a Table II model ({', '.join(MODEL_NAMES)})")
    kinds = side.get("kinds")
    if kinds != kinds_for_model(name):
        raise ModelError(f"{path}: kinds is {kinds!r}, but model {name!r} serves {kinds_for_model(name)!r}")
    if kind is not None and kind not in kinds:
        want = MODEL_FOR_KIND.get(kind)
        hint = (
            f"a {kind!r} BO needs the {want!r} model" if want else f"BO kind {kind!r} has no Table II model"
        )
        raise ModelError(f"{path}: this is the {name!r} model (for {', '.join(kinds)}); {hint}")
    _expect(path, side, "input_size", INPUT_SIZE)
    _expect(path, side, "window", WINDOW)
    sidecar_stride(path, side)
    _expect(path, side, "hidden_size", HIDDEN_SIZE)
    _expect(path, side, "num_layers", NUM_LAYERS)
    transform = side.get("input_transform")
    if transform not in features.TRANSFORMS:
        raise ModelError(
            f"{path}: input_transform is {transform!r}, this code knows {', '.join(features.TRANSFORMS)}"
        )
    std = _stats(path, side, "input_std")
    _stats(path, side, "input_mean")
    if min(std) <= 0:
        raise ModelError(f"{path}: input_std must be positive")
    return str(name)


def load_model(path: str | Path, kind: str | None = None) -> tuple[BiLSTMDetector, dict[str, Any]]:
    """Load a detector written by :func:`save_model`, in eval mode; nothing is unpickled.

    Args:
        path: ``NAME``, ``NAME.safetensors`` or ``NAME.json``.
        kind: The BO kind it is loaded for (e.g. ``"screw"``); ``None`` skips that check.

    Returns:
        The model and its sidecar.

    Raises:
        ModelError: a file is missing, truncated or corrupt; the sidecar's format version, kind,
            input size, window, stride or architecture does not fit this code or ``kind``; the weights
            lack a tensor, have an unknown one, a wrong shape or dtype, or do not belong to the
            sidecar (model name, input statistics).
    """
    weights_path, sidecar_path = model_paths(path)
    side = _read_sidecar(sidecar_path)
    name = _check_sidecar(sidecar_path, side, kind)
    try:
        blob = read_limited(weights_path, MAX_WEIGHTS_BYTES)
    except FileNotFoundError:
        raise ModelError(f"{weights_path}: model weights not found") from None
    except OSError as exc:
        raise ModelError(f"{weights_path}: cannot read the model weights ({exc.strerror or exc})") from None
    try:
        tensors = st_load(blob)
        meta = _safetensors_metadata(blob)
    except (SafetensorError, ValueError, OSError, RuntimeError) as exc:
        raise ModelError(
            f"{weights_path}: not a readable safetensors file (truncated or corrupt: {exc})"
        ) from None
    if meta.get("format_version") != str(FORMAT_VERSION) or meta.get("model") != name:
        raise ModelError(
            f"{weights_path}: weights are of model {meta.get('model')!r} format "
            f"{meta.get('format_version')!r}, the sidecar says {name!r} format {FORMAT_VERSION}"
        )
    model = BiLSTMDetector(transform=str(side["input_transform"]), stride=sidecar_stride(sidecar_path, side))
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    if missing or extra:
        parts = ([f"missing {', '.join(missing)}"] if missing else []) + (
            [f"unexpected {', '.join(extra)}"] if extra else []
        )
        raise ModelError(f"{weights_path}: tensors do not match the BiLSTM ({'; '.join(parts)})")
    for key, want in expected.items():
        got = tensors[key]
        if tuple(got.shape) != tuple(want.shape) or got.dtype != torch.float32:
            raise ModelError(
                f"{weights_path}: tensor {key} is {got.dtype} {tuple(got.shape)}, "
                f"expected float32 {tuple(want.shape)}"
            )
        if not bool(torch.isfinite(got).all()):
            raise ModelError(f"{weights_path}: tensor {key} holds NaN or inf")
    model.load_state_dict(tensors)
    for key in ("input_mean", "input_std"):
        stored = torch.tensor(side[key], dtype=torch.float32)
        if not torch.allclose(stored, tensors[key], rtol=1e-6, atol=1e-9):
            raise ModelError(f"{weights_path}: {key} differs from the sidecar {sidecar_path.name}")
    model.eval()
    return model, side


def _safetensors_metadata(blob: bytes) -> dict[str, str]:
    """The ``__metadata__`` string map of a safetensors file's JSON header."""
    if len(blob) < 8:
        raise ValueError("file shorter than the safetensors header length")
    n = int.from_bytes(blob[:8], "little")
    if n > len(blob) - 8:
        raise ValueError("header longer than the file")
    try:
        header = json.loads(blob[8 : 8 + n].decode("utf-8"))
    except RecursionError:
        raise ValueError("header nested too deeply") from None
    meta = header.get("__metadata__", {}) if isinstance(header, dict) else {}
    return {str(k): str(v) for k, v in meta.items()} if isinstance(meta, dict) else {}


def check_models(needed: Iterable[tuple[str, str]], models_dir: Path) -> None:
    """Load each model of ``needed`` ((model name, a BO kind it must serve) pairs) from ``models_dir``, fully
    checked (:func:`load_model`): a campaign refuses a corrupt or unfitting model before its first
    run, as ``blendctl run`` does.

    Raises:
        ModelError: A model is missing, unreadable, corrupt or does not fit its BO kind (named).
    """
    for name, kind in needed:
        load_model(models_dir / name, kind=kind)
