"""The detector's window stride (blendctl.memory.model): a stride-N model sees every N-th sample
of the 500-sample window, ending at the newest, in one place that training and the loop share.

The weights are the shipped find_socket model's, the window a smooth synthetic PQM history
(a tip that descends and stops, a force that rises), so that the checks run on a real network.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from blendctl.errors import BlendctlError, ModelError
from blendctl.memory.detector import Detector
from blendctl.memory.model import (
    DEFAULT_STRIDE,
    FORMAT_VERSION,
    STRIDES,
    WINDOW,
    BiLSTMDetector,
    check_stride,
    load_model,
    model_paths,
    save_model,
)
from blendctl.memory.train import SECONDS_PER_WINDOW_PASS, TrainConfig, pass_cost_s
from blendctl.vocabulary import INPUT_SIZE, MODEL_NAMES

MODELS = Path(__file__).resolve().parent.parent / "models"


def _window(seed: int = 0) -> np.ndarray:
    """A (500, 32) PQM history: tip descending 2 mm then still, f_z rising, small noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.5, WINDOW)
    w = 0.01 * rng.normal(size=(WINDOW, INPUT_SIZE))
    w[:, 0:3] = [0.5, 0.1, 0.2] + 1e-4 * rng.normal(size=(WINDOW, 3))
    w[:, 2] -= 0.002 * np.minimum(t / 0.3, 1.0)
    w[:, 3:6] = [0.0, 0.0, 0.01]
    w[:, 14] = -5.0 * np.clip((t - 0.3) / 0.1, 0.0, 1.0)
    w[:, 18:25] = [0.0, -20.0, 0.0, 15.0, 0.0, 1.0, 0.0]
    return w.astype(np.float32)


def _shipped(stride: int) -> BiLSTMDetector:
    """The shipped find_socket weights and statistics in a model of ``stride``."""
    shipped, _ = load_model(MODELS / "find_socket")
    model = BiLSTMDetector(stride=stride)
    model.load_state_dict(shipped.state_dict())
    return model.eval()


def test_strides_are_the_divisors_of_the_window() -> None:
    assert STRIDES[:7] == (1, 2, 4, 5, 10, 20, 25) and DEFAULT_STRIDE == 1
    assert all(WINDOW % n == 0 and WINDOW // n >= 2 for n in STRIDES)
    for bad in (0, -1, 3, 7, 500, 2.0, "5", True, None):
        with pytest.raises(ValueError, match="stride"):
            check_stride(bad)
        with pytest.raises(ValueError, match="stride"):
            BiLSTMDetector(stride=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("stride", [2, 5, 25])
def test_decimation_keeps_every_nth_sample_ending_at_the_newest(stride: int) -> None:
    index = torch.arange(WINDOW, dtype=torch.float32)[None, :, None].expand(2, WINDOW, INPUT_SIZE)
    kept = BiLSTMDetector(stride=stride).decimate(index)[0, :, 0]
    assert kept.shape == (WINDOW // stride,)
    np.testing.assert_array_equal(kept.numpy(), np.arange(stride - 1, WINDOW, stride))
    assert kept[-1] == WINDOW - 1  # the newest sample is always seen


def test_stride_one_is_the_window_itself() -> None:
    x = torch.from_numpy(_window())[None]
    assert BiLSTMDetector().decimate(x) is x  # the paper's input, untouched


@pytest.mark.parametrize("stride", [2, 5])
def test_a_stride_model_is_the_stride_one_network_on_the_decimated_window(stride: int) -> None:
    windows = np.stack([_window(0), _window(1)])
    decimated = np.ascontiguousarray(windows[:, stride - 1 :: stride])
    with torch.inference_mode():
        got = _shipped(stride)(torch.from_numpy(windows))
        want = _shipped(1)(torch.from_numpy(decimated))
    assert torch.equal(got, want)
    with torch.inference_mode():  # and the stride matters: the full window gives another answer
        full = _shipped(1)(torch.from_numpy(windows))
    assert not torch.allclose(got, full)


@pytest.mark.parametrize("stride", [1, 5])
def test_sidecar_round_trip_and_the_loop_path(tmp_path: Path, stride: int) -> None:
    model = _shipped(stride)
    save_model(tmp_path / "find_socket", model, {"model": "find_socket"})
    side = json.loads(model_paths(tmp_path / "find_socket")[1].read_text())
    assert side["stride"] == stride and side["window"] == WINDOW and side["format_version"] == FORMAT_VERSION
    loaded, _ = load_model(tmp_path / "find_socket", kind="find_socket")
    assert loaded.stride == stride and loaded.steps == WINDOW // stride
    w = _window(2)
    with torch.inference_mode():
        want = float(model(torch.from_numpy(w)[None])[0])
        assert float(loaded(torch.from_numpy(w)[None])[0]) == want
    with torch.inference_mode():
        assert loaded.input_features(torch.from_numpy(w)[None]).shape == (1, WINDOW // stride, INPUT_SIZE)
    det = Detector(tmp_path / "find_socket", kind="find_socket")
    # the loop's one frozen call (decimation and transform inside): the same arithmetic, bit for bit
    assert det.stride == stride and det.predict(w) == want


@pytest.mark.parametrize("bad", [3, 0, "5", True, 500])
def test_load_refuses_a_bad_stride(tmp_path: Path, bad: object) -> None:
    save_model(tmp_path / "find_socket", _shipped(5), {"model": "find_socket"})
    path = model_paths(tmp_path / "find_socket")[1]
    side = json.loads(path.read_text())
    side["stride"] = bad
    path.write_text(json.dumps(side))
    with pytest.raises(ModelError, match=r"find_socket\.json: stride"):
        load_model(tmp_path / "find_socket")


def test_a_sidecar_without_stride_loads_as_stride_one(tmp_path: Path) -> None:
    save_model(tmp_path / "find_socket", _shipped(1), {"model": "find_socket"})
    path = model_paths(tmp_path / "find_socket")[1]
    side = json.loads(path.read_text())
    del side["stride"]
    path.write_text(json.dumps(side))
    loaded, _ = load_model(tmp_path / "find_socket")
    assert loaded.stride == 1
    for name in MODEL_NAMES:  # the shipped models are stride 1 (said, or from before the option)
        shipped_side = json.loads(model_paths(MODELS / name)[1].read_text())
        assert shipped_side.get("stride", 1) == 1
        assert load_model(MODELS / name)[0].stride == 1


def test_a_pass_costs_its_share_of_the_steps() -> None:
    assert pass_cost_s() == SECONDS_PER_WINDOW_PASS
    assert pass_cost_s(5) == pytest.approx(SECONDS_PER_WINDOW_PASS / 5)
    assert TrainConfig(stride=5).stride == 5
    with pytest.raises(BlendctlError, match="stride"):
        TrainConfig(stride=3)
